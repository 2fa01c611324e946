"""PX4's failure detector (FD_FAIL_R / FD_FAIL_P, FD_FAIL_R_TTRI), pure.

Tilted past 60 deg, or turning faster than FAILURE_RATE, for 0.5 s means the
vehicle is lost: the commander stops the motors rather than tumble on.
"""

from __future__ import annotations

import math

from trisitl.foundation.rotations import Mat3, Vec3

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
