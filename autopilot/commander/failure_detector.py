"""PX4's failure detector (FD_FAIL_R / FD_FAIL_P, FD_FAIL_R_TTRI), pure.

Tilted past 60 deg, or turning faster than FAILURE_RATE, for 0.5 s means the
vehicle is lost: the commander stops the motors rather than tumble on.
"""

from __future__ import annotations

import math

from trisitl_foundation.rotations import Mat3, Vec3

TILT_COS = math.cos(math.radians(60.0))
TRIGGER_TIME = 0.5  # s
RATE = 15.0  # rad/s (860 deg/s): no controlled flight of this vehicle turns that fast
MESSAGE = "Failure detector: tilt beyond 60 deg or tumbling for 0.5 s, motors stopped"


class FailureDetector:
    def __init__(self):
        self._since: float | None = None

    def reset(self) -> None:
        self._since = None

    def update(self, t: float, R: Mat3, angular_velocity: Vec3) -> bool:
        """True once the attitude has been lost for TRIGGER_TIME."""
        wx, wy, wz = angular_velocity
        tilted = R[2][2] < TILT_COS  # the body z axis more than 60 deg from the vertical
        tumbling = wx * wx + wy * wy + wz * wz > RATE * RATE  # a tumble swings through upright too
        if not (tilted or tumbling):
            self._since = None
            return False
        if self._since is None:
            self._since = t
        return t - self._since >= TRIGGER_TIME


# ---------------------------------------------------------------- motors
MOTOR_DEVIATION = 0.2  # of rotor_speed_max: a motor this far from its command is not doing its job
MOTOR_MESSAGE = "Motor {n} failure: flight terminated"  # under 50 characters: one STATUSTEXT


class MotorFailureDetector:
    """PX4's actuator failure detection (FD_ACT_EN, FD_ACT_MOT_TOUT), from ESC telemetry: a motor
    whose reported speed stays more than MOTOR_DEVIATION of the maximum speed away from its
    command for the timeout has failed. This vehicle's ESC report is its actuator output after
    failure injection (autopilot/system/failure_injection.py): a stopped motor reports 0, a jammed one
    the speed it holds. A tri-rotor has no spare rotor to fly on, so the commander terminates."""

    __slots__ = ("threshold", "_since", "failed", "watching")

    def __init__(self, rotor_speed_max: float):
        self.threshold = MOTOR_DEVIATION * rotor_speed_max
        self.reset()

    def reset(self) -> None:
        self._since: list[float | None] = [None, None, None]
        self.failed: int | None = None  # the first motor (1..3) found failed
        self.watching = False  # a motor is off its command now: the detector needs every sample until it is back

    def update(self, t: float, commanded, reported, timeout: float) -> int | None:
        """The failed motor (1..3) once one has been off its command for ``timeout`` s, else None."""
        since = self._since
        for k in range(3):
            if abs(reported[k] - commanded[k]) <= self.threshold:
                since[k] = None
                continue
            s = since[k]
            if s is None:
                since[k] = s = t
            if self.failed is None and t - s >= timeout - 1e-9:
                self.failed = k + 1
        self.watching = since[0] is not None or since[1] is not None or since[2] is not None
        return self.failed
