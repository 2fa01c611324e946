"""Hold (PX4 AUTO_LOITER): brake, then hold where the vehicle stopped, or fly to a goto
target (DO_REPOSITION) and hold there (Position mode with centred sticks too, position.py).

As PX4's Hold: on activation the reference brakes from the speed and acceleration it had
(a velocity setpoint of zero through the :class:`SetpointTracker`, jerk-limited, no lag)
and the hold point is where it came to rest; a goto is a position setpoint at the goto's
speed.
"""

from __future__ import annotations

import math
from typing import cast

from trisitl_foundation.rotations import Vec3

from autopilot.control.controller import ReferenceSample
from autopilot.estimation.estimator import Estimate
from autopilot.system.modes import Mode
from autopilot.navigator.base import NavigatorMode
from autopilot.navigator.navigator import wrap
from autopilot.motion_planning.setpoint_tracker import ZERO, SetpointTracker


class HoldMode(NavigatorMode):
    mode = Mode.HOLD

    def __init__(self, nav):
        super().__init__(nav)
        self.tracker = SetpointTracker()
        self.hold_point: Vec3 | None = None  # None while braking
        self._last: ReferenceSample | None = None

    @property
    def target(self) -> Vec3:
        return self.hold_point if self.hold_point is not None else self.tracker.p

    def activate(self, e: Estimate) -> None:
        self.nav.configure(self.tracker)
        self.tracker.reset(*self.nav.start)
        self.hold_point = self.tracker.p if self.tracker.braked() else None

    def goto(self, target: Vec3 | None, yaw: float | None, speed: float | None) -> None:
        """DO_REPOSITION: fly to ``target`` (local NED; None keeps the hold point)."""
        nav = self.nav
        if target is not None:
            self.hold_point = cast(Vec3, tuple(target))
        if yaw is not None and math.isfinite(yaw):
            nav.yaw_target = wrap(yaw)
        nav.speed = speed if speed is not None and math.isfinite(speed) and speed > 0 else nav.cruise()

    def cruise_changed(self) -> str:
        self.nav.speed = self.nav.cruise()  # the goto flown now, and the next
        return ""

    def hold_on_ground(self, e: Estimate) -> None:
        """On the ground Hold holds the ground: nothing to climb to (a goto is refused there)."""
        self.tracker.reset(e.position)
        self.hold_point = e.position

    rest = hold_on_ground

    def step(self, e: Estimate, dt: float) -> ReferenceSample:
        t = self.tracker
        if self.hold_point is None:  # braking
            p, v, a = t.step(dt, None, ZERO, None)
            if t.braked():
                self.hold_point = t.p
        else:
            p, v, a = t.step(dt, self.hold_point, None, None, self.nav.speed)
        yaw = self.nav.step_yaw(dt)
        last = self._last
        if last is not None and last.position is p and last.yaw == yaw and v is ZERO and a is ZERO:
            return last  # holding still: the same sample, not a new one every step
        self._last = ReferenceSample(p, v, a, yaw)
        return self._last
