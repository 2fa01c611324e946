"""Follow-me (PX4's Follow Me mode, AUTO sub mode FOLLOW_TARGET): follow a target that a ground
station reports with FOLLOW_TARGET, from FLW_TGT_DST away, FLW_TGT_HT up, at FLW_TGT_FA from
its course.

As PX4's FlightTaskAutoFollowTarget: the target's motion is smoothed
(:class:`autopilot.follow_target.TargetEstimator`, FLW_TGT_RS); its course is
the direction of its estimated velocity once it moves at TARGET_SPEED_FOR_COURSE
or more (kept while it stands still); the vehicle's place is on the circle of
radius FLW_TGT_DST around the target at the angle course + FLW_TGT_FA
(clockwise from the course, 180 deg behind), that angle turning at most
FLW_TGT_MAX_VEL / FLW_TGT_DST rad/s so a new course or angle is flown round the
target, not across it. The height (FLW_TGT_ALT_M): 0 FLW_TGT_HT above home, 1
above the terrain (flat here: the same), 2 above the target. Farther than
ALT_ACCEPTANCE from that height the vehicle first climbs or descends where it
is (PX4). The setpoint, the place with the target's velocity as feed-forward,
goes through the :class:`SetpointTracker` (within the MPC_* limits), so a
target moving steadily is followed without lag; the nose points at the target.
Without any FOLLOW_TARGET yet the vehicle holds where it is.
"""

from __future__ import annotations

import math

from trisitl.foundation.rotations import Vec3

from autopilot.command_result import CommandResult, rejected
from autopilot.controller import ReferenceSample
from autopilot.estimator import Estimate
from autopilot.follow_target import TargetEstimator
from autopilot.modes import LandedState, Mode
from autopilot.navigator.base import NavigatorMode
from autopilot.navigator.navigator import wrap
from autopilot.setpoint_tracker import ZERO, SetpointTracker

TARGET_SPEED_FOR_COURSE = 1.0  # m/s: slower, the target's course is not updated (PX4's deadzone)
ALT_ACCEPTANCE = 3.0  # m: farther than this from the follow height, only the height is flown (PX4)
YAW_MIN_DISTANCE = 1.0  # m: closer to the target than this, the heading is kept
ALT_TRACK_TARGET = 2  # FLW_TGT_ALT_M: the target's altitude


class FollowTargetMode(NavigatorMode):
    mode = Mode.FOLLOW

    def __init__(self, nav):
        super().__init__(nav)
        self.tracker = SetpointTracker()
        self.estimator = TargetEstimator()
        self.course: float | None = None  # rad, the target's direction of motion
        self.angle: float | None = None  # rad, where the vehicle is seen from the target

    @property
    def target(self) -> Vec3:
        return self.tracker.p

    def refusal(self) -> CommandResult | None:
        v = self.nav.vehicle
        if not v.armed or v.landed is LandedState.ON_GROUND:
            return rejected("Follow target denied: take off first")
        return None

    def activate(self, e: Estimate) -> None:
        self.nav.configure(self.tracker)
        self.tracker.reset(*self.nav.start)
        self.estimator.reset()  # PX4 starts its target estimator with the mode
        self.course = self.angle = None

    def cruise_changed(self) -> str:
        return "Change speed: Follow-me flies at the target's speed"

    def hold_on_ground(self, e: Estimate) -> None:
        self.tracker.reset(e.position)

    rest = hold_on_ground  # at arming, as each step on the ground: the reference at the vehicle

    def measure(self, t: float, position: Vec3, velocity: Vec3 | None) -> None:
        """One FOLLOW_TARGET (local NED), fused at plant time ``t``."""
        self.estimator.measure(t, position, velocity, self.nav.params["FLW_TGT_RS"])

    def follow_point(self, e: Estimate, dt: float) -> Vec3 | None:
        """Where the vehicle is to be now (local NED), the follow angle stepped on; None without a target."""
        est, p = self.estimator, self.nav.params
        tp, tv = est.p, est.v
        if tp is None:
            return None
        if math.hypot(tv[0], tv[1]) >= TARGET_SPEED_FOR_COURSE:
            self.course = math.atan2(tv[1], tv[0])
        distance = p["FLW_TGT_DST"]
        if self.angle is None:  # first sight: from where the vehicle is
            self.angle = math.atan2(e.position[1] - tp[1], e.position[0] - tp[0])
        if self.course is not None:
            want = wrap(self.course + math.radians(p["FLW_TGT_FA"]))
            err = wrap(want - self.angle)
            step = p["FLW_TGT_MAX_VEL"] / distance * dt
            self.angle = want if abs(err) <= step else wrap(self.angle + math.copysign(step, err))
        home = self.nav.vehicle.home
        base = tp[2] if p.get_int("FLW_TGT_ALT_M") == ALT_TRACK_TARGET else (home[2] if home else 0.0)
        return (tp[0] + distance * math.cos(self.angle), tp[1] + distance * math.sin(self.angle),
                base - p["FLW_TGT_HT"])

    def step(self, e: Estimate, dt: float) -> ReferenceSample:
        nav, t, est = self.nav, self.tracker, self.estimator
        est.predict(dt, nav.vehicle.time)
        place = self.follow_point(e, dt)
        if place is None:  # no target yet: hold
            p, v, a = t.step(dt, None, ZERO, None)
        elif abs(place[2] - e.position[2]) >= ALT_ACCEPTANCE:  # the height first, where it is
            p, v, a = t.step(dt, (t.p[0], t.p[1], place[2]), None, None)
        else:
            tv = est.v
            vz = tv[2] if nav.params.get_int("FLW_TGT_ALT_M") == ALT_TRACK_TARGET else 0.0
            p, v, a = t.step(dt, place, (tv[0], tv[1], vz), None)
            tp = est.p
            dn, de = tp[0] - e.position[0], tp[1] - e.position[1]
            if math.hypot(dn, de) > YAW_MIN_DISTANCE:
                nav.yaw_target = math.atan2(de, dn)
        return ReferenceSample(p, v, a, nav.step_yaw(dt))
