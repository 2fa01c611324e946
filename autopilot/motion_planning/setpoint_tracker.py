"""A reference that follows a stream of setpoints within speed, acceleration and jerk limits.

Offboard setpoints come as any mix of position, velocity and acceleration,
and a client may send anything: a position 50 m away, a velocity step from
rest, a trajectory it shaped itself. :class:`SetpointTracker` turns each
into a reference (p, v, a) for the geometric controller the way PX4's
position controller treats its setpoints, as a cascade:

- position error -> velocity: ``v_des = v_sp + u s(d)`` toward the setpoint
  at distance ``d``, with ``s = min(k_p d, sqrt(a_max d))`` (proportional
  near, a braking profile at half the acceleration limit far away, so it
  stops without overshoot); velocity alone: ``v_des = v_sp``;
- ``v_des`` within MPC_XY_VEL_MAX (horizontal norm) and MPC_Z_VEL_MAX_UP /
  _DN;
- velocity error -> acceleration: ``a_des = a_sp + k_v (v_des - v)``, within
  MPC_ACC_HOR / MPC_ACC_VERT, and falling toward zero as a speed limit
  nears (``k_v`` times the speed left); acceleration alone: ``a_des = a_sp``;
- the reference's acceleration moves toward ``a_des`` at most MPC_JERK_MAX.

A consistent trajectory (``p = p_sp``, ``v = v_sp``, ``a = a_sp``, inside
the limits) is followed exactly, with no lag; anything else is reached as
fast as the limits allow. With ``k_v = 4 k_p`` the linear part is critically
damped.
"""

from __future__ import annotations

import math
from typing import cast

from trisitl_foundation.compiled import hypot, jitable, pmax, pmin
from trisitl_foundation.rotations import Vec3

K_P = 1.0  # 1/s, position error -> velocity
K_V = 4.0  # 1/s, velocity error -> acceleration
REST_POSITION_SQ = 1e-8  # (1e-4 m)^2: within this of a position setpoint, still, the reference rests on it
REST_SPEED_SQ = 1e-8
REST_ACCEL_SQ = 1e-6
ZERO = _ZERO = (0.0, 0.0, 0.0)  # one tuple: ``v is ZERO`` tells a resting reference cheaply

# what tracker_step did: moved the reference, left it resting where it was, or snapped it onto the setpoint
MOVED, RESTING, SNAPPED = 0, 1, 2

Limits = tuple[float, float, float, float, float, float]  # v_xy, v_up, v_down, a_xy, a_z, jerk (set_limits' order)


@jitable
def toward_speed_limits(lim, v, a):
    """No acceleration that would carry the speed past a limit: approaching one, the
    acceleration along it falls as ``K_V`` times the speed still left (so it reaches zero
    smoothly, within the jerk limit, instead of being cut at the limit)."""
    ax, ay, az = a
    az = pmin(az, K_V * (lim[2] - v[2]))
    az = pmax(az, K_V * (-lim[1] - v[2]))
    h = hypot(v[0], v[1])
    if h > 1e-9:
        ux, uy = v[0] / h, v[1] / h
        along = ax * ux + ay * uy
        cap = K_V * (lim[0] - h)
        if along > cap:
            ax, ay = ax - (along - cap) * ux, ay - (along - cap) * uy
    return ax, ay, az


@jitable
def speed_limited(lim, v):
    """``v`` within MPC_XY_VEL_MAX (its horizontal norm) and MPC_Z_VEL_MAX_UP / _DN."""
    h = hypot(v[0], v[1])
    vx, vy = (v[0], v[1]) if h <= lim[0] else (v[0] * lim[0] / h, v[1] * lim[0] / h)
    return vx, vy, pmax(-lim[1], pmin(lim[2], v[2]))


@jitable
def accel_limited(lim, a):
    """``a`` within MPC_ACC_HOR (its horizontal norm) and MPC_ACC_VERT."""
    h = hypot(a[0], a[1])
    ax, ay = (a[0], a[1]) if h <= lim[3] else (a[0] * lim[3] / h, a[1] * lim[3] / h)
    return ax, ay, pmax(-lim[4], pmin(lim[4], a[2]))


@jitable
def integrate(lim, p, v, a, dt, a_des):
    """The acceleration toward ``a_des`` at most ``jerk dt``, the speed within its limits, the
    position by the trapezoid rule; the new (p, v, a)."""
    dax, day, daz = a_des[0] - a[0], a_des[1] - a[1], a_des[2] - a[2]
    n = math.sqrt(dax * dax + day * day + daz * daz)
    jl = lim[5] * dt
    if n > jl:
        dax, day, daz = dax * jl / n, day * jl / n, daz * jl / n
    a = (a[0] + dax, a[1] + day, a[2] + daz)
    v_new = speed_limited(lim, (v[0] + a[0] * dt, v[1] + a[1] * dt, v[2] + a[2] * dt))
    p = (
        p[0] + 0.5 * (v[0] + v_new[0]) * dt,
        p[1] + 0.5 * (v[1] + v_new[1]) * dt,
        p[2] + 0.5 * (v[2] + v_new[2]) * dt,
    )
    return p, v_new, a


@jitable
def tracker_step(
    lim, p, v, a, dt, has_position, position, has_velocity, velocity, has_acceleration, acceleration, speed
):
    """:meth:`SetpointTracker.step` on values: the reference (p, v, a) ``dt`` s toward the setpoint
    (``position``, ``velocity``, ``acceleration``, each flown when its ``has_`` flag is set;
    ``speed`` > 0 caps the speed toward a position). Returns (what it did, p, v, a): MOVED,
    RESTING (at rest on the position setpoint: unchanged) or SNAPPED (arrived: onto it, at rest)."""
    if has_position and not has_velocity and not has_acceleration:
        if (
            p[0] == position[0]
            and p[1] == position[1]
            and p[2] == position[2]
            and v[0] == 0.0
            and v[1] == 0.0
            and v[2] == 0.0
            and a[0] == 0.0
            and a[1] == 0.0
            and a[2] == 0.0
        ):
            return RESTING, p, v, a
        ex, ey, ez = position[0] - p[0], position[1] - p[1], position[2] - p[2]
        if (
            ex * ex + ey * ey + ez * ez < REST_POSITION_SQ
            and v[0] * v[0] + v[1] * v[1] + v[2] * v[2] < REST_SPEED_SQ
            and a[0] * a[0] + a[1] * a[1] + a[2] * a[2] < REST_ACCEL_SQ
        ):
            # arrived: snap (a step of at most 1e-4 m, 1e-4 m/s, 1e-3 m/s^2), then rest
            return SNAPPED, position, _ZERO, _ZERO
    a_ff = acceleration if has_acceleration else _ZERO
    if has_position:
        v_ff = velocity if has_velocity else _ZERO
        ex, ey, ez = position[0] - p[0], position[1] - p[1], position[2] - p[2]
        d = math.sqrt(ex * ex + ey * ey + ez * ez)
        if d > 1e-9:
            a_line = pmin(lim[3], lim[4])
            s = pmin(K_P * d, math.sqrt(a_line * d))
            if speed > 0.0:
                s = pmin(s, speed)
            s /= d
            v_des = (v_ff[0] + ex * s, v_ff[1] + ey * s, v_ff[2] + ez * s)
        else:
            v_des = v_ff
    else:
        v_des = velocity
    if has_position or has_velocity:
        v_des = speed_limited(lim, v_des)
        a_des = (
            a_ff[0] + K_V * (v_des[0] - v[0]),
            a_ff[1] + K_V * (v_des[1] - v[1]),
            a_ff[2] + K_V * (v_des[2] - v[2]),
        )
    else:
        a_des = a_ff
    p, v, a = integrate(lim, p, v, a, dt, accel_limited(lim, toward_speed_limits(lim, v, a_des)))
    return MOVED, p, v, a


class SetpointTracker:
    """The reference (``p``, ``v``, ``a``) of a setpoint stream; its arithmetic is the jitable
    functions above, so a batch of trackers stepped in a kernel (the vector environments of
    :mod:`trisitl.rl.vector`) flies the same references."""

    def __init__(self):
        self.p: Vec3 = _ZERO
        self.v: Vec3 = _ZERO
        self.a: Vec3 = _ZERO
        self.set_limits(5.0, 2.0, 1.0, 2.0, 2.0, 8.0)

    def set_limits(self, v_xy: float, v_up: float, v_down: float, a_xy: float, a_z: float, jerk: float) -> None:
        self.limits: Limits = (float(v_xy), float(v_up), float(v_down), float(a_xy), float(a_z), float(jerk))

    @property
    def jerk(self) -> float:
        """The jerk limit, m/s^3 (MPC_JERK_MAX; a mission's smoother sets MPC_JERK_AUTO)."""
        return self.limits[5]

    @jerk.setter
    def jerk(self, value: float) -> None:
        self.limits = (*self.limits[:5], float(value))

    def braked(self) -> bool:
        """Still (below 5 cm/s)."""
        v = self.v
        return v[0] * v[0] + v[1] * v[1] + v[2] * v[2] < 0.0025

    def reset(self, position: Vec3, velocity: Vec3 = _ZERO, acceleration: Vec3 = _ZERO) -> None:
        self.p, self.v, self.a = (
            cast(Vec3, tuple(position)),
            cast(Vec3, tuple(velocity)),
            cast(Vec3, tuple(acceleration)),
        )

    def _speed_limited(self, v: Vec3) -> Vec3:
        return speed_limited(self.limits, v)

    def _accel_limited(self, a: Vec3) -> Vec3:
        return accel_limited(self.limits, a)

    def step(
        self,
        dt: float,
        position: Vec3 | None,
        velocity: Vec3 | None,
        acceleration: Vec3 | None,
        speed: float | None = None,
    ) -> tuple[Vec3, Vec3, Vec3]:
        """Advance ``dt`` s toward the setpoint (None: not given); returns (p, v, a). ``speed``
        caps the speed toward a position (a goto's or a mission's speed)."""
        done, p, v, a = tracker_step(
            self.limits,
            self.p,
            self.v,
            self.a,
            dt,
            position is not None,
            position or _ZERO,
            velocity is not None,
            velocity or _ZERO,
            acceleration is not None,
            acceleration or _ZERO,
            speed if speed is not None else 0.0,
        )
        if done == RESTING:
            return self.p, self.v, self.a
        if done == SNAPPED:
            self.p, self.v, self.a = cast(Vec3, tuple(position)), _ZERO, _ZERO  # type: ignore[arg-type]  # snapped: a position was given
            return self.p, _ZERO, _ZERO
        self.p, self.v, self.a = p, v, a
        return p, v, a

    def _integrate(self, dt: float, a_des: Vec3) -> tuple[Vec3, Vec3, Vec3]:
        """:func:`integrate` from the tracker's reference; the new (p, v, a), kept."""
        self.p, self.v, self.a = integrate(self.limits, self.p, self.v, self.a, dt, a_des)
        return self.p, self.v, self.a
