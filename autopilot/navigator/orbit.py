"""Orbit (PX4's Orbit mode, POSCTL sub mode ORBIT): fly a circle around a centre (MAV_CMD_DO_ORBIT).

As PX4's multicopter Orbit: the radius's sign gives the direction (positive
clockwise seen from above), the tangential speed is limited to
ORBIT_SPEED_MAX and so that the centripetal acceleration stays within
ORBIT_CENTRIPETAL_MAX (and MPC_XY_VEL_MAX, MPC_ACC_HOR here); the yaw follows
ORBIT_YAW_BEHAVIOUR (front to the centre by default). Entering the mode needs
a DO_ORBIT: a plain mode change to Orbit is refused (PX4 sits idle there).

The reference: from where the flight is, the vehicle first flies to the
closest point of the circle at the circle's altitude (a position setpoint, no
tangential speed) at MPC_XY_CRUISE at most, as PX4's circle approach
(FlightTaskOrbit: a smoothed line to the closest circle point at cruise speed
while farther than 2 m from the circle), then
the tangential speed ``s`` ramps up along the circle with its rate of change
within the tangential acceleration left beside the centripetal one and its
second derivative within MPC_JERK_AUTO. Each step gives the
:class:`SetpointTracker` a consistent setpoint (the circle point under the
reference, the tangential velocity ``s t``, the acceleration ``s' t - s^2 / r
u``), so on the circle it is followed without lag, and the tracker keeps
every reference within MPC_XY_VEL_MAX, MPC_ACC_HOR/VERT and MPC_JERK_MAX
whatever the command (a new centre, radius or speed in flight).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

from trisitl_foundation.rotations import Vec3, euler_from_rot

from autopilot.control.command_limits import target_refusal
from autopilot.system.command_result import ACCEPTED, CommandResult, Result, denied
from autopilot.control.controller import ReferenceSample
from autopilot.estimation.estimator import Estimate
from autopilot.system.modes import Mode
from autopilot.navigator.base import NavigatorMode
from autopilot.navigator.navigator import wrap
from autopilot.motion_planning.ramp import ramp
from autopilot.motion_planning.setpoint_tracker import SetpointTracker

RADIUS_MIN = 1.0  # m, PX4's smallest orbit radius
RADIUS_MAX = 1000.0  # m, PX4's MC_ORBIT_RAD_MAX default
SPEED_MAX = 10.0  # m/s, PX4's largest orbit speed
CENTRIPETAL_MAX = 2.0  # m/s^2, PX4 keeps the centripetal acceleration below this
DEFAULT_RADIUS = 10.0  # m, a DO_ORBIT with a NaN radius when not orbiting
DEFAULT_SPEED = 1.0  # m/s, PX4's "slow (1 m/s) clockwise orbit"
ON_CIRCLE = 0.5  # m: within this of the circle the tangential speed may build up
OFF_CIRCLE = 2.0  # m: farther than this (a new centre or radius) it winds down, the circle is approached again
CENTRE_DEADBAND = 0.5  # m: this close to the centre "front to the centre" has no direction; the yaw is kept

# ORBIT_YAW_BEHAVIOUR
YAW_FRONT_TO_CENTRE = 0
YAW_INITIAL_HEADING = 1
YAW_UNCONTROLLED = 2
YAW_FRONT_TANGENT = 3
YAW_RC_CONTROLLED = 4
YAW_UNCHANGED = 5
YAW_BEHAVIOURS = {
    YAW_FRONT_TO_CENTRE: "front to centre",
    YAW_INITIAL_HEADING: "initial heading",
    YAW_UNCONTROLLED: "uncontrolled",
    YAW_FRONT_TANGENT: "front tangent",
}


@dataclass(frozen=True)
class OrbitRequest:
    """A DO_ORBIT as the commander takes it; None = NaN (keep the orbit's, or the default / here)."""

    radius: float | None = None  # m, signed: positive clockwise seen from above
    speed: float | None = None  # m/s, tangential
    yaw_behaviour: int | None = None
    centre: tuple[float, float] | None = None  # local NED north, east
    z: float | None = None  # local NED down of the circle


def _sign(x: float) -> float:
    return 1.0 if x >= 0.0 else -1.0


class OrbitMode(NavigatorMode):
    mode = Mode.ORBIT

    def __init__(self, nav):
        super().__init__(nav)
        self.tracker = SetpointTracker()
        self.centre = (0.0, 0.0)
        self.z = 0.0
        self.radius = DEFAULT_RADIUS  # signed
        self.speed = DEFAULT_SPEED  # the commanded speed, within the limits
        self.yaw_behaviour = YAW_FRONT_TO_CENTRE
        self.initial_heading = 0.0
        self.s = 0.0  # tangential speed of the reference, m/s
        self.s_dot = 0.0  # its rate, m/s^2
        self.on_circle = False
        self._pending: OrbitRequest | None = None  # the request that enters the mode

    @property
    def target(self) -> Vec3:
        return self.tracker.p

    # ------------------------------------------------------------ commands
    def refusal(self) -> CommandResult | None:
        if self._pending is None:
            return denied("Orbit denied: send MAV_CMD_DO_ORBIT (centre, radius)")
        return None

    def speed_limit(self, radius: float) -> float:
        p = self.nav.params
        a_c = min(CENTRIPETAL_MAX, 0.8 * p["MPC_ACC_HOR"])
        return min(SPEED_MAX, p["MPC_XY_VEL_MAX"], math.sqrt(a_c * abs(radius)))

    def check(self, req: OrbitRequest, e: Estimate, home: Vec3 | None, orbiting: bool) -> CommandResult:
        """Refuse a bad request (nothing changes), else keep it for :meth:`take` (entering or orbiting)."""
        for name, v in (("radius", req.radius), ("velocity", req.speed), ("altitude", req.z)):
            if v is not None and not math.isfinite(v):
                return denied(f"Orbit denied: {name} not finite")
        if req.centre is not None and not all(math.isfinite(c) for c in req.centre):
            return denied("Orbit denied: centre not finite")
        if req.radius is not None and not (RADIUS_MIN <= abs(req.radius) <= RADIUS_MAX):
            return denied(f"Orbit denied: radius {abs(req.radius):g} m, must be {RADIUS_MIN:g} to {RADIUS_MAX:g} m")
        if req.speed is not None and req.speed < 0.0:
            return denied("Orbit denied: velocity negative (the radius's sign gives the direction)")
        yb = req.yaw_behaviour
        if yb == YAW_RC_CONTROLLED:
            return denied("Orbit denied: yaw behaviour RC controlled needs an RC (none here)")
        if yb is not None and yb not in YAW_BEHAVIOURS and yb != YAW_UNCHANGED:
            return denied(f"Orbit denied: yaw behaviour {yb} unknown")
        centre = req.centre if req.centre is not None else (self.centre if orbiting else e.position[:2])
        z = req.z if req.z is not None else (self.z if orbiting else e.position[2])
        bad = target_refusal("Orbit denied", (centre[0], centre[1], z), home if home is not None else (0.0, 0.0, 0.0))
        if bad is not None:
            return denied(bad)
        radius = req.radius if req.radius is not None else (self.radius if orbiting else DEFAULT_RADIUS)
        speed = req.speed if req.speed is not None else (self.speed if orbiting else DEFAULT_SPEED)
        if yb is None or yb == YAW_UNCHANGED:
            yb = self.yaw_behaviour if orbiting else YAW_FRONT_TO_CENTRE
        self._pending = OrbitRequest(radius, speed, yb, (centre[0], centre[1]), z)
        limit = self.speed_limit(radius)
        if speed > limit:
            return CommandResult(
                Result.ACCEPTED, f"Orbit: {speed:.1f} m/s limited to {limit:.1f} m/s on a {abs(radius):g} m radius"
            )
        return ACCEPTED

    def take(self, e: Estimate, entering: bool = False) -> None:
        """Fly the checked request from now on (entering the mode, or a new DO_ORBIT while orbiting)."""
        req, self._pending = self._pending, None
        if req is None:
            return
        self.centre, self.z, self.radius = req.centre, req.z, req.radius
        self.speed = min(cast(float, req.speed), self.speed_limit(cast(float, req.radius)))  # check() filled both
        if entering or req.yaw_behaviour != self.yaw_behaviour:
            self.initial_heading = euler_from_rot(e.R)[2]
        self.yaw_behaviour = req.yaw_behaviour

    def activate(self, e: Estimate) -> None:
        self.nav.configure(self.tracker)
        self.tracker.reset(*self.nav.start)
        self.s = self.s_dot = 0.0
        self.on_circle = False
        self.take(e, entering=True)

    def cruise_changed(self) -> str:
        return "Change speed: Orbit keeps its speed; send DO_ORBIT with the new one"

    def hold_on_ground(self, e: Estimate) -> None:
        self.tracker.reset(e.position)

    rest = hold_on_ground  # at arming, as each step on the ground: the reference at the vehicle

    # ---------------------------------------------------------------- step
    def _ramp_speed(self, target: float, radius: float, dt: float) -> None:
        """``s`` toward ``target``: its rate within the tangential acceleration left beside the
        centripetal one, the rate's change within MPC_JERK_AUTO (no overshoot)."""
        p = self.nav.params
        a_lim, jerk = p["MPC_ACC_HOR"], p["MPC_JERK_AUTO"]
        a_c = self.s * self.s / radius
        a_t = min(0.5 * a_lim, math.sqrt(max(0.0, a_lim * a_lim - a_c * a_c)))
        s, self.s_dot = ramp(self.s, self.s_dot, target, a_t, jerk, dt)
        self.s = max(0.0, s)

    def step(self, e: Estimate, dt: float) -> ReferenceSample:
        nav = self.nav
        t = self.tracker
        cn, ce = self.centre
        R = abs(self.radius)
        d = _sign(self.radius)
        dn, de = t.p[0] - cn, t.p[1] - ce
        rho = math.hypot(dn, de)
        if rho > 1e-6:
            ux, uy = dn / rho, de / rho
        else:  # at the centre: out along the heading
            ux, uy = math.cos(nav.yaw_ref), math.sin(nav.yaw_ref)
        err = abs(rho - R)
        if not self.on_circle and err < ON_CIRCLE:
            self.on_circle = True
        elif self.on_circle and err > OFF_CIRCLE:
            self.on_circle = False
        self._ramp_speed(self.speed if self.on_circle else 0.0, R, dt)
        s, s_dot = self.s, self.s_dot
        tx, ty = -uy * d, ux * d  # clockwise (d = +1) is north -> east seen from above
        a_c = s * s / R
        approach = None if self.on_circle else nav.params["MPC_XY_CRUISE"]  # PX4's circle approach
        p, v, a = t.step(
            dt,
            (cn + ux * R, ce + uy * R, self.z),
            (tx * s, ty * s, 0.0),
            (tx * s_dot - ux * a_c, ty * s_dot - uy * a_c, 0.0),
            approach,
        )
        yb = self.yaw_behaviour
        if yb == YAW_FRONT_TO_CENTRE and rho > CENTRE_DEADBAND:
            nav.yaw_target = math.atan2(-uy, -ux)
        elif yb == YAW_FRONT_TANGENT:
            nav.yaw_target = math.atan2(ty, tx)
        elif yb == YAW_INITIAL_HEADING:
            nav.yaw_target = wrap(self.initial_heading)
        return ReferenceSample(p, v, a, nav.step_yaw(dt))
