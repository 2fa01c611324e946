"""Hold (PX4 AUTO_LOITER) and Position (POSCTL): stop where the vehicle would stop, or fly
to a goto target (DO_REPOSITION), and hold there."""

from __future__ import annotations

import math

from trisitl.foundation.rotations import Vec3

from autopilot.controller import ReferenceSample
from autopilot.estimator import Estimate
from autopilot.modes import Mode
from autopilot.navigator.base import NavigatorMode
from autopilot.navigator.navigator import wrap


class HoldMode(NavigatorMode):
    mode = Mode.HOLD

    def activate(self, e: Estimate) -> None:
        self.nav.shaper.target = self.nav.stop_target()

    def goto(self, target: Vec3 | None, yaw: float | None, speed: float | None) -> None:
        """DO_REPOSITION: fly to ``target`` (local NED; None keeps the hold point)."""
        nav = self.nav
        if target is not None:
            nav.shaper.target = tuple(target)
        if yaw is not None and math.isfinite(yaw):
            nav.yaw_target = wrap(yaw)
        nav.speed = speed if speed is not None and math.isfinite(speed) and speed > 0 else nav.params["MPC_XY_CRUISE"]

    def step(self, e: Estimate, dt: float) -> ReferenceSample:
        return self.nav.shaped(e, dt)


class PositionMode(HoldMode):
    """POSCTL without sticks holds its position, as Hold does."""

    mode = Mode.POSCTL
