"""The follow-me target's motion, smoothed (PX4's follow-target estimator), pure.

FOLLOW_TARGET brings the target's position (and, when the sender gives it,
its velocity) now and then: QGroundControl a few times a second, MAVSDK when
its user sets a location and again every second. Between them the estimate is
predicted at constant acceleration; each position is fused as an
alpha-beta-gamma filter does, each velocity as an alpha-beta filter, with the
gains PX4 derives from FLW_TGT_RS (``responsiveness``): with
``beta = RS^(1/3)``, position gains ``G = 1 - beta^3``, ``H = 1.5 (1 - beta)^2
(1 + beta)``, ``K = 0.5 (1 - beta)^3``; velocity gains with ``0.9 beta``. A
lower RS follows the target's changes sooner, a higher one smooths more of its
noise. A target moving at constant velocity is tracked without a steady error.
With no message for STALE_S the estimate stays where the target was last and
stops moving (PX4). As PX4 throttles its fusions, a position is fused at most
every POS_SPACING_S and a velocity every VEL_SPACING_S, each with its own time
since its last fusion; the same value again (a duplicate, or MAVSDK's resend)
only after twice that. A burst of reports (a sender catching up) is thus one
fusion, not a velocity from a few metres in a millisecond. The sender's
timestamp is no help (MAVSDK 4.1 sends 0).
"""

from __future__ import annotations

import math

from typing import cast

from trisitl_foundation.rotations import Vec3

RS_MIN, RS_MAX = 0.1, 0.9  # PX4 clamps to 0.1..1; at 1 its filter would ignore the target: 0.9 here
POS_SPACING_S = 0.5  # s, at least between position fusions (PX4's MINIMUM_TIME_BETWEEN_POS_FUSIONS_MS)
VEL_SPACING_S = 0.1  # s, between velocity fusions (MINIMUM_TIME_BETWEEN_VEL_FUSIONS_MS); the same value: twice
STALE_S = 3.0  # s without a FOLLOW_TARGET: the target is taken as standing where it was last
ACC_MAX = 20.0  # m/s^2: the estimated acceleration is saturated (PX4's)
DT_MIN, DT_MAX = 1e-3, 20.0  # s, bounds of the time between fusions (PX4's)
_ZERO = (0.0, 0.0, 0.0)


def _gains(rs: float) -> tuple[float, float, float, float, float]:
    b = max(RS_MIN, min(RS_MAX, rs)) ** (1.0 / 3.0)
    bv = 0.9 * b
    return (1.0 - b**3, 1.5 * (1.0 - b) ** 2 * (1.0 + b), 0.5 * (1.0 - b) ** 3, 1.0 - bv * bv, (1.0 - bv) ** 2)


class TargetEstimator:
    """The target's position, velocity and acceleration in local NED; ``p`` is None until the
    first FOLLOW_TARGET."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.p: Vec3 | None = None
        self.v: Vec3 = _ZERO
        self.a: Vec3 = _ZERO
        self.last_t = -math.inf  # plant time of the last FOLLOW_TARGET
        self._pos_t = self._vel_t = -math.inf  # plant time of the last position, velocity fusion
        self._pos_old: Vec3 | None = None  # the last position, velocity fused
        self._vel_old: Vec3 | None = None

    def stale(self, t: float) -> bool:
        return t - self.last_t >= STALE_S

    def predict(self, dt: float, t: float) -> None:
        """Advance the estimate ``dt`` s (at plant time ``t``: stale, it stands still)."""
        if self.p is None:
            return
        if self.stale(t):
            self.v = self.a = _ZERO
            return
        p, v, a = self.p, self.v, self.a
        h = 0.5 * dt * dt
        self.p = (p[0] + v[0] * dt + a[0] * h, p[1] + v[1] * dt + a[1] * h, p[2] + v[2] * dt + a[2] * h)
        self.v = (v[0] + a[0] * dt, v[1] + a[1] * dt, v[2] + a[2] * dt)

    @staticmethod
    def _due(value: Vec3, old: Vec3 | None, since: float, spacing: float) -> bool:
        return since > spacing and (value != old or since > 2.0 * spacing)

    def measure(self, t: float, position: Vec3, velocity: Vec3 | None, rs: float) -> bool:
        """Fuse one FOLLOW_TARGET at plant time ``t``; False when neither its position nor its velocity was
        due for fusion."""
        position = cast(Vec3, tuple(position))
        velocity = cast(Vec3, tuple(velocity)) if velocity is not None else None
        self.last_t = t
        if self.p is None:
            self.p, self.v, self.a = position, velocity or _ZERO, _ZERO
            self._pos_t, self._pos_old = t, position
            if velocity is not None:
                self._vel_t, self._vel_old = t, velocity
            return True
        G, H, K, Gv, Hv = _gains(rs)
        p, v, a = self.p, self.v, self.a
        fused = False
        if self._due(position, self._pos_old, t - self._pos_t, POS_SPACING_S):
            dt = max(DT_MIN, min(DT_MAX, t - self._pos_t))
            self._pos_t, self._pos_old, fused = t, position, True
            e = (position[0] - p[0], position[1] - p[1], position[2] - p[2])
            kv, ka = H / dt, 2.0 * K / (dt * dt)
            p = (p[0] + G * e[0], p[1] + G * e[1], p[2] + G * e[2])
            v = (v[0] + kv * e[0], v[1] + kv * e[1], v[2] + kv * e[2])
            a = (a[0] + ka * e[0], a[1] + ka * e[1], a[2] + ka * e[2])
        if velocity is not None and self._due(velocity, self._vel_old, t - self._vel_t, VEL_SPACING_S):
            dt = max(DT_MIN, min(DT_MAX, t - self._vel_t))
            self._vel_t, self._vel_old, fused = t, velocity, True
            ev = (velocity[0] - v[0], velocity[1] - v[1], velocity[2] - v[2])
            kav = Hv / dt
            v = (v[0] + Gv * ev[0], v[1] + Gv * ev[1], v[2] + Gv * ev[2])
            a = (a[0] + kav * ev[0], a[1] + kav * ev[1], a[2] + kav * ev[2])
        n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        if n > ACC_MAX:
            a = (a[0] * ACC_MAX / n, a[1] * ACC_MAX / n, a[2] * ACC_MAX / n)
        self.p, self.v, self.a = p, v, a
        return fused
