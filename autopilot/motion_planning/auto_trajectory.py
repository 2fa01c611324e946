"""Waypoints flown through as PX4 flies them, pure: the speed a waypoint may be passed at and the
velocity setpoint toward it.

PX4's multicopter auto flight task (FlightTaskAuto with PositionSmoothing and TrajectoryConstraints,
PX4-Autopilot ``src/lib/motion_planning/``) steers along the triplet (previous, current, next) of
waypoints: each control step it asks for a velocity toward the current waypoint whose size is

- the most the vehicle may fly and still slow down, within MPC_ACC_HOR and MPC_JERK_AUTO, to the speed
  it may carry through the waypoint (``max_speed_from_distance``: PX4's ``computeMaxSpeedFromDistance``,
  a constant deceleration after a delay of ``2 a / j``);
- that speed at the waypoint is, with a next waypoint, the speed of a circle tangent to both legs at the
  acceptance radius with the centripetal acceleration MPC_XY_TRAJ_P x MPC_ACC_HOR
  (``max_speed_in_turn``: ``sqrt(a R tan(alpha / 2))``, alpha the angle between the legs at the
  waypoint: 180 deg straight on, 90 deg for a right-angle corner), within the cruise speed and the
  speed the next leg allows; without a next waypoint (a stop) it is zero;
- within the cruise speed (MPC_XY_CRUISE, DO_CHANGE_SPEED).

While the vehicle turns (its velocity more than ~11 deg off the direction to the waypoint), the
velocity points at an L1 point on the leg (max(R, 5 m) ahead) and its size is held at most what it was
when the turn began, so a corner is rounded inside the acceptance radius at the corner speed. The
vertical speed is limited the same way along the altitude change (MPC_ACC_VERT, MPC_Z_VEL_MAX_UP/_DN),
and the 3D direction scaled so both limits hold (a climbing leg stays straight).

The velocity setpoint goes through the jerk-limited :class:`autopilot.motion_planning.setpoint_tracker.SetpointTracker`
(the mission mode's, within the MPC_* limits), as PX4's goes through its velocity smoothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from trisitl_foundation.rotations import Vec3

from autopilot.motion_planning.setpoint_tracker import SetpointTracker

L1_MIN = 5.0  # m: PX4's L1 distance floor on the leg while turning
TURNING_COS = 0.98  # velocity this far off the direction to the waypoint (~11.5 deg): turning
TURNING_SPEED = 0.2  # m/s: slower than this is never turning
SAME_POINT = 1e-3  # m: waypoints this close are one point
ALPHA_MAX = math.pi - 1.1920929e-07  # PX4 keeps the angle below pi (FLT_EPSILON): tan(alpha / 2) finite


@dataclass(frozen=True)
class WaypointLimits:
    """What shapes the flight through waypoints (PX4's names)."""

    cruise: float  # m/s, MPC_XY_CRUISE or DO_CHANGE_SPEED
    acc_xy: float  # m/s^2, MPC_ACC_HOR
    acc_z: float  # m/s^2, MPC_ACC_VERT
    jerk: float  # m/s^3, MPC_JERK_AUTO
    v_up: float  # m/s, MPC_Z_VEL_MAX_UP
    v_down: float  # m/s, MPC_Z_VEL_MAX_DN
    radius: float  # m, the waypoint's acceptance radius (NAV_ACC_RAD unless the item gives one)
    traj_p: float  # MPC_XY_TRAJ_P: the share of MPC_ACC_HOR a corner may take as centripetal acceleration


def max_speed_from_distance(jerk: float, accel: float, distance: float, final_speed: float) -> float:
    """The fastest the vehicle may go ``distance`` m before a point it must pass at ``final_speed``:
    ``v^2 = final^2 + 2 a (d - v 2 a / j)`` solved for v (never below ``final_speed``)."""
    b = 4.0 * accel * accel / jerk
    c = -2.0 * accel * distance - final_speed * final_speed
    return max(0.5 * (-b + math.sqrt(b * b - 4.0 * c)), final_speed)


def max_speed_in_turn(alpha: float, accel: float, radius: float) -> float:
    """The speed on the circle tangent to two legs meeting at ``alpha`` rad, ``radius`` m from the
    corner on each, at the centripetal acceleration ``accel``."""
    return math.sqrt(max(0.0, accel * radius * math.tan(alpha / 2.0)))


def _unit2(x: float, y: float) -> tuple[float, float]:
    n = math.hypot(x, y)
    return (x / n, y / n) if n > 1e-9 else (0.0, 0.0)


def leg_angle(start: Vec3, target: Vec3, nxt: Vec3) -> float:
    """The horizontal angle at ``target`` between the legs from ``start`` and to ``nxt`` (pi: straight on)."""
    a = _unit2(target[0] - start[0], target[1] - start[1])
    b = _unit2(target[0] - nxt[0], target[1] - nxt[1])
    return min(math.acos(max(-1.0, min(1.0, a[0] * b[0] + a[1] * b[1]))), ALPHA_MAX)


def corner_speed(start: Vec3, target: Vec3, nxt: Vec3 | None, exit_speed: float, lim: WaypointLimits) -> float:
    """The horizontal speed ``target`` may be passed at on the way from ``start`` to ``nxt`` (None: a stop)."""
    if nxt is None:
        return 0.0
    d = math.hypot(target[0] - nxt[0], target[1] - nxt[1])
    if d <= SAME_POINT or d < lim.radius:  # PX4: no next leg, or the next waypoint inside the acceptance radius
        return 0.0
    turn = max_speed_in_turn(leg_angle(start, target, nxt), lim.traj_p * lim.acc_xy, lim.radius)
    return min(turn, exit_speed, lim.cruise)


def _start_speed(start: Vec3, target: Vec3, nxt: Vec3 | None, exit_speed: float, lim: WaypointLimits) -> float:
    at_target = corner_speed(start, target, nxt, exit_speed, lim)
    d = math.hypot(target[0] - start[0], target[1] - start[1])
    return min(lim.cruise, max_speed_from_distance(lim.jerk, lim.acc_xy, d, at_target))


def xy_speed(p: Vec3, target: Vec3, nxt: Vec3 | None, lim: WaypointLimits) -> float:
    """The horizontal speed to fly at ``p`` toward ``target`` (then ``nxt``): PX4's speed from the
    waypoints, backwards from a stop at ``nxt``."""
    exit_speed = _start_speed(target, nxt, None, 0.0, lim) if nxt is not None else 0.0
    return _start_speed(p, target, nxt, exit_speed, lim)


def z_speed(p: Vec3, target: Vec3, nxt: Vec3 | None, lim: WaypointLimits) -> float:
    """The vertical speed to fly at ``p`` toward ``target``: the altitude change braked to the vertical
    speed the next leg allows (zero when it keeps the altitude), within MPC_Z_VEL_MAX_UP / _DN."""
    dz = target[2] - p[2]
    v_max = lim.v_down if dz > 0.0 else lim.v_up
    arrival = 0.0
    if nxt is not None and abs(target[2] - nxt[2]) > SAME_POINT:
        # the legs in their vertical plane: horizontal distance along the path against height
        h1 = math.hypot(target[0] - p[0], target[1] - p[1])
        h2 = math.hypot(nxt[0] - target[0], nxt[1] - target[1])
        a = _unit2(h1, dz)
        b = _unit2(-h2, target[2] - nxt[2])
        alpha = min(math.acos(max(-1.0, min(1.0, a[0] * b[0] + a[1] * b[1]))), ALPHA_MAX)
        arrival = min(max_speed_in_turn(alpha, lim.acc_z, lim.radius), v_max)
    return min(v_max, max_speed_from_distance(lim.jerk, lim.acc_z, abs(dz), arrival))


def turning(p: Vec3, v: Vec3, target: Vec3, radius: float) -> bool:
    """The reference's horizontal velocity is off the direction to ``target`` (and it is moving, and
    not yet within ``radius`` of it)."""
    speed = math.hypot(v[0], v[1])
    tx, ty = target[0] - p[0], target[1] - p[1]
    d = math.hypot(tx, ty)
    if speed <= TURNING_SPEED or d <= radius:
        return False
    return (v[0] * tx + v[1] * ty) / (speed * d) < TURNING_COS


def l1_point(p: Vec3, prev: Vec3, target: Vec3, radius: float) -> Vec3:
    """The point of the leg ``prev`` -> ``target`` max(``radius``, L1_MIN) from ``p`` ahead along it
    (the target itself once ``p`` is past it)."""
    d = (target[0] - prev[0], target[1] - prev[1], target[2] - prev[2])
    length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    if length <= 1e-9:
        return target
    u = (d[0] / length, d[1] / length, d[2] / length)
    along = (p[0] - prev[0]) * u[0] + (p[1] - prev[1]) * u[1] + (p[2] - prev[2]) * u[2]
    if along >= length:
        return target
    closest = (prev[0] + u[0] * along, prev[1] + u[1] * along, prev[2] + u[2] * along)
    cross = math.dist(closest, p)
    l1 = max(radius, L1_MIN)
    ahead = math.sqrt(l1 * l1 - cross * cross) if l1 > cross else 0.0
    return closest[0] + u[0] * ahead, closest[1] + u[1] * ahead, closest[2] + u[2] * ahead


def _clamp_norm(v: Vec3, norm: float, limit: float, xy: bool) -> Vec3:
    """PX4's clampToXYNorm / clampToZNorm: the whole vector scaled down when its horizontal (``xy``) or
    vertical part exceeds ``limit``; only that part when both are below 0.5 m/s (rounding)."""
    if norm <= 1e-9 or norm <= limit:
        return v
    s = limit / norm
    if limit < 0.5 and norm < 0.5:
        return (v[0] * s, v[1] * s, v[2]) if xy else (v[0], v[1], v[2] * s)
    return v[0] * s, v[1] * s, v[2] * s


class WaypointVelocity:
    """The velocity setpoint through the waypoints, one call per control step. It keeps the speed at
    which the last turn began (PX4's ``_max_speed_previous``) across legs."""

    def __init__(self, speed_before_turn: float = 0.0):
        self.speed_before_turn = speed_before_turn

    def velocity(self, p: Vec3, v: Vec3, prev: Vec3, target: Vec3, nxt: Vec3 | None, lim: WaypointLimits) -> Vec3:
        """Toward ``target`` from the reference at ``p`` moving at ``v``, on the leg from ``prev``."""
        s_xy = xy_speed(p, target, nxt, lim)
        s_z = z_speed(p, target, nxt, lim)
        if turning(p, v, target, lim.radius):
            aim = l1_point(p, prev, target, lim.radius)
            s_xy = min(self.speed_before_turn, s_xy)
        else:
            aim = target
            self.speed_before_turn = s_xy
        d = (aim[0] - p[0], aim[1] - p[1], aim[2] - p[2])
        n = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        if n <= 1e-9:
            return 0.0, 0.0, 0.0
        s = math.sqrt(s_xy * s_xy + s_z * s_z) / n
        out = (d[0] * s, d[1] * s, d[2] * s)
        out = _clamp_norm(out, math.hypot(out[0], out[1]), s_xy, xy=True)
        return _clamp_norm(out, abs(out[2]), s_z, xy=False)


LINEAR_GAIN = 12.0  # 1/s: near the velocity setpoint the acceleration asked is this times the velocity error


class VelocitySmoother(SetpointTracker):
    """The reference (p, v, a) following a stream of velocity setpoints within MPC_ACC_HOR / MPC_ACC_VERT,
    MPC_JERK_AUTO and the speed limits (:meth:`SetpointTracker.set_limits`), as PX4's velocity
    smoothing follows the auto flight task's.

    The acceleration asked for is the one that reaches the setpoint without overshoot once it is
    ramped back to zero at the jerk limit: toward ``v_des - (v + a |a| / (2 j))`` (the velocity error
    left after that ramp), of size ``min(a_max, sqrt(2 j |error|), LINEAR_GAIN |error|)``; the acceleration
    moves half the way toward it, at most ``j dt``, a step. A velocity setpoint that falls as the braking distance
    shrinks (:class:`WaypointVelocity`) is therefore flown to the waypoint without passing it."""

    def __init__(self, start):
        super().__init__()
        self.reset(*start)

    def follow(self, dt: float, v_des: Vec3) -> tuple[Vec3, Vec3, Vec3]:
        """Advance ``dt`` s toward the velocity ``v_des``; returns (p, v, a)."""
        v, a = self.v, self.a
        j = self.jerk
        v_des = self._speed_limited(v_des)
        na = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        k = na / (2.0 * j)
        e = (v_des[0] - v[0] - a[0] * k, v_des[1] - v[1] - a[1] * k, v_des[2] - v[2] - a[2] * k)
        ne = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        if ne > 1e-12:
            size = min(math.sqrt(2.0 * j * ne), LINEAR_GAIN * ne) / ne
            ad = (e[0] * size, e[1] * size, e[2] * size)
        else:
            ad = (0.0, 0.0, 0.0)
        # half the way to the asked acceleration (then at most j dt): on the braking curve the asked
        # acceleration falls by as much as the acceleration rises, and a full step would flip it back
        # and forth by j dt every step
        ad = self._accel_limited(ad)
        return self._integrate(dt, (0.5 * (a[0] + ad[0]), 0.5 * (a[1] + ad[1]), 0.5 * (a[2] + ad[2])))
