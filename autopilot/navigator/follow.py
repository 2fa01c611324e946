"""Follow-me (PX4's Follow Me mode, AUTO sub mode FOLLOW_TARGET): follow a target that a ground
station reports with FOLLOW_TARGET, FLW_TGT_DST away, FLW_TGT_HT up, at FLW_TGT_FA from its course.

As PX4's FlightTaskAutoFollowTarget:

- The target: its reports smoothed by the alpha-beta-gamma
  :class:`autopilot.navigator.follow_target.TargetEstimator` (FLW_TGT_RS). PX4 passes that estimate
  through a second-order filter (1 rad/s) as well; here the :class:`SetpointTracker`'s limits
  keep the place flown to feasible, and without that filter a 1 Hz target with 1 m of noise is
  followed within 5.6 m instead of 11.3 m in PX4's own test (tests/test_follow.py).
- Its course: the direction of the estimated velocity while it is 1 m/s or more (kept below: a
  slow target's direction is noise); north until the target first moves.
- The follow angle: from the course, clockwise seen from above: 0 ahead of the target, 90 to its
  right, 180 behind, -45 front left. The orbit angle (where the vehicle is, seen from the
  target) goes to course + angle the short way round, its angular rate within FLW_TGT_MAX_VEL /
  distance, its angular acceleration within 2 m/s^2 / distance and that acceleration's change
  within 4 m/s^3 / distance (PX4's orbit trajectory); it starts where the vehicle is.
- The place: the target plus the distance at the orbit angle; the height FLW_TGT_HT
  above home (FLW_TGT_ALT_M 0; 1, terrain, the same on this flat earth) or above the target
  (2). Farther than ALT_ACCEPTANCE from that height the vehicle first climbs or descends where it
  is. The setpoint: the place, the target's velocity plus the orbit's tangential velocity
  fed forward, the orbit's centripetal and tangential acceleration, through the
  :class:`SetpointTracker` (MPC_* limits); the nose points at the target.
- Sticks (MANUAL_CONTROL, fresh within COM_RC_LOSS_T, past MPC_HOLD_DZ): throttle moves the
  follow height at 1.5 m/s at full deflection (1 to 100 m), pitch forward the distance out at
  2 m/s (1 to 100 m), roll right the follow angle clockwise at 1.5 rad/s or FLW_TGT_MAX_VEL /
  distance, whichever is less; each only while the vehicle is within half a second of that
  speed of the setting (so the setting never runs away from the vehicle). A changed FLW_TGT_HT,
  _DST or _FA parameter replaces the adjusted value.

Without any FOLLOW_TARGET yet the vehicle holds where it is.
"""

from __future__ import annotations

import math

from trisitl_foundation.rotations import Vec3

from autopilot.system.command_result import CommandResult, rejected
from autopilot.control.controller import ReferenceSample
from autopilot.estimation.estimator import Estimate
from autopilot.navigator.follow_target import TargetEstimator
from autopilot.system.modes import LandedState, Mode
from autopilot.navigator.base import NavigatorMode
from autopilot.navigator.navigator import wrap
from autopilot.motion_planning.ramp import max_speed_from_distance, ramp
from autopilot.motion_planning.setpoint_tracker import ZERO, SetpointTracker

TARGET_SPEED_FOR_COURSE = 1.0  # m/s: slower, the target's course is not updated (PX4's deadzone)
ALT_ACCEPTANCE = 3.0  # m: farther than this from the follow height, only the height is flown (PX4)
YAW_MIN_DISTANCE = 1.0  # m: closer to the target than this, the heading is kept
ALT_TRACK_TARGET = 2  # FLW_TGT_ALT_M: the target's altitude
ORBIT_ACC = 2.0  # m/s^2, tangential, of the orbit round the target (PX4's ORBIT_TRAJECTORY_MAX_ACCELERATION)
ORBIT_JERK = 4.0  # m/s^3 (PX4's ORBIT_TRAJECTORY_MAX_JERK)
HEIGHT_STICK_SPEED = 1.5  # m/s at full throttle deflection (PX4's FOLLOW_HEIGHT_USER_ADJUST_SPEED)
DISTANCE_STICK_SPEED = 2.0  # m/s at full pitch (FOLLOW_DISTANCE_USER_ADJUST_SPEED)
ANGLE_STICK_RATE = 1.5  # rad/s at full roll (FOLLOW_ANGLE_USER_ADJUST_SPEED)
STICK_WINDOW = 0.5  # s: a stick moves a setting only while the vehicle is within this times its speed of it
HEIGHT_RANGE = (1.0, 100.0)  # m, a height set by the sticks (PX4's MINIMUM_SAFETY_ALTITUDE, FOLLOW_HEIGHT_MAX)
DISTANCE_RANGE = (1.0, 100.0)  # m (MINIMUM_DISTANCE_TO_TARGET_FOR_YAW_CONTROL, FOLLOW_DISTANCE_MAX)


def _clamp(x: float, lo_hi: tuple[float, float]) -> float:
    return max(lo_hi[0], min(lo_hi[1], x))


class FollowTargetMode(NavigatorMode):
    mode = Mode.FOLLOW

    def __init__(self, nav):
        super().__init__(nav)
        self.tracker = SetpointTracker()
        self.estimator = TargetEstimator()
        self.course = 0.0  # rad, the target's direction of motion (north until it moves)
        self.orbit: float | None = (
            None  # rad, the orbit angle setpoint: where the vehicle is to be, seen from the target
        )
        self.orbit_rate = 0.0  # rad/s
        self.orbit_acc = 0.0  # rad/s^2
        self.distance = self.height = self.angle = 0.0  # the settings flown (parameters, then the sticks)
        self._seen: tuple[float, float, float] | None = None  # FLW_TGT_DST, _HT, _FA as last read
        self._place_z: float | None = None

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
        self.course, self.orbit, self.orbit_rate, self.orbit_acc = 0.0, None, 0.0, 0.0
        self._seen = self._place_z = None
        self._read_settings()

    def cruise_changed(self) -> str:
        return "Change speed: Follow-me flies at the target's speed"

    def hold_on_ground(self, e: Estimate) -> None:
        self.tracker.reset(e.position)

    rest = hold_on_ground  # at arming, as each step on the ground: the reference at the vehicle

    def measure(self, t: float, position: Vec3, velocity: Vec3 | None) -> None:
        """One FOLLOW_TARGET (local NED), fused at plant time ``t``."""
        self.estimator.measure(t, position, velocity, self.nav.params["FLW_TGT_RS"])

    def _read_settings(self) -> None:
        """A FLW_TGT_DST, _HT or _FA changed since last read replaces the setting flown (PX4's updateParams)."""
        p = self.nav.params
        now = (p["FLW_TGT_DST"], p["FLW_TGT_HT"], p["FLW_TGT_FA"])
        seen = self._seen or (None, None, None)
        if now[0] != seen[0]:
            self.distance = now[0]
        if now[1] != seen[1]:
            self.height = now[1]
        if now[2] != seen[2]:
            self.angle = wrap(math.radians(now[2]))
        self._seen = now

    def _sticks(self, e: Estimate, tp: Vec3, dt: float) -> None:
        """The sticks' adjustments of height, distance and angle (PX4's updateRcAdjustedFollow*)."""
        nav, p = self.nav, self.nav.params
        pitch, roll, throttle, _ = nav.manual.sticks(nav.vehicle.time, p["COM_RC_LOSS_T"], p["MPC_HOLD_DZ"])
        if pitch == roll == throttle == 0.0:
            return
        if self._place_z is not None and abs(self._place_z - e.position[2]) < HEIGHT_STICK_SPEED * STICK_WINDOW:
            self.height = _clamp(self.height + HEIGHT_STICK_SPEED * throttle * dt, HEIGHT_RANGE)
        dn, de = e.position[0] - tp[0], e.position[1] - tp[1]
        if abs(math.hypot(dn, de) - self.distance) < DISTANCE_STICK_SPEED * STICK_WINDOW:
            self.distance = _clamp(self.distance + DISTANCE_STICK_SPEED * pitch * dt, DISTANCE_RANGE)
        if self.orbit is not None and abs(wrap(math.atan2(de, dn) - self.orbit)) < ANGLE_STICK_RATE * STICK_WINDOW:
            rate = min(ANGLE_STICK_RATE, p["FLW_TGT_MAX_VEL"] / self.distance)
            self.angle = wrap(self.angle + rate * roll * dt)

    def _step_orbit(self, dt: float) -> None:
        """The orbit angle on toward course + follow angle, the short way round, jerk-limited."""
        d, v_max = self.distance, self.nav.params["FLW_TGT_MAX_VEL"]
        remaining = wrap(self.course + self.angle - self.orbit)
        acc, jerk = ORBIT_ACC / d, ORBIT_JERK / d
        rate_max = min(v_max / d, max_speed_from_distance(jerk, acc, abs(remaining)))
        self.orbit_rate, self.orbit_acc = ramp(
            self.orbit_rate, self.orbit_acc, math.copysign(rate_max, remaining), acc, jerk, dt
        )
        self.orbit = wrap(self.orbit + self.orbit_rate * dt)

    def follow_setpoint(self, e: Estimate, dt: float) -> tuple[Vec3, Vec3, Vec3] | None:
        """(place, velocity, acceleration) to fly now (local NED), the target and the orbit stepped on;
        None without a target."""
        est, p = self.estimator, self.nav.params
        if est.p is None:
            return None
        self._read_settings()
        tp, tv = est.p, est.v
        self._sticks(e, tp, dt)
        if math.hypot(tv[0], tv[1]) >= TARGET_SPEED_FOR_COURSE:
            self.course = math.atan2(tv[1], tv[0])
        if self.orbit is None:  # first sight: from where the vehicle is (on the target: the setting)
            dn, de = e.position[0] - tp[0], e.position[1] - tp[1]
            far = math.hypot(dn, de) > YAW_MIN_DISTANCE
            self.orbit = math.atan2(de, dn) if far else wrap(self.course + self.angle)
        self._step_orbit(dt)
        d, w = self.distance, self.orbit_rate
        c, s = math.cos(self.orbit), math.sin(self.orbit)
        track = p.get_int("FLW_TGT_ALT_M") == ALT_TRACK_TARGET
        home = self.nav.vehicle.home
        base = tp[2] if track else (home[2] if home else 0.0)
        self._place_z = base - self.height
        place = (tp[0] + d * c, tp[1] + d * s, self._place_z)
        velocity = (tv[0] - w * d * s, tv[1] + w * d * c, tv[2] if track else 0.0)
        a_t, a_c = self.orbit_acc * d, w * w * d
        acceleration = (-a_t * s - a_c * c, a_t * c - a_c * s, 0.0)
        return place, velocity, acceleration

    def step(self, e: Estimate, dt: float) -> ReferenceSample:
        nav, t, est = self.nav, self.tracker, self.estimator
        est.predict(dt, nav.vehicle.time)
        sp = self.follow_setpoint(e, dt)
        if sp is None:  # no target yet: hold
            p, v, a = t.step(dt, None, ZERO, None)
        elif abs(sp[0][2] - e.position[2]) >= ALT_ACCEPTANCE:  # the height first, where it is
            p, v, a = t.step(dt, (t.p[0], t.p[1], sp[0][2]), None, None)
        else:
            p, v, a = t.step(dt, *sp)
            tp = est.p
            dn, de = tp[0] - e.position[0], tp[1] - e.position[1]
            if math.hypot(dn, de) > YAW_MIN_DISTANCE:
                nav.yaw_target = math.atan2(de, dn)
        return ReferenceSample(p, v, a, nav.step_yaw(dt))
