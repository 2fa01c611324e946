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

The equations are written once, on tuples: ``m`` the model
``(l1, l2, l3, k, c_T, pitch_reaction, magnitude)`` (:attr:`AllocationModel.params`), and compiled
into the controller's kernels (trisitl_foundation/compiled.py); :func:`resolve` is the resolver's
kernel on the controller's vectors (autopilot/control/layout.py), which both resolver classes and
the controller call. The functions of the model objects (``closed_form(model, ...)`` ...) are their
Python entry points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from collections.abc import Sequence
from typing import NamedTuple

from trisitl_foundation.airframe import Airframe
from trisitl_foundation.compiled import as_floats, hypot, jitable, kernel, pmax, pmin, py_pow, vector

from autopilot.control.layout import (
    C_T,
    DESATURATE,
    F_MAX,
    F_MIN,
    HAS_LAST,
    ITERATIONS,
    KQ,
    L1,
    L2,
    L3,
    LAST,
    MAGNITUDE,
    MAX_ITERATIONS,
    NEWTON,
    OUTPUT_SIZE,
    PARAM_SIZE,
    PITCH_REACTION,
    RESIDUAL,
    ROTOR_SPEEDS,
    SATURATED,
    SERVO_ANGLE,
    SERVO_MAX,
    SPEED_MAX,
    SPEED_MIN,
    STATE_SIZE,
    TAN_SERVO_MAX,
    THRUST_GIVEN_UP,
    THRUSTS,
    TOLERANCE,
    TRIM,
    WARM_START,
    WEIGHT,
    YAW_GIVEN_UP,
)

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

    @property
    def params(self) -> tuple:
        """``m`` of the kernels: ``(l1, l2, l3, k, c_T, pitch_reaction, magnitude)``."""
        return (
            float(self.l1),
            float(self.l2),
            float(self.l3),
            float(self.k),
            float(self.c_T),
            bool(self.pitch_reaction),
            self.thrust == "magnitude",
        )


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


def _x4(x) -> Solution:
    return (float(x[0]), float(x[1]), float(x[2]), float(x[3]))


def _v3(v) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


# ====================================================================== the equations (kernels)
@jitable
def residual_of(m, x, torque, thrust):
    """Residual ``G(x)`` of eq (30)/(35): model wrench minus the command."""
    l1, l2, l3, k, _, pitch_reaction, magnitude = m
    f1, f2, f3, a = x
    sa, ca = math.sin(a), math.cos(a)
    u, w = f1 * sa, f1 * ca
    S = f2 + f3
    ty = l1 * w - l2 * S + (k * u if pitch_reaction else 0.0)
    g4 = u * u + py_pow(S + w, 2.0) - thrust * thrust if magnitude else S + w - thrust
    return (
        -l3 * (f2 - f3) - torque[0],
        ty - torque[1],
        l1 * u - k * w + k * (f2 - f3) - torque[2],
        g4,
    )


@jitable
def wrench_error_of(m, x, torque, thrust):
    """Largest error of the wrench that ``x`` makes (see :func:`wrench_error`)."""
    g = residual_of(m, x, torque, thrust)
    e4 = g[3]
    if m[6]:  # magnitude
        mag = math.sqrt(pmax(0.0, e4 + thrust * thrust))
        e4 = mag - thrust
    return pmax(pmax(pmax(abs(g[0]), abs(g[1])), abs(g[2])), abs(e4))


@jitable
def jacobian_of(m, x):
    """``dG/dx`` (the paper's eq 33, with k = c_Q/c_T and eq 9's yaw signs)."""
    l1, l2, l3, k, _, pitch_reaction, magnitude = m
    f1, f2, f3, a = x
    sa, ca = math.sin(a), math.cos(a)
    kp = k if pitch_reaction else 0.0
    S = f2 + f3
    if magnitude:
        row4 = (2.0 * (f1 + S * ca), 2.0 * (S + f1 * ca), 2.0 * (S + f1 * ca), -2.0 * S * f1 * sa)
    else:
        row4 = (ca, 1.0, 1.0, -f1 * sa)
    return (
        (0.0, -l3, l3, 0.0),
        (l1 * ca + kp * sa, -l2, -l2, -l1 * f1 * sa + kp * f1 * ca),
        (l1 * sa - k * ca, k, -k, f1 * (l1 * ca + k * sa)),
        row4,
    )


@jitable
def solve4(A, b):
    """Gaussian elimination with partial pivoting: ``(True, x)``, or ``(False, zeros)`` when singular."""
    n = 4
    M = [0.0] * 20  # the augmented matrix [A | b], row-major, 5 columns
    for r in range(n):
        for j in range(n):
            M[5 * r + j] = A[r][j]
        M[5 * r + n] = b[r]
    for c in range(n):
        p = c  # the row of the largest pivot (the first of equals)
        for r in range(c + 1, n):
            if abs(M[5 * r + c]) > abs(M[5 * p + c]):
                p = r
        if abs(M[5 * p + c]) < 1e-14:
            return False, (0.0, 0.0, 0.0, 0.0)
        if p != c:
            for j in range(n + 1):
                M[5 * c + j], M[5 * p + j] = M[5 * p + j], M[5 * c + j]
        piv = M[5 * c + c]
        for r in range(c + 1, n):
            f = M[5 * r + c] / piv
            if f:
                for j in range(c, n + 1):
                    M[5 * r + j] -= f * M[5 * c + j]
    x = [0.0] * n
    for r in range(n - 1, -1, -1):
        s = 0.0
        for j in range(r + 1, n):
            s += M[5 * r + j] * x[j]
        x[r] = (M[5 * r + n] - s) / M[5 * r + r]
    return True, (x[0], x[1], x[2], x[3])


@jitable
def torque_line(m, tx, ty, tz):
    """The solutions of the three torque rows: a line in ``w``.

    ``D = f2 - f3``, ``u = u1 w + u0``, ``S = f2 + f3 = s1 w + s0``, ``S + w = p w + s0``."""
    l1, l2, l3, k, _, pitch_reaction, _ = m
    kp = k if pitch_reaction else 0.0
    D = -tx / l3
    b = tz - k * D  # = l1 u - k w
    u1, u0 = k / l1, b / l1  # u = u1 w + u0
    s1 = (l1 + kp * u1) / l2  # S = s1 w + s0
    s0 = (kp * u0 - ty) / l2
    return D, u1, u0, s1, s0, s1 + 1.0


@jitable
def w_for_thrust(m, line, thrust):
    """The thrust row on the torque line: the root with the larger ``w``, or
    the vertex (closest thrust) when there is none."""
    _, u1, u0, _, s0, p = line
    if m[6]:  # magnitude
        A = u1 * u1 + p * p
        B = u0 * u1 + s0 * p
        C = u0 * u0 + s0 * s0 - thrust * thrust
        disc = B * B - A * C
        return (-B + math.sqrt(disc)) / A if disc > 0.0 else -B / A
    return (thrust - s0) / p


@jitable
def on_line(line, w):
    D, u1, u0, s1, s0, _ = line
    u = u1 * w + u0
    S = s1 * w + s0
    return (hypot(u, w), 0.5 * (S + D), 0.5 * (S - D), math.atan2(u, w))


@jitable
def closed_form_of(m, torque, thrust):
    """Exact solution of the equations, no limits (see :func:`closed_form`)."""
    line = torque_line(m, torque[0], torque[1], torque[2])
    return on_line(line, w_for_thrust(m, line, thrust))


@jitable
def feasible_w(line, fmin, fmax, tan_amax):
    """``[w_lo, w_hi]`` of the torque line where every actuator is within its
    limits (empty when ``w_lo > w_hi``):

    - rotors 2, 3: ``2 fmin + |D| <= S <= 2 fmax - |D|`` (``S`` rises with ``w``);
    - tail servo: ``|u| <= tan(alpha_max) w`` (two half-planes, ``w >= 0``);
    - rotor 1: ``fmin <= hypot(u, w) <= fmax`` (a quadratic in ``w``; of the
      two pieces left by ``fmin`` the one of larger ``w`` is kept).
    """
    D, u1, u0, s1, s0, _ = line
    aD = abs(D)
    lo = pmax(0.0, (2.0 * fmin + aD - s0) / s1)
    hi = (2.0 * fmax - aD - s0) / s1
    for c, r in ((tan_amax - u1, u0), (tan_amax + u1, -u0)):  # c w >= r
        if c > 0.0:
            lo = pmax(lo, r / c)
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
    lo, hi = pmax(lo, (-b - r) / a), pmin(hi, (-b + r) / a)
    disc = b * b - a * (c0 - fmin * fmin)
    if disc > 0.0:
        lo = pmax(lo, (-b + math.sqrt(disc)) / a)
    return lo, hi


YAW_BISECTIONS = 30  # yaw kept to 2^-30 of the command when it has to be given up


@jitable
def desaturate_of(m, fmin, fmax, tan_amax, torque, thrust):
    """:func:`desaturate` on the model tuple and the limits ``fmin``, ``fmax`` (N), ``tan(alpha_max)``."""
    tx, ty, tz = torque
    line = torque_line(m, tx, ty, tz)
    lo, hi = feasible_w(line, fmin, fmax, tan_amax)
    keep = 1.0
    if lo > hi:  # no thrust works with this yaw: give yaw up
        line = torque_line(m, tx, ty, 0.0)
        lo, hi = feasible_w(line, fmin, fmax, tan_amax)
        keep = 0.0
        if lo > hi:  # nor without yaw: closest point between the conflicting bounds, clipped later
            lo, hi = hi, lo
        else:
            bad = 1.0
            for _ in range(YAW_BISECTIONS):
                mid = 0.5 * (keep + bad)
                ln = torque_line(m, tx, ty, mid * tz)
                l2, h2 = feasible_w(ln, fmin, fmax, tan_amax)
                if l2 <= h2:
                    keep, line, lo, hi = mid, ln, l2, h2
                else:
                    bad = mid
    w_cmd = w_for_thrust(m, line, thrust)
    w = pmin(pmax(w_cmd, lo), hi)
    return on_line(line, w), w != w_cmd, keep


@jitable
def fixed_servo_of(m, torque, thrust, alpha):
    """:func:`solve_fixed_servo` on the model tuple."""
    tx, ty, _ = torque
    l1, l2, l3, k, _, pitch_reaction, magnitude = m
    kp = k if pitch_reaction else 0.0
    sa, ca = math.sin(alpha), math.cos(alpha)
    D = -tx / l3
    # S = (a f1 - ty) / l2 with a = l1 cos + kp sin;  S + f1 cos = beta f1 - gamma
    beta = (l1 * ca + kp * sa) / l2 + ca
    gamma = ty / l2
    if magnitude:
        A = sa * sa + beta * beta
        disc = py_pow(beta * gamma, 2.0) - A * (gamma * gamma - thrust * thrust)
        f1 = (beta * gamma + math.sqrt(disc)) / A if disc > 0.0 else beta * gamma / A
    else:
        f1 = (thrust + gamma) / beta
    S = ((l1 * ca + kp * sa) * f1 - ty) / l2
    return (f1, 0.5 * (S + D), 0.5 * (S - D), alpha)


AT_LIMIT = 1e-9  # relative: an actuator this close to a bound is reported as at it


@jitable
def allocation_of(m, torque, thrust, x, iterations, saturated, thrust_given_up, yaw_given_up):
    """The answer (as :class:`Allocation`'s fields) for the limited solution ``x``."""
    f1, f2, f3, a = x
    res = wrench_error_of(m, x, torque, thrust)
    cT = m[4]
    speeds = (math.sqrt(f1 / cT), math.sqrt(f2 / cT), math.sqrt(f3 / cT))
    return (f1, f2, f3), a, speeds, iterations, res, saturated, thrust_given_up, yaw_given_up


@jitable
def limits_of(m, lim, torque, thrust, x, iterations, desaturate_):
    """:func:`apply_limits` on the model tuple and ``lim = (rotor_speed_min, rotor_speed_max,
    servo_angle_max, fmin, fmax, tan(servo_angle_max))``."""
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
        fi = lim[3]
        wmin = lim[0]
        return (fi, fi, fi), 0.0, (wmin, wmin, wmin), iterations, math.inf, (True, True, True, True), False, False
    amax = lim[2]
    fmin = lim[3]
    fmax = lim[4]
    if desaturate_ and not (abs(a) <= amax and fmin <= f1 <= fmax and fmin <= f2 <= fmax and fmin <= f3 <= fmax):
        (f1, f2, f3, a), thrust_off, keep = desaturate_of(m, fmin, fmax, lim[5], torque, thrust)
        lo, hi = fmin * (1.0 + AT_LIMIT), fmax * (1.0 - AT_LIMIT)
        sat = (
            not (lo < f1 < hi),
            not (lo < f2 < hi),
            not (lo < f3 < hi),
            abs(a) >= amax * (1.0 - AT_LIMIT),
        )
        # the clip: rounding at a bound, or everything when no yaw could make the torques feasible
        f1 = pmin(pmax(f1, fmin), fmax)
        f2 = pmin(pmax(f2, fmin), fmax)
        f3 = pmin(pmax(f3, fmin), fmax)
        a = pmin(pmax(a, -amax), amax)
        return allocation_of(m, torque, thrust, (f1, f2, f3, a), iterations, sat, thrust_off, keep < 1.0)
    servo_sat = abs(a) > amax
    if servo_sat:
        f1, f2, f3, a = fixed_servo_of(m, torque, thrust, math.copysign(amax, a))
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
    return allocation_of(m, torque, thrust, (f1, f2, f3, a), iterations, (s1, s2, s3, servo_sat), False, False)


@jitable
def newton_of(m, torque, thrust, x0, max_iterations, tolerance):
    """Unlimited Newton iterations of eqs (32)-(35) from ``x0``: (solution, iterations, residual)."""
    x = x0
    G = residual_of(m, x, torque, thrust)
    res = wrench_error_of(m, x, torque, thrust)
    it = 0
    while res > tolerance and it < max_iterations:
        ok, dx = solve4(jacobian_of(m, x), (-G[0], -G[1], -G[2], -G[3]))
        if not ok:
            break
        x = (x[0] + dx[0], x[1] + dx[1], x[2] + dx[2], x[3] + dx[3])
        it += 1
        G = residual_of(m, x, torque, thrust)
        res = wrench_error_of(m, x, torque, thrust)
    return x, it, res


@jitable
def newton_guess_of(m, trim, weight, warm, has_last, last, torque, thrust):
    """The hover trim scaled to the commanded thrust, or the previous solution (warm start)
    when that fits the new command better."""
    f1, f2, f3, a = trim
    s = thrust / weight if thrust > 0.0 else 1.0
    guess = (f1 * s, f2 * s, f3 * s, a)
    if warm and has_last:
        if wrench_error_of(m, last, torque, thrust) < wrench_error_of(m, guess, torque, thrust):
            return last
    return guess


@jitable
def model_of(P):
    """The model tuple ``m`` of a controller's parameter vector."""
    return (P[L1], P[L2], P[L3], P[KQ], P[C_T], P[PITCH_REACTION] != 0.0, P[MAGNITUDE] != 0.0)


@kernel
def resolve(S, P, out, t0, t1, t2, thrust):
    """The resolver of ``P`` (closed form or Newton, the limit stage, desaturation) on the torque
    ``(t0, t1, t2)`` and ``thrust``: the allocation into ``out``, Newton's warm start in ``S``."""
    resolve_into(S, P, out, t0, t1, t2, thrust)


@jitable
def resolve_into(S, P, out, t0, t1, t2, thrust):
    """:func:`resolve`, compiled into the controller's kernels."""
    m = model_of(P)
    lim = (P[SPEED_MIN], P[SPEED_MAX], P[SERVO_MAX], P[F_MIN], P[F_MAX], P[TAN_SERVO_MAX])
    torque = (t0, t1, t2)
    it = 0
    if P[NEWTON] != 0.0:
        last = (S[LAST], S[LAST + 1], S[LAST + 2], S[LAST + 3])
        trim = (P[TRIM], P[TRIM + 1], P[TRIM + 2], P[TRIM + 3])
        x0 = newton_guess_of(m, trim, P[WEIGHT], P[WARM_START] != 0.0, S[HAS_LAST] != 0.0, last, torque, thrust)
        x, it, _ = newton_of(m, torque, thrust, x0, int(P[MAX_ITERATIONS]), P[TOLERANCE])
        finite = math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(x[2]) and math.isfinite(x[3])
        S[HAS_LAST] = 1.0 if finite else 0.0
        if finite:
            S[LAST], S[LAST + 1], S[LAST + 2], S[LAST + 3] = x
    else:
        x = closed_form_of(m, torque, thrust)
    f, a, speeds, iterations, res, sat, thrust_off, yaw_off = limits_of(
        m, lim, torque, thrust, x, it, P[DESATURATE] != 0.0
    )
    out[THRUSTS], out[THRUSTS + 1], out[THRUSTS + 2] = f
    out[SERVO_ANGLE] = a
    out[ROTOR_SPEEDS], out[ROTOR_SPEEDS + 1], out[ROTOR_SPEEDS + 2] = speeds
    out[ITERATIONS] = iterations
    out[RESIDUAL] = res
    for i in range(4):
        out[SATURATED + i] = 1.0 if sat[i] else 0.0
    out[THRUST_GIVEN_UP] = 1.0 if thrust_off else 0.0
    out[YAW_GIVEN_UP] = 1.0 if yaw_off else 0.0


def allocation_from(o: list) -> Allocation:
    """The :class:`Allocation` of an output vector's values."""
    return Allocation(
        (o[THRUSTS], o[THRUSTS + 1], o[THRUSTS + 2]),
        o[SERVO_ANGLE],
        (o[ROTOR_SPEEDS], o[ROTOR_SPEEDS + 1], o[ROTOR_SPEEDS + 2]),
        int(o[ITERATIONS]),
        o[RESIDUAL],
        (o[SATURATED] != 0.0, o[SATURATED + 1] != 0.0, o[SATURATED + 2] != 0.0, o[SATURATED + 3] != 0.0),
        o[THRUST_GIVEN_UP] != 0.0,
        o[YAW_GIVEN_UP] != 0.0,
    )


def limits_tuple(model: AllocationModel, limits: ActuatorLimits) -> tuple:
    """``lim`` of the kernels (the force bounds worked out as CPython does, once)."""
    return (
        float(limits.rotor_speed_min),
        float(limits.rotor_speed_max),
        float(limits.servo_angle_max),
        model.c_T * limits.rotor_speed_min**2,
        model.c_T * limits.rotor_speed_max**2,
        math.tan(limits.servo_angle_max),
    )


def resolver_parameters(
    P,
    model: AllocationModel,
    limits: ActuatorLimits,
    newton: bool,
    desaturate_: bool,
    weight: float = 0.0,
    max_iterations: int = 12,
    tolerance: float = 1e-10,
    warm_start: bool = True,
) -> None:
    """Write the resolver's slots of a controller's parameter vector ``P``."""
    m = model.params
    P[L1], P[L2], P[L3], P[KQ], P[C_T] = m[:5]
    P[PITCH_REACTION] = 1.0 if m[5] else 0.0
    P[MAGNITUDE] = 1.0 if m[6] else 0.0
    P[SPEED_MIN], P[SPEED_MAX], P[SERVO_MAX], P[F_MIN], P[F_MAX], P[TAN_SERVO_MAX] = limits_tuple(model, limits)
    P[NEWTON] = 1.0 if newton else 0.0
    P[DESATURATE] = 1.0 if desaturate_ else 0.0
    P[WEIGHT] = weight
    P[MAX_ITERATIONS] = max_iterations
    P[TOLERANCE] = tolerance
    P[WARM_START] = 1.0 if warm_start else 0.0
    if newton:
        P[TRIM], P[TRIM + 1], P[TRIM + 2], P[TRIM + 3] = hover_trim(model, weight)


# ====================================================================== Python entry points
def equations(model: AllocationModel, x: Sequence[float], torque, thrust: float) -> tuple[float, float, float, float]:
    """Residual ``G(x)`` of eq (30)/(35): model wrench minus the command."""
    return residual_of(model.params, _x4(x), _v3(torque), float(thrust))


def wrench_error(model: AllocationModel, x: Sequence[float], torque, thrust: float) -> float:
    """Largest error of the wrench that ``x`` makes: torques in N m, thrust in N.

    Newton iterates on the paper's squared thrust row (eq 35); its
    convergence test and the reported residual use this, in physical units
    (``|G4| = | ||F||^2 - f^2 |`` is ``2 f`` times the thrust error).
    """
    return wrench_error_of(model.params, _x4(x), _v3(torque), float(thrust))


def jacobian(model: AllocationModel, x: Sequence[float]):
    """``dG/dx`` (the paper's eq 33, with k = c_Q/c_T and eq 9's yaw signs), as a list of rows."""
    return [list(row) for row in jacobian_of(model.params, _x4(x))]


def closed_form(model: AllocationModel, torque, thrust: float) -> Solution:
    """Exact solution of the equations, no limits (see the module docstring).

    With ``D = f2 - f3``, ``S = f2 + f3``: ``D = -tau_x / l3``; the yaw row
    gives ``u`` affine in ``w``; the pitch row gives ``S`` affine in ``w``;
    the thrust condition is then a quadratic (or linear) equation in ``w``,
    of which the root with the larger ``w`` (rotor 1 pushing up) is taken.
    When the thrust is too small for the torques the quadratic has no real
    root and its vertex (closest thrust) is used.
    """
    return closed_form_of(model.params, _v3(torque), float(thrust))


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
    lim = limits_tuple(model, limits)
    return desaturate_of(model.params, lim[3], lim[4], lim[5], _v3(torque), float(thrust))


def solve_fixed_servo(model: AllocationModel, torque, thrust: float, alpha: float) -> Solution:
    """Roll, pitch and thrust with the tail angle held at ``alpha`` (yaw dropped)."""
    return fixed_servo_of(model.params, _v3(torque), float(thrust), float(alpha))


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
    r = limits_of(
        model.params, limits_tuple(model, limits), _v3(torque), float(thrust), _x4(x), int(iterations), desaturate_
    )
    return Allocation(*r)


class _Resolver:
    """The resolver's vectors: its slots of a controller's (``vectors``), or its own."""

    def __init__(self, vectors=None):
        if vectors is None:
            vectors = (vector(STATE_SIZE), vector(PARAM_SIZE), vector(OUTPUT_SIZE))
        self._S, self._P, self._O = vectors

    def resolve(self, torque, thrust: float) -> Allocation:
        t0, t1, t2 = torque
        resolve(self._S, self._P, self._O, float(t0), float(t1), float(t2), float(thrust))
        return allocation_from(as_floats(self._O))


class ClosedFormResolver(_Resolver):
    """Exact closed-form resolver (the default)."""

    name = "closed_form"

    def __init__(self, model: AllocationModel, limits: ActuatorLimits, desaturate: bool = True, vectors=None):
        super().__init__(vectors)
        self.model = model
        self.limits = limits
        self.desaturate = desaturate
        resolver_parameters(self._P, model, limits, False, desaturate)

    def reset(self) -> None:
        pass


class NewtonResolver(_Resolver):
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
        vectors=None,
    ):
        if max_iterations < 1:
            raise ValueError("max_iterations must be at least 1")
        if not (tolerance > 0.0):
            raise ValueError("tolerance must be positive")
        super().__init__(vectors)
        self.model = model
        self.limits = limits
        self.max_iterations = int(max_iterations)
        self.tolerance = float(tolerance)
        self.warm_start = warm_start
        self.desaturate = desaturate
        self.weight = weight
        self.trim = hover_trim(model, weight)
        resolver_parameters(
            self._P, model, limits, True, desaturate, weight, self.max_iterations, self.tolerance, warm_start
        )
        self.reset()

    def reset(self) -> None:
        self._S[HAS_LAST] = 0.0

    @property
    def _last(self) -> Solution | None:
        S = self._S
        if S[HAS_LAST] == 0.0:
            return None
        return (float(S[LAST]), float(S[LAST + 1]), float(S[LAST + 2]), float(S[LAST + 3]))

    def solve(self, torque, thrust: float, x0: Solution) -> tuple[Solution, int, float]:
        """Unlimited Newton iterations from ``x0``: (solution, iterations, residual)."""
        return newton_of(self.model.params, _v3(torque), float(thrust), _x4(x0), self.max_iterations, self.tolerance)

    def initial_guess(self, torque, thrust: float) -> Solution:
        """The hover trim scaled to the commanded thrust, or the previous
        solution (warm start) when that fits the new command better."""
        last = self._last
        return newton_guess_of(
            self.model.params,
            self.trim,
            float(self.weight),
            self.warm_start,
            last is not None,
            last if last is not None else (0.0, 0.0, 0.0, 0.0),
            _v3(torque),
            float(thrust),
        )


def make_resolver(
    kind: str,
    model: AllocationModel,
    limits: ActuatorLimits,
    weight: float,
    max_iterations: int = 12,
    tolerance: float = 1e-10,
    desaturate: bool = True,
    vectors=None,
):
    if kind in ("closed_form", "closed-form"):
        return ClosedFormResolver(model, limits, desaturate, vectors)
    if kind == "newton":
        return NewtonResolver(model, limits, weight, max_iterations, tolerance, desaturate=desaturate, vectors=vectors)
    raise ValueError(f"unknown resolver {kind!r}: use 'closed_form' or 'newton'")
