"""Sticks from a ground station without an RC (MANUAL_CONTROL), pure: the latest and when they came.

PX4's scaling (its MAVLink receiver): ``x`` pitch (forward) and ``y`` roll (right), -1000..1000;
``z`` throttle 0..1000, read as -1..1 with 500 centred (PX4 maps ``z / 1000 * 2 - 1``); ``r`` yaw
(clockwise) -1000..1000. The node fills it; the manual modes read :meth:`ManualInput.sticks`, which
are centred when no input came within the timeout (a lost joystick holds, it does not fly on).
"""

from __future__ import annotations

import math

from autopilot.system.command_result import ACCEPTED, CommandResult, denied

CENTRED = (0.0, 0.0, 0.0, 0.0)


def deadzone(v: float, dz: float) -> float:
    """PX4's stick deadzone: 0 within ``dz``, then linear to +-1 at the end of the travel."""
    a = abs(v)
    return 0.0 if a <= dz else math.copysign((min(a, 1.0) - dz) / (1.0 - dz), v)


class ManualInput:
    def __init__(self):
        self.pitch = self.roll = self.throttle = self.yaw = 0.0  # each -1..1
        self.time = -math.inf

    def fresh(self, t: float, timeout: float) -> bool:
        return t - self.time <= timeout

    def accept(self, t: float, x: float, y: float, z: float, r: float) -> CommandResult:
        """One MANUAL_CONTROL (``x``, ``y``, ``r`` -1000..1000, ``z`` 0..1000); out of range or not
        finite: refused, nothing changes."""
        if not all(math.isfinite(v) for v in (x, y, z, r)):
            return denied("Manual control ignored: not finite")
        if not (abs(x) <= 1000 and abs(y) <= 1000 and abs(r) <= 1000 and 0 <= z <= 1000):
            return denied("Manual control ignored: out of range")
        self.pitch, self.roll, self.yaw = x / 1000.0, y / 1000.0, r / 1000.0
        self.throttle = z / 1000.0 * 2.0 - 1.0
        self.time = t
        return ACCEPTED

    def sticks(self, t: float, timeout: float, dz: float) -> tuple[float, float, float, float]:
        """(pitch, roll, throttle, yaw), each -1..1 past the deadzone ``dz``; centred when stale."""
        if not self.fresh(t, timeout):
            return CENTRED
        return (deadzone(self.pitch, dz), deadzone(self.roll, dz), deadzone(self.throttle, dz), deadzone(self.yaw, dz))
