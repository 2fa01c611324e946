"""A reference that chases a target point within speed and acceleration limits.

Takeoff, landing, Hold, goto and position-only offboard setpoints all step
the target; the controller must not see the step (with k_x = 5.6 a 2 m step
would ask for an 11 m/s^2 acceleration and a 50 deg tilt). The shaper moves
a reference point ``p`` toward the target along a trapezoidal speed profile
(speed ``min(v_max, sqrt(2 a_max d))`` at distance ``d``, speed changes at
most ``a_max`` per second), starting from any current velocity, and feeds
the controller ``(p, v, a)``. Horizontal and vertical limits differ; on a
slanted line the tighter one scales the whole line.

The trapezoid's acceleration steps between +a_max and -a_max (infinite
jerk); the geometric controller differentiates the desired attitude for its
feedforward, so each step would kick the attitude and make it overshoot
(measured: 36 deg of tilt and 21 % overshoot for a 1 m step). The profile
therefore passes through a critically damped second-order reference model
of natural frequency ``omega`` (``a_f = omega^2 (p - p_f) - 2 omega v_f``):
its impulse response is positive, so the output's speed and acceleration
stay within the profile's limits and it never overshoots a monotone
profile; the acceleration is continuous and the jerk bounded. The price is
a lag of ``2 v / omega`` behind the profile at speed ``v`` (the output
still arrives smoothly). With the velocity fed into the model as well it
would not lag, but then it overshoots wherever the profile's speed drops.
``omega = 0`` turns it off.
"""

from __future__ import annotations

import math

from typing import cast

from trisitl_foundation.rotations import Vec3


class SetpointShaper:
    def __init__(self, v_xy: float, v_up: float, v_down: float, a_xy: float, a_z: float, omega: float = 4.0):
        self.set_limits(v_xy, v_up, v_down, a_xy, a_z)
        self.omega = omega
        self.p: Vec3 = (0.0, 0.0, 0.0)  # the trapezoid
        self.v: Vec3 = (0.0, 0.0, 0.0)
        self.a: Vec3 = (0.0, 0.0, 0.0)
        self.pf: Vec3 = (0.0, 0.0, 0.0)  # the smoothed output
        self.vf: Vec3 = (0.0, 0.0, 0.0)
        self.target: Vec3 = (0.0, 0.0, 0.0)
        self._dt = 0.004  # s, the last step's (a reset starts the profile one such step behind)

    def set_limits(self, v_xy: float, v_up: float, v_down: float, a_xy: float, a_z: float) -> None:
        self.v_xy, self.v_up, self.v_down, self.a_xy, self.a_z = v_xy, v_up, v_down, a_xy, a_z

    def reset(self, position: Vec3, velocity: Vec3 = (0.0, 0.0, 0.0), acceleration: Vec3 = (0.0, 0.0, 0.0)) -> None:
        """Start the output at ``position``, ``velocity`` and ``acceleration`` (continuity across a
        mode change), with no jerk at the first step.

        The smoothed output (``pf``, ``vf``) is put where asked; the profile point is put where
        the reference model would have it after a steady history, ``p - pf = (a + 2 omega v) /
        omega^2`` and ``v_profile - vf = 2 a / omega``, so the model's first acceleration
        ``omega^2 (p - pf) - 2 omega vf`` is ``a`` and its first jerk zero. (Putting the profile
        on the output, as a plain reset would, asks for ``-2 omega v`` at once: -16 m/s^2 at
        2 m/s of climb.) The target is where the profile point stands."""
        pf, vf, a = cast(Vec3, tuple(position)), cast(Vec3, tuple(velocity)), tuple(acceleration)
        self.pf, self.vf = pf, vf
        w = self.omega
        if w > 0.0:
            w2 = w * w
            self.v = v = (vf[0] + 2.0 * a[0] / w, vf[1] + 2.0 * a[1] / w, vf[2] + 2.0 * a[2] / w)
            # the model's next acceleration is taken against the profile point after its next step
            # (``step`` advances p by about v dt first): start that much behind
            dt = self._dt
            self.p = (
                pf[0] + (a[0] + 2.0 * w * vf[0]) / w2 - v[0] * dt,
                pf[1] + (a[1] + 2.0 * w * vf[1]) / w2 - v[1] * dt,
                pf[2] + (a[2] + 2.0 * w * vf[2]) / w2 - v[2] * dt,
            )
        else:
            self.p, self.v = pf, vf
        self.a = (0.0, 0.0, 0.0)
        self.target = self.p

    def _line_limit(self, u: Vec3, vxy: float, vz: float) -> float:
        h = math.hypot(u[0], u[1])
        lim = math.inf
        if h > 1e-9:
            lim = vxy / h
        if abs(u[2]) > 1e-9:
            lim = min(lim, vz / abs(u[2]))
        return lim

    def step(self, dt: float, speed: float | None = None) -> tuple[Vec3, Vec3, Vec3]:
        """Advance ``dt`` s; ``speed`` caps the along-line speed (e.g. a mission speed)."""
        self._dt = dt
        px, py, pz = self.p
        ex, ey, ez = self.target[0] - px, self.target[1] - py, self.target[2] - pz
        d = math.sqrt(ex * ex + ey * ey + ez * ez)
        if d > 1e-9:
            u = (ex / d, ey / d, ez / d)
            vmax = self._line_limit(u, self.v_xy, self.v_down if u[2] > 0 else self.v_up)
            amax = self._line_limit(u, self.a_xy, self.a_z)
            if speed is not None and speed > 0.0:
                vmax = min(vmax, speed)
            s = min(vmax, math.sqrt(2.0 * amax * d), d / dt)
            vd = (u[0] * s, u[1] * s, u[2] * s)
        else:
            vd = (0.0, 0.0, 0.0)
            amax = min(self.a_xy, self.a_z)
        # accelerate toward the desired velocity, within the per-axis limits
        dvx, dvy, dvz = vd[0] - self.v[0], vd[1] - self.v[1], vd[2] - self.v[2]
        hx = math.hypot(dvx, dvy)
        lim = self.a_xy * dt
        if hx > lim:
            dvx, dvy = dvx * lim / hx, dvy * lim / hx
        lim = self.a_z * dt
        if abs(dvz) > lim:
            dvz = math.copysign(lim, dvz)
        v = (self.v[0] + dvx, self.v[1] + dvy, self.v[2] + dvz)
        p = (px + 0.5 * (self.v[0] + v[0]) * dt, py + 0.5 * (self.v[1] + v[1]) * dt, pz + 0.5 * (self.v[2] + v[2]) * dt)
        a = (dvx / dt, dvy / dt, dvz / dt)
        # arrived: snap (no chattering around the target)
        rx, ry, rz = self.target[0] - p[0], self.target[1] - p[1], self.target[2] - p[2]
        if rx * rx + ry * ry + rz * rz < 1e-8 and v[0] * v[0] + v[1] * v[1] + v[2] * v[2] < (amax * dt) ** 2:
            p, v, a = self.target, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        self.p, self.v, self.a = p, v, a
        w = self.omega
        if w <= 0.0:
            self.pf, self.vf = p, v
            return p, v, a
        pf, vf = self.pf, self.vf
        w2, w1 = w * w, 2.0 * w
        af = (w2 * (p[0] - pf[0]) - w1 * vf[0], w2 * (p[1] - pf[1]) - w1 * vf[1], w2 * (p[2] - pf[2]) - w1 * vf[2])
        vf = (vf[0] + af[0] * dt, vf[1] + af[1] * dt, vf[2] + af[2] * dt)
        pf = (pf[0] + vf[0] * dt, pf[1] + vf[1] * dt, pf[2] + vf[2] * dt)
        self.pf, self.vf = pf, vf
        return pf, vf, af

    @property
    def arrived(self) -> bool:
        """The profile is at the target and the smoothed output within 1 cm and 1 cm/s of it."""
        if not (self.p == self.target and self.v == (0.0, 0.0, 0.0)):
            return False
        pf, vf, t = self.pf, self.vf, self.target
        return (pf[0] - t[0]) ** 2 + (pf[1] - t[1]) ** 2 + (pf[2] - t[2]) ** 2 < 1e-4 and vf[0] ** 2 + vf[1] ** 2 + vf[
            2
        ] ** 2 < 1e-4
