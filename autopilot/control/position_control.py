"""Position tracking controller with integrator, paper section 3.2.

- :class:`PositionController`: eqs (14)-(16), gains per unit mass, the
  integrator ``chi = int e_x dt`` saturated in norm to ``chi_max`` and frozen
  while any actuator is saturated (the paper's anti-windup); with an
  :class:`~autopilot.control.envelope.Envelope`, ``A`` is limited (tilt, thrust)
  between eq (15) and eq (16).
- :func:`desired_attitude`: eqs (27)-(29) as corrected in docs/flight-model.md:
  ``R_d = [b1d, b3d x b1d, b3d]`` with ``b3d = TV`` and ``b1d = DDV``.
- :class:`DesiredRates`: ``Omega_d`` and ``Omega_d_dot`` from the sequence of
  ``R_d`` (see its docstring for why it is filtered rather than analytic).

The equations (:func:`thrust_vector`, :func:`integrate`, :func:`desired_attitude_of`,
:func:`desired_rates_of`) are compiled into the controller's kernels
(trisitl_foundation/compiled.py); the classes are views of their slots in the controller's
vectors (autopilot/control/layout.py) and their Python entry points.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from trisitl_foundation.compiled import as_floats, hypot, jitable, vector
from trisitl_foundation.rotations import (
    E3,
    IDENTITY,
    Mat3,
    Vec3,
    column,
    columns,
    cross,
    dot,
    log_so3,
    mat_t_mul,
    norm,
    scale,
)

from autopilot.control.envelope import Envelope, limit_thrust_vector
from autopilot.control.layout import (
    A_PREV,
    CHI,
    CHI_MAX,
    E_X_LAST,
    ENVELOPE,
    GRAVITY,
    HAS_RATE_MAX,
    HAS_RATES_PREV,
    K_I,
    K_V,
    K_X,
    MASS,
    OMEGA_D,
    OMEGA_D_DOT,
    OUTPUT_SIZE,
    PARAM_SIZE,
    RATE_MAX,
    RATES_PREV,
    RATES_TAU,
    RATES_ZERO,
    STATE_SIZE,
    TAN_TILT,
    TAN_TILT_LAND,
    THRUST_MAX,
    THRUST_MIN,
)


class PositionOutput(NamedTuple):  # made every control step: a NamedTuple is cheaper to build than a frozen dataclass
    thrust_vector: Vec3  # A = m g e3 + m k_x e_x + m k_v e_v + m k_i chi - m a_d (N, NED)
    thrust: float  # eq (16): f = A . R e3, N (clamped at 0)
    e_x: Vec3
    e_v: Vec3
    chi: Vec3  # the integrator state used in A
    limited: bool = False  # the envelope changed A (thrust_vector is the limited one)


@jitable
def thrust_vector(m, g, kx, kv, ki, chi, x, v, x_d, v_d, a_d):
    """eqs (14), (15): ``(e_x, e_v, A)``, ``A = m (g e3 + k_x e_x + k_v e_v + k_i chi - a_d)``."""
    e_x = (x[0] - x_d[0], x[1] - x_d[1], x[2] - x_d[2])  # eq (14)
    e_v = (v[0] - v_d[0], v[1] - v_d[1], v[2] - v_d[2])
    A = (
        m * (kx * e_x[0] + kv * e_v[0] + ki * chi[0] - a_d[0]),
        m * (kx * e_x[1] + kv * e_v[1] + ki * chi[1] - a_d[1]),
        m * (g + kx * e_x[2] + kv * e_v[2] + ki * chi[2] - a_d[2]),
    )
    return e_x, e_v, A


@jitable
def integrate(chi, e_x, dt, chi_max):
    """chi += e_x dt, then saturated ``||chi|| <= chi_max``."""
    c = (chi[0] + e_x[0] * dt, chi[1] + e_x[1] * dt, chi[2] + e_x[2] * dt)
    n = norm(c)
    if n > chi_max:
        c = scale(chi_max / n, c)
    return c


@jitable
def position_update(S, P, x, v, R, x_d, v_d, a_d, landing):
    """:meth:`PositionController.update` on the controller's vectors: ``(A, f, e_x, e_v, chi, limited)``."""
    chi = (S[CHI], S[CHI + 1], S[CHI + 2])
    e_x, e_v, A = thrust_vector(P[MASS], P[GRAVITY], P[K_X], P[K_V], P[K_I], chi, x, v, x_d, v_d, a_d)
    limited = False
    if P[ENVELOPE] != 0.0:
        # tilt and thrust limits (PX4 mc_pos_control); a non-finite A holds the last one
        tan = P[TAN_TILT_LAND] if landing else P[TAN_TILT]
        A, limited = limit_thrust_vector(
            A, P[THRUST_MIN], P[THRUST_MAX], tan, (S[A_PREV], S[A_PREV + 1], S[A_PREV + 2])
        )
        S[A_PREV], S[A_PREV + 1], S[A_PREV + 2] = A
    # eq (16): project on the current body z axis R e3
    f = A[0] * R[0][2] + A[1] * R[1][2] + A[2] * R[2][2]
    S[E_X_LAST], S[E_X_LAST + 1], S[E_X_LAST + 2] = e_x
    return A, f if f > 0.0 else 0.0, e_x, e_v, chi, limited


@jitable
def position_accumulate(S, P, dt, frozen):
    """:meth:`PositionController.accumulate` on the controller's vectors."""
    if frozen or P[K_I] == 0.0:
        return
    chi = integrate((S[CHI], S[CHI + 1], S[CHI + 2]), (S[E_X_LAST], S[E_X_LAST + 1], S[E_X_LAST + 2]), dt, P[CHI_MAX])
    S[CHI], S[CHI + 1], S[CHI + 2] = chi


class PositionController:
    """eqs (14)-(16). ``update`` returns the command; ``accumulate`` advances
    ``chi`` afterwards, once the resolver has said whether anything saturated.

    ``envelope`` (None: the paper's eq 15 as it is) limits ``A`` before eq (16);
    ``update(..., landing=True)`` applies its landing tilt. Its state and gains are slots of a
    controller's vectors (``vectors``), or of its own."""

    def __init__(
        self,
        mass: float,
        g: float,
        k_x: float,
        k_v: float,
        k_i: float,
        chi_max: float,
        envelope: Envelope | None = None,
        vectors=None,
    ):
        if vectors is None:
            vectors = (vector(STATE_SIZE), vector(PARAM_SIZE), vector(OUTPUT_SIZE))
        self._S, self._P = vectors[0], vectors[1]
        P = self._P
        P[MASS], P[GRAVITY], P[K_X], P[K_V], P[K_I], P[CHI_MAX] = mass, g, k_x, k_v, k_i, chi_max
        self.envelope = envelope
        self.reset()

    def reset(self) -> None:
        S = self._S
        S[CHI] = S[CHI + 1] = S[CHI + 2] = 0.0
        S[E_X_LAST] = S[E_X_LAST + 1] = S[E_X_LAST + 2] = 0.0
        S[A_PREV], S[A_PREV + 1], S[A_PREV + 2] = 0.0, 0.0, self.m * self.g

    @property
    def envelope(self) -> Envelope | None:
        return self._envelope

    @envelope.setter
    def envelope(self, value: Envelope | None) -> None:
        self._envelope = value
        P = self._P
        P[ENVELOPE] = 0.0 if value is None else 1.0
        if value is not None:
            P[THRUST_MIN], P[THRUST_MAX] = value.thrust_min, value.thrust_max
            P[TAN_TILT], P[TAN_TILT_LAND] = value._tan  # type: ignore[attr-defined]  # set in Envelope.__post_init__

    m = property(lambda self: float(self._P[MASS]))
    g = property(lambda self: float(self._P[GRAVITY]))
    k_x = property(lambda self: float(self._P[K_X]))
    k_v = property(lambda self: float(self._P[K_V]))
    k_i = property(lambda self: float(self._P[K_I]))
    chi_max = property(lambda self: float(self._P[CHI_MAX]))

    @property
    def chi(self) -> Vec3:
        S = self._S
        return (float(S[CHI]), float(S[CHI + 1]), float(S[CHI + 2]))

    @chi.setter
    def chi(self, value: Vec3) -> None:
        S = self._S
        S[CHI], S[CHI + 1], S[CHI + 2] = (float(c) for c in value)

    @property
    def _A_prev(self) -> Vec3:
        S = self._S
        return (float(S[A_PREV]), float(S[A_PREV + 1]), float(S[A_PREV + 2]))

    def update(
        self, x: Vec3, v: Vec3, R: Mat3, x_d: Vec3, v_d: Vec3, a_d: Vec3, landing: bool = False
    ) -> PositionOutput:
        A, f, e_x, e_v, chi, limited = position_update(
            self._S, self._P, _v3(x), _v3(v), _m3(R), _v3(x_d), _v3(v_d), _v3(a_d), bool(landing)
        )
        return PositionOutput(A, f, e_x, e_v, chi, limited)

    def accumulate(self, dt: float, frozen: bool) -> None:
        """chi += e_x dt unless frozen; then saturate ``||chi|| <= chi_max``."""
        position_accumulate(self._S, self._P, float(dt), bool(frozen))


def _v3(v) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def _m3(M) -> Mat3:
    return (_v3(M[0]), _v3(M[1]), _v3(M[2]))


@jitable
def desired_attitude_of(A, yaw, R, previous, has_previous):
    """:func:`desired_attitude` with ``previous`` given by a flag (``has_previous``)."""
    A0, A1, A2 = A
    nA = math.sqrt(A0 * A0 + A1 * A1 + A2 * A2)  # norm(A)
    if nA > 1e-6 and math.isfinite(nA):
        s = 1.0 / nA
        b3 = (s * A0, s * A1, s * A2)
    else:
        b3 = column(previous, 2) if has_previous else E3
    if math.isfinite(yaw):  # the usual case, tried first without going through the fall-backs
        # the fall-back loop's dot, norm, scale, cross and columns written out, the same operations
        p0, p1, p2 = math.cos(yaw), math.sin(yaw), 0.0
        t0, t1, t2 = b3
        d = p0 * t0 + p1 * t1 + p2 * t2
        x0, x1, x2 = p0 - d * t0, p1 - d * t1, p2 - d * t2
        n = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        if n > 1e-3:
            s = 1.0 / n
            x0, x1, x2 = s * x0, s * x1, s * x2  # b1
            return ((x0, t1 * x2 - t2 * x1, t0), (x1, t2 * x0 - t0 * x2, t1), (x2, t0 * x1 - t1 * x0, t2))
    # the fall-backs in order: the previous b1d, the current body x axis, x, y
    for k in range(4):
        if k == 0:
            if not has_previous:
                continue
            pdv = column(previous, 0)
        elif k == 1:
            pdv = column(R, 0)
        elif k == 2:
            pdv = (1.0, 0.0, 0.0)
        else:
            pdv = (0.0, 1.0, 0.0)
        # -sk(T) sk(T) PDV = PDV - (PDV . T) T: projection on the plane normal to T
        d = dot(pdv, b3)
        ddv = (pdv[0] - d * b3[0], pdv[1] - d * b3[1], pdv[2] - d * b3[2])
        n = norm(ddv)
        if n > 1e-3:
            b1 = scale(1.0 / n, ddv)
            return columns(b1, cross(b3, b1), b3)
    return IDENTITY  # unreachable: x and y cannot both be parallel to b3


def desired_attitude(A: Vec3, yaw: float, R: Mat3, previous: Mat3 | None = None) -> Mat3:
    """eqs (27)-(29), corrected: ``R_d = [b1d, b2d, b3d]``.

    ``b3d = TV = A / ||A||`` (eq 15); ``PDV = (cos yaw, sin yaw, 0)``;
    ``DDV = -sk(b3d)^2 PDV`` normalised is ``b1d`` (eq 27); ``b2d = b3d x b1d`` (eq 28).

    Guards: a (near) zero ``A`` keeps the previous ``b3d`` (level at start);
    a heading parallel to the thrust uses the previous ``b1d``, then the
    current body x axis, projected on the plane normal to ``b3d``.
    """
    prev = _m3(previous) if previous is not None else IDENTITY
    return desired_attitude_of(_v3(A), float(yaw), _m3(R), prev, previous is not None)


@jitable
def desired_rates_of(prev, R_d, dt, tau, rate_max, has_rate_max, w0, d0):
    """One step of :class:`DesiredRates` from ``prev`` to ``R_d``: the filtered ``(Omega_d,
    Omega_d_dot)`` from the previous ``w0``, ``d0``."""
    M = mat_t_mul(prev, R_d)
    # log_so3(M)'s usual case written out (the same operations); near 0 or pi it is called
    s0, s1, s2 = 0.5 * (M[2][1] - M[1][2]), 0.5 * (M[0][2] - M[2][0]), 0.5 * (M[1][0] - M[0][1])
    s = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
    if s < 1e-9:
        r0, r1, r2 = log_so3(M)
    else:
        k = math.atan2(s, 0.5 * (M[0][0] + M[1][1] + M[2][2] - 1.0)) / s
        r0, r1, r2 = k * s0, k * s1, k * s2
    k = 1.0 / dt
    raw = (k * r0, k * r1, k * r2)
    gain = dt / (tau + dt)
    w = (w0[0] + gain * (raw[0] - w0[0]), w0[1] + gain * (raw[1] - w0[1]), w0[2] + gain * (raw[2] - w0[2]))
    if has_rate_max:  # the filtered rate the attitude loop follows: roll and pitch in norm, yaw apart
        rmax = rate_max
        h = hypot(w[0], w[1])
        if h > rmax:
            w = (w[0] * rmax / h, w[1] * rmax / h, w[2])
        if abs(w[2]) > rmax:
            w = (w[0], w[1], math.copysign(rmax, w[2]))
    raw_dot = ((w[0] - w0[0]) / dt, (w[1] - w0[1]) / dt, (w[2] - w0[2]) / dt)
    wd = (
        d0[0] + gain * (raw_dot[0] - d0[0]),
        d0[1] + gain * (raw_dot[1] - d0[1]),
        d0[2] + gain * (raw_dot[2] - d0[2]),
    )
    return w, wd


@jitable
def rates_update(S, P, R_d, dt):
    """:meth:`DesiredRates.update` on the controller's vectors."""
    w0 = (S[OMEGA_D], S[OMEGA_D + 1], S[OMEGA_D + 2])
    d0 = (S[OMEGA_D_DOT], S[OMEGA_D_DOT + 1], S[OMEGA_D_DOT + 2])
    has_prev = S[HAS_RATES_PREV] != 0.0
    prev = (
        (S[RATES_PREV], S[RATES_PREV + 1], S[RATES_PREV + 2]),
        (S[RATES_PREV + 3], S[RATES_PREV + 4], S[RATES_PREV + 5]),
        (S[RATES_PREV + 6], S[RATES_PREV + 7], S[RATES_PREV + 8]),
    )
    for i in range(3):
        for j in range(3):
            S[RATES_PREV + 3 * i + j] = R_d[i][j]
    S[HAS_RATES_PREV] = 1.0
    if P[RATES_ZERO] != 0.0 or not has_prev or dt <= 0.0:
        return w0, d0
    w, wd = desired_rates_of(prev, R_d, dt, P[RATES_TAU], P[RATE_MAX], P[HAS_RATE_MAX] != 0.0, w0, d0)
    S[OMEGA_D], S[OMEGA_D + 1], S[OMEGA_D + 2] = w
    S[OMEGA_D_DOT], S[OMEGA_D_DOT + 1], S[OMEGA_D_DOT + 2] = wd
    return w, wd


@jitable
def rates_reset(S):
    S[HAS_RATES_PREV] = 0.0
    for i in range(3):
        S[OMEGA_D + i] = 0.0
        S[OMEGA_D_DOT + i] = 0.0


class DesiredRates:
    """``Omega_d`` and ``Omega_d_dot`` (body-desired frame) from successive ``R_d``.

    The analytic route (Lee et al.) needs the jerk and snap of the reference;
    the paper's linearly interpolated trajectory has neither (its
    acceleration is already an impulse), so we differentiate ``R_d``
    numerically on SO(3), ``Omega_d = log(R_d,prev^T R_d) / dt``, and pass
    it and its difference quotient through first-order low-pass filters of
    time constant ``tau`` (``tau = 0`` disables the filter). ``mode='zero'``
    sets both to zero (pure regulation). The first sample gives zeros.
    Its state is slots of a controller's vectors (``vectors``), or of its own.
    """

    def __init__(self, tau: float = 0.05, mode: str = "filtered", rate_max: float | None = None, vectors=None):
        if mode not in ("filtered", "zero"):
            raise ValueError(f"desired-rate mode must be 'filtered' or 'zero', got {mode!r}")
        if vectors is None:
            vectors = (vector(STATE_SIZE), vector(PARAM_SIZE), vector(OUTPUT_SIZE))
        self._S, self._P = vectors[0], vectors[1]
        self.tau = tau
        self.mode = mode
        self._P[RATES_TAU] = tau
        self._P[RATES_ZERO] = 1.0 if mode == "zero" else 0.0
        self.rate_max = rate_max  # rad/s: bound of the filtered Omega_d's roll-pitch norm and yaw (None: the paper)
        self.reset()

    @property
    def rate_max(self) -> float | None:
        return float(self._P[RATE_MAX]) if self._P[HAS_RATE_MAX] != 0.0 else None

    @rate_max.setter
    def rate_max(self, value: float | None) -> None:
        self._P[HAS_RATE_MAX] = 0.0 if value is None else 1.0
        self._P[RATE_MAX] = 0.0 if value is None else value

    def reset(self) -> None:
        rates_reset(self._S)

    @property
    def omega_d(self) -> Vec3:
        s = as_floats(self._S)
        return (s[OMEGA_D], s[OMEGA_D + 1], s[OMEGA_D + 2])

    @property
    def omega_d_dot(self) -> Vec3:
        s = as_floats(self._S)
        return (s[OMEGA_D_DOT], s[OMEGA_D_DOT + 1], s[OMEGA_D_DOT + 2])

    def update(self, R_d: Mat3, dt: float) -> tuple[Vec3, Vec3]:
        w, wd = rates_update(self._S, self._P, _m3(R_d), float(dt))
        return _v3(w), _v3(wd)
