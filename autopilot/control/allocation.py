"""Command Signal Resolver: body torque + thrust -> rotor thrusts and tail angle.

Unknowns ``x = (f1, f2, f3, alpha)``. The equations (paper eq 30, corrected
as docs/flight-model.md explains) are

    tau_x = -l3 (f2 - f3)
    tau_y = l1 f1 cos a - l2 (f2 + f3) [+ k f1 sin a]       (exact model)
    tau_z = l1 f1 sin a - k f1 cos a + k (f2 - f3)
    thrust: (f1 sin a)^2 + (f2 + f3 + f1 cos a)^2 = f^2     ("magnitude", eq 30 row 4)
        or  f2 + f3 + f1 cos a = f                           ("vertical", approximation 13)

with ``k = c_Q / c_T`` (the paper's ``c_T/c_Q`` in (31)/(33) is a typo). The
paper's (31) also flips the sign of the ``k (f2 - f3)`` yaw term against its
own eq (9); we follow (9) (docs/flight-model.md), which is what the plant integrates.

Two solvers:

- :class:`NewtonResolver`: Newton-Raphson of eqs (32)-(35) with the Jacobian
  of the equations above, trim initial guess then warm start, iteration cap
  and tolerance as parameters (Table 2: 12 iterations per input).
- :class:`ClosedFormResolver` (default): the torque rows are linear in
  ``(u, w, f2, f3) = (f1 sin a, f1 cos a, f2, f3)``, so a linear solve and one
  quadratic give the exact answer; ``f1 = hypot(u, w)``, ``a = atan2(u, w)``.

Both pass their answer through the same limit stage (:func:`apply_limits`).
By default (``desaturate=True``) a solution outside the limits is replaced by
:func:`desaturate`'s: roll and pitch torques kept exactly, thrust given up
first, then yaw, then the clip (PX4's allocator priority; docs/safety.md).
With ``desaturate=False`` (the original stage): servo travel first (yaw is
given up, roll/pitch/thrust re-solved with the angle fixed), then rotor speed
bounds clipped. Every limit reached is reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from collections.abc import Sequence
from typing import NamedTuple

from trisitl_foundation.airframe import Airframe

Solution = tuple[float, float, float, float]  # (f1, f2, f3, alpha)
THRUST_CONDITIONS = ("magnitude", "vertical")


@dataclass(frozen=True)
class AllocationModel:
    """What the resolver believes about the airframe."""

    l1: float
    l2: float
    l3: float
    k: float  # c_Q / c_T, m
    c_T: float
    pitch_reaction: bool = True  # exact model; False drops k f1 sin(a) from tau_y (the paper's eq 30)
    thrust: str = "magnitude"

    def __post_init__(self):
        if self.thrust not in THRUST_CONDITIONS:
            raise ValueError(f"thrust condition must be one of {THRUST_CONDITIONS}, got {self.thrust!r}")

    @classmethod
    def from_airframe(cls, af: Airframe, *, exact: bool = True, thrust: str = "magnitude") -> "AllocationModel":
        return cls(af.l1, af.l2, af.l3, af.k, af.c_T, pitch_reaction=exact, thrust=thrust)


@dataclass(frozen=True)
class ActuatorLimits:
    rotor_speed_min: float  # rpm
    rotor_speed_max: float  # rpm
    servo_angle_max: float  # rad

    @classmethod
    def from_airframe(cls, af: Airframe) -> "ActuatorLimits":
        a = af.actuators
        return cls(a.rotor_speed_min, a.rotor_speed_max, a.servo_angle_max)


class Allocation(NamedTuple):
    """The resolver's answer for one control step (a NamedTuple: made every step, it is cheaper
    to build than a frozen dataclass)."""

    thrusts: tuple[float, float, float]  # N
    servo_angle: float  # rad
    rotor_speeds: tuple[float, float, float]  # rpm
    iterations: int  # Newton updates made (0 for the closed form)
    residual: float  # wrench_error() at the returned, limited solution (N m / N)
    saturated: tuple[bool, bool, bool, bool]  # rotor 1, 2, 3, servo: at (or clipped to) a limit
    thrust_given_up: bool = False  # desaturation moved the thrust off the command to keep roll/pitch
    yaw_given_up: bool = False  # desaturation scaled the yaw torque toward 0

    @property
    def any_saturated(self) -> bool:
        return any(self.saturated)


def equations(model: AllocationModel, x: Sequence[float], torque, thrust: float) -> tuple[float, float, float, float]:
    """Residual ``G(x)`` of eq (30)/(35): model wrench minus the command."""
    f1, f2, f3, a = x
    sa, ca = math.sin(a), math.cos(a)
    u, w = f1 * sa, f1 * ca
    S = f2 + f3
    k = model.k
    ty = model.l1 * w - model.l2 * S + (k * u if model.pitch_reaction else 0.0)
    g4 = u * u + (S + w) ** 2 - thrust * thrust if model.thrust == "magnitude" else S + w - thrust
    return (
        -model.l3 * (f2 - f3) - torque[0],
        ty - torque[1],
        model.l1 * u - k * w + k * (f2 - f3) - torque[2],
        g4,
    )


def wrench_error(model: AllocationModel, x: Sequence[float], torque, thrust: float) -> float:
    """Largest error of the wrench that ``x`` makes: torques in N m, thrust in N.

    Newton iterates on the paper's squared thrust row (eq 35); its
    convergence test and the reported residual use this, in physical units
    (``|G4| = | ||F||^2 - f^2 |`` is ``2 f`` times the thrust error).
    """
    g = equations(model, x, torque, thrust)
    e4 = g[3]
    if model.thrust == "magnitude":
        mag = math.sqrt(max(0.0, e4 + thrust * thrust))
        e4 = mag - thrust
    return max(abs(g[0]), abs(g[1]), abs(g[2]), abs(e4))


def jacobian(model: AllocationModel, x: Sequence[float]):
    """``dG/dx`` (the paper's eq 33, with k = c_Q/c_T and eq 9's yaw signs)."""
    f1, f2, f3, a = x
    sa, ca = math.sin(a), math.cos(a)
    l1, l2, l3, k = model.l1, model.l2, model.l3, model.k
    kp = k if model.pitch_reaction else 0.0
    S = f2 + f3
    rows = [
        [0.0, -l3, l3, 0.0],
        [l1 * ca + kp * sa, -l2, -l2, -l1 * f1 * sa + kp * f1 * ca],
        [l1 * sa - k * ca, k, -k, f1 * (l1 * ca + k * sa)],
    ]
    if model.thrust == "magnitude":
        rows.append([2.0 * (f1 + S * ca), 2.0 * (S + f1 * ca), 2.0 * (S + f1 * ca), -2.0 * S * f1 * sa])
    else:
        rows.append([ca, 1.0, 1.0, -f1 * sa])
    return rows


def _solve4(A, b):
    """Gaussian elimination with partial pivoting; None when singular."""
    M = [row[:] + [bi] for row, bi in zip(A, b)]
    n = 4
    for c in range(n):
        p = max(range(c, n), key=lambda r: abs(M[r][c]))
        if abs(M[p][c]) < 1e-14:
            return None
        if p != c:
            M[c], M[p] = M[p], M[c]
        piv = M[c][c]
        for r in range(c + 1, n):
            f = M[r][c] / piv
            if f:
                Mr, Mc = M[r], M[c]
                for j in range(c, n + 1):
                    Mr[j] -= f * Mc[j]
    x = [0.0] * n
    for r in range(n - 1, -1, -1):
        s = M[r][n] - sum(M[r][j] * x[j] for j in range(r + 1, n))
        x[r] = s / M[r][r]
    return x


def _torque_line(model: AllocationModel, tx: float, ty: float, tz: float):
    """The solutions of the three torque rows: a line in ``w``.

    ``D = f2 - f3``, ``u = u1 w + u0``, ``S = f2 + f3 = s1 w + s0``, ``S + w = p w + s0``."""
    l1, l2, l3, k = model.l1, model.l2, model.l3, model.k
    kp = k if model.pitch_reaction else 0.0
    D = -tx / l3
    b = tz - k * D  # = l1 u - k w
    u1, u0 = k / l1, b / l1  # u = u1 w + u0
    s1 = (l1 + kp * u1) / l2  # S = s1 w + s0
    s0 = (kp * u0 - ty) / l2
    return D, u1, u0, s1, s0, s1 + 1.0


def _w_for_thrust(model: AllocationModel, line, thrust: float) -> float:
    """The thrust row on the torque line: the root with the larger ``w``, or
    the vertex (closest thrust) when there is none."""
    _, u1, u0, _, s0, p = line
    if model.thrust == "magnitude":
        A = u1 * u1 + p * p
        B = u0 * u1 + s0 * p
        C = u0 * u0 + s0 * s0 - thrust * thrust
        disc = B * B - A * C
        return (-B + math.sqrt(disc)) / A if disc > 0.0 else -B / A
    return (thrust - s0) / p


def _on_line(line, w: float) -> Solution:
    D, u1, u0, s1, s0, _ = line
    u = u1 * w + u0
    S = s1 * w + s0
    return (math.hypot(u, w), 0.5 * (S + D), 0.5 * (S - D), math.atan2(u, w))


def closed_form(model: AllocationModel, torque, thrust: float) -> Solution:
    """Exact solution of the equations, no limits (see the module docstring).

    With ``D = f2 - f3``, ``S = f2 + f3``: ``D = -tau_x / l3``; the yaw row
    gives ``u`` affine in ``w``; the pitch row gives ``S`` affine in ``w``;
    the thrust condition is then a quadratic (or linear) equation in ``w``,
    of which the root with the larger ``w`` (rotor 1 pushing up) is taken.
    When the thrust is too small for the torques the quadratic has no real
    root and its vertex (closest thrust) is used.
    """
    line = _torque_line(model, torque[0], torque[1], torque[2])
    return _on_line(line, _w_for_thrust(model, line, thrust))


def _feasible_w(line, fmin: float, fmax: float, tan_amax: float) -> tuple[float, float]:
    """``[w_lo, w_hi]`` of the torque line where every actuator is within its
    limits (empty when ``w_lo > w_hi``):

    - rotors 2, 3: ``2 fmin + |D| <= S <= 2 fmax - |D|`` (``S`` rises with ``w``);
    - tail servo: ``|u| <= tan(alpha_max) w`` (two half-planes, ``w >= 0``);
    - rotor 1: ``fmin <= hypot(u, w) <= fmax`` (a quadratic in ``w``; of the
      two pieces left by ``fmin`` the one of larger ``w`` is kept).
    """
    D, u1, u0, s1, s0, _ = line
    aD = abs(D)
    lo = max(0.0, (2.0 * fmin + aD - s0) / s1)
    hi = (2.0 * fmax - aD - s0) / s1
    for c, r in ((tan_amax - u1, u0), (tan_amax + u1, -u0)):  # c w >= r
        if c > 0.0:
            lo = max(lo, r / c)
        elif r > 0.0:
            return 1.0, 0.0  # the servo cannot reach: empty
    # hypot(u, w)^2 = a w^2 + 2 b w + c0
    a = 1.0 + u1 * u1
    b = u0 * u1
    c0 = u0 * u0
    disc = b * b - a * (c0 - fmax * fmax)
    if disc < 0.0:
        return 1.0, 0.0
    r = math.sqrt(disc)
    lo, hi = max(lo, (-b - r) / a), min(hi, (-b + r) / a)
    disc = b * b - a * (c0 - fmin * fmin)
    if disc > 0.0:
        lo = max(lo, (-b + math.sqrt(disc)) / a)
    return lo, hi


YAW_BISECTIONS = 30  # yaw kept to 2^-30 of the command when it has to be given up


def desaturate(model: AllocationModel, limits: ActuatorLimits, torque, thrust: float) -> tuple[Solution, bool, float]:
    """The solution within the actuator limits that keeps roll and pitch torque.

    Priority (PX4's control allocator): roll and pitch are kept; the thrust
    is given up first (the feasible thrust closest to the command, on the
    same torque line); if no thrust makes the torques feasible the yaw torque
    is scaled toward 0 (the largest feasible fraction, by bisection); only if
    no yaw works either is the zero-yaw solution at the closest thrust left
    to the clip. Returns ``(solution, thrust given up, yaw fraction kept)``.
    See docs/safety.md ("Desaturation").
    """
    tx, ty, tz = torque
    fmin = model.c_T * limits.rotor_speed_min**2
    fmax = model.c_T * limits.rotor_speed_max**2
    t_a = math.tan(limits.servo_angle_max)
    line = _torque_line(model, tx, ty, tz)
    lo, hi = _feasible_w(line, fmin, fmax, t_a)
    keep = 1.0
    if lo > hi:  # no thrust works with this yaw: give yaw up
        line = _torque_line(model, tx, ty, 0.0)
        lo, hi = _feasible_w(line, fmin, fmax, t_a)
        keep = 0.0
        if lo > hi:  # nor without yaw: closest point between the conflicting bounds, clipped later
            lo, hi = hi, lo
        else:
            bad = 1.0
            for _ in range(YAW_BISECTIONS):
                mid = 0.5 * (keep + bad)
                ln = _torque_line(model, tx, ty, mid * tz)
                l2, h2 = _feasible_w(ln, fmin, fmax, t_a)
                if l2 <= h2:
                    keep, line, lo, hi = mid, ln, l2, h2
                else:
                    bad = mid
    w_cmd = _w_for_thrust(model, line, thrust)
    w = min(max(w_cmd, lo), hi)
    return _on_line(line, w), w != w_cmd, keep


def solve_fixed_servo(model: AllocationModel, torque, thrust: float, alpha: float) -> Solution:
    """Roll, pitch and thrust with the tail angle held at ``alpha`` (yaw dropped)."""
    tx, ty, _ = torque
    l1, l2, l3 = model.l1, model.l2, model.l3
    kp = model.k if model.pitch_reaction else 0.0
    sa, ca = math.sin(alpha), math.cos(alpha)
    D = -tx / l3
    # S = (a f1 - ty) / l2 with a = l1 cos + kp sin;  S + f1 cos = beta f1 - gamma
    beta = (l1 * ca + kp * sa) / l2 + ca
    gamma = ty / l2
    if model.thrust == "magnitude":
        A = sa * sa + beta * beta
        disc = (beta * gamma) ** 2 - A * (gamma * gamma - thrust * thrust)
        f1 = (beta * gamma + math.sqrt(disc)) / A if disc > 0.0 else beta * gamma / A
    else:
        f1 = (thrust + gamma) / beta
    S = ((l1 * ca + kp * sa) * f1 - ty) / l2
    return (f1, 0.5 * (S + D), 0.5 * (S - D), alpha)


def hover_trim(model: AllocationModel, weight: float) -> Solution:
    """Zero torque at thrust ``weight``: the paper's trim initial guess.

    For Table 1: alpha = atan(k/l1) = 0.05616 rad, f1 = 5.4914 N, f2 = f3 = 2.7501 N.
    """
    return closed_form(model, (0.0, 0.0, 0.0), weight)


def apply_limits(
    model: AllocationModel,
    limits: ActuatorLimits,
    torque,
    thrust: float,
    x: Solution,
    iterations: int,
    desaturate_: bool = False,
) -> Allocation:
    """Honour servo travel and rotor speed bounds, and report what saturated.

    ``desaturate_``: a solution outside the limits is replaced by
    :func:`desaturate`'s (roll and pitch kept) instead of the clip below."""
    f1, f2, f3, a = x
    isfinite = math.isfinite
    t0, t1, t2 = torque
    # a finite sum means every term is finite (an inf or NaN makes the sum one): one call in the usual case
    if not isfinite(f1 + f2 + f3 + a + t0 + t1 + t2 + thrust) and not (
        isfinite(f1)
        and isfinite(f2)
        and isfinite(f3)
        and isfinite(a)
        and isfinite(t0)
        and isfinite(t1)
        and isfinite(t2)
        and isfinite(thrust)
    ):
        # nothing sensible was solved: idle rotors, centred tail, all flagged
        f1 = f2 = f3 = model.c_T * limits.rotor_speed_min**2
        wmin = limits.rotor_speed_min
        return Allocation((f1, f2, f3), 0.0, (wmin, wmin, wmin), iterations, math.inf, (True, True, True, True))
    amax = limits.servo_angle_max
    fmin = model.c_T * limits.rotor_speed_min**2
    fmax = model.c_T * limits.rotor_speed_max**2
    if desaturate_ and not (abs(a) <= amax and fmin <= f1 <= fmax and fmin <= f2 <= fmax and fmin <= f3 <= fmax):
        return _desaturated(model, limits, torque, thrust, iterations, fmin, fmax)
    servo_sat = abs(a) > amax
    if servo_sat:
        f1, f2, f3, a = solve_fixed_servo(model, torque, thrust, math.copysign(amax, a))
    # each rotor: not (f >= fmin) also catches NaN from an infeasible fixed-servo solve
    s1 = not (f1 >= fmin) or f1 > fmax
    if s1:
        f1 = fmin if not (f1 >= fmin) else fmax
    s2 = not (f2 >= fmin) or f2 > fmax
    if s2:
        f2 = fmin if not (f2 >= fmin) else fmax
    s3 = not (f3 >= fmin) or f3 > fmax
    if s3:
        f3 = fmin if not (f3 >= fmin) else fmax
    return _allocation(model, torque, thrust, (f1, f2, f3, a), iterations, (s1, s2, s3, servo_sat))


def _allocation(
    model: AllocationModel,
    torque,
    thrust: float,
    x: Solution,
    iterations: int,
    saturated,
    thrust_given_up: bool = False,
    yaw_given_up: bool = False,
) -> Allocation:
    f1, f2, f3, a = x
    res = wrench_error(model, x, torque, thrust)
    cT = model.c_T
    speeds = (math.sqrt(f1 / cT), math.sqrt(f2 / cT), math.sqrt(f3 / cT))
    return Allocation((f1, f2, f3), a, speeds, iterations, res, saturated, thrust_given_up, yaw_given_up)


AT_LIMIT = 1e-9  # relative: an actuator this close to a bound is reported as at it


def _desaturated(
    model: AllocationModel, limits: ActuatorLimits, torque, thrust: float, iterations: int, fmin: float, fmax: float
) -> Allocation:
    (f1, f2, f3, a), thrust_off, keep = desaturate(model, limits, torque, thrust)
    lo, hi = fmin * (1.0 + AT_LIMIT), fmax * (1.0 - AT_LIMIT)
    sat = (
        not (lo < f1 < hi),
        not (lo < f2 < hi),
        not (lo < f3 < hi),
        abs(a) >= limits.servo_angle_max * (1.0 - AT_LIMIT),
    )
    # the clip: rounding at a bound, or everything when no yaw could make the torques feasible
    f1, f2, f3 = (min(max(f, fmin), fmax) for f in (f1, f2, f3))
    amax = limits.servo_angle_max
    a = min(max(a, -amax), amax)
    return _allocation(model, torque, thrust, (f1, f2, f3, a), iterations, sat, thrust_off, keep < 1.0)


class ClosedFormResolver:
    """Exact closed-form resolver (the default)."""

    name = "closed_form"

    def __init__(self, model: AllocationModel, limits: ActuatorLimits, desaturate: bool = True):
        self.model = model
        self.limits = limits
        self.desaturate = desaturate

    def reset(self) -> None:
        pass

    def resolve(self, torque, thrust: float) -> Allocation:
        x = closed_form(self.model, torque, thrust)
        return apply_limits(self.model, self.limits, torque, thrust, x, 0, self.desaturate)


class NewtonResolver:
    """Newton-Raphson resolver of the paper (eqs 32-35).

    Starts from the hover trim (scaled to the commanded thrust), then
    warm-starts from the previous (unlimited) solution whenever that is the
    closer guess (:meth:`initial_guess`). Stops when :func:`wrench_error` ``<= tolerance`` or after
    ``max_iterations`` updates.
    """

    name = "newton"

    def __init__(
        self,
        model: AllocationModel,
        limits: ActuatorLimits,
        weight: float,
        max_iterations: int = 12,
        tolerance: float = 1e-10,
        warm_start: bool = True,
        desaturate: bool = True,
    ):
        if max_iterations < 1:
            raise ValueError("max_iterations must be at least 1")
        if not (tolerance > 0.0):
            raise ValueError("tolerance must be positive")
        self.model = model
        self.limits = limits
        self.max_iterations = int(max_iterations)
        self.tolerance = float(tolerance)
        self.warm_start = warm_start
        self.desaturate = desaturate
        self.weight = weight
        self.trim = hover_trim(model, weight)
        self._last: Solution | None = None

    def reset(self) -> None:
        self._last = None

    def solve(self, torque, thrust: float, x0: Solution) -> tuple[Solution, int, float]:
        """Unlimited Newton iterations from ``x0``: (solution, iterations, residual)."""
        model = self.model
        x = list(x0)
        G = equations(model, tuple(x), torque, thrust)
        res = wrench_error(model, tuple(x), torque, thrust)
        it = 0
        while res > self.tolerance and it < self.max_iterations:
            dx = _solve4(jacobian(model, tuple(x)), [-g for g in G])
            if dx is None:
                break
            x = [xi + di for xi, di in zip(x, dx)]
            it += 1
            G = equations(model, tuple(x), torque, thrust)
            res = wrench_error(model, tuple(x), torque, thrust)
        return (x[0], x[1], x[2], x[3]), it, res

    def initial_guess(self, torque, thrust: float) -> Solution:
        """The hover trim scaled to the commanded thrust, or the previous
        solution (warm start) when that fits the new command better."""
        f1, f2, f3, a = self.trim
        s = thrust / self.weight if thrust > 0.0 else 1.0
        guess = (f1 * s, f2 * s, f3 * s, a)
        if self.warm_start and self._last is not None:
            model = self.model
            if wrench_error(model, self._last, torque, thrust) < wrench_error(model, guess, torque, thrust):
                return self._last
        return guess

    def resolve(self, torque, thrust: float) -> Allocation:
        x, it, res = self.solve(torque, thrust, self.initial_guess(torque, thrust))
        self._last = x if all(math.isfinite(v) for v in x) else None
        return apply_limits(self.model, self.limits, torque, thrust, x, it, self.desaturate)


def make_resolver(
    kind: str,
    model: AllocationModel,
    limits: ActuatorLimits,
    weight: float,
    max_iterations: int = 12,
    tolerance: float = 1e-10,
    desaturate: bool = True,
):
    if kind in ("closed_form", "closed-form"):
        return ClosedFormResolver(model, limits, desaturate)
    if kind == "newton":
        return NewtonResolver(model, limits, weight, max_iterations, tolerance, desaturate=desaturate)
    raise ValueError(f"unknown resolver {kind!r}: use 'closed_form' or 'newton'")
