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
"""

from __future__ import annotations

import math
from typing import NamedTuple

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

from autopilot.control.envelope import Envelope


class PositionOutput(NamedTuple):  # made every control step: a NamedTuple is cheaper to build than a frozen dataclass
    thrust_vector: Vec3  # A = m g e3 + m k_x e_x + m k_v e_v + m k_i chi - m a_d (N, NED)
    thrust: float  # eq (16): f = A . R e3, N (clamped at 0)
    e_x: Vec3
    e_v: Vec3
    chi: Vec3  # the integrator state used in A
    limited: bool = False  # the envelope changed A (thrust_vector is the limited one)


class PositionController:
    """eqs (14)-(16). ``update`` returns the command; ``accumulate`` advances
    ``chi`` afterwards, once the resolver has said whether anything saturated.

    ``envelope`` (None: the paper's eq 15 as it is) limits ``A`` before eq (16);
    ``update(..., landing=True)`` applies its landing tilt."""

    def __init__(
        self,
        mass: float,
        g: float,
        k_x: float,
        k_v: float,
        k_i: float,
        chi_max: float,
        envelope: Envelope | None = None,
    ):
        self.m = mass
        self.envelope = envelope
        self._A_prev: Vec3 = (0.0, 0.0, mass * g)
        self.g = g
        self.k_x, self.k_v, self.k_i = k_x, k_v, k_i
        self.chi_max = chi_max
        self.chi: Vec3 = (0.0, 0.0, 0.0)
        self._e_x: Vec3 = (0.0, 0.0, 0.0)

    def reset(self) -> None:
        self.chi = (0.0, 0.0, 0.0)
        self._e_x = (0.0, 0.0, 0.0)
        self._A_prev = (0.0, 0.0, self.m * self.g)

    def update(
        self, x: Vec3, v: Vec3, R: Mat3, x_d: Vec3, v_d: Vec3, a_d: Vec3, landing: bool = False
    ) -> PositionOutput:
        m, kx, kv, ki = self.m, self.k_x, self.k_v, self.k_i
        e_x = (x[0] - x_d[0], x[1] - x_d[1], x[2] - x_d[2])  # eq (14)
        e_v = (v[0] - v_d[0], v[1] - v_d[1], v[2] - v_d[2])
        chi = self.chi
        A = (
            m * (kx * e_x[0] + kv * e_v[0] + ki * chi[0] - a_d[0]),
            m * (kx * e_x[1] + kv * e_v[1] + ki * chi[1] - a_d[1]),
            m * (self.g + kx * e_x[2] + kv * e_v[2] + ki * chi[2] - a_d[2]),
        )
        limited = False
        if self.envelope is not None:
            # tilt and thrust limits (PX4 mc_pos_control); a non-finite A holds the last one
            A, limited = self.envelope.limit(A, landing, self._A_prev)
            self._A_prev = A
        # eq (16): project on the current body z axis R e3
        f = A[0] * R[0][2] + A[1] * R[1][2] + A[2] * R[2][2]
        self._e_x = e_x
        return PositionOutput(A, f if f > 0.0 else 0.0, e_x, e_v, chi, limited)

    def accumulate(self, dt: float, frozen: bool) -> None:
        """chi += e_x dt unless frozen; then saturate ``||chi|| <= chi_max``."""
        if frozen or self.k_i == 0.0:
            return
        e = self._e_x
        c = (self.chi[0] + e[0] * dt, self.chi[1] + e[1] * dt, self.chi[2] + e[2] * dt)
        n = norm(c)
        if n > self.chi_max:
            c = scale(self.chi_max / n, c)
        self.chi = c


def desired_attitude(A: Vec3, yaw: float, R: Mat3, previous: Mat3 | None = None) -> Mat3:
    """eqs (27)-(29), corrected: ``R_d = [b1d, b2d, b3d]``.

    ``b3d = TV = A / ||A||`` (eq 15); ``PDV = (cos yaw, sin yaw, 0)``;
    ``DDV = -sk(b3d)^2 PDV`` normalised is ``b1d`` (eq 27); ``b2d = b3d x b1d`` (eq 28).

    Guards: a (near) zero ``A`` keeps the previous ``b3d`` (level at start);
    a heading parallel to the thrust uses the previous ``b1d``, then the
    current body x axis, projected on the plane normal to ``b3d``.
    """
    A0, A1, A2 = A
    nA = math.sqrt(A0 * A0 + A1 * A1 + A2 * A2)  # norm(A)
    if nA > 1e-6 and math.isfinite(nA):
        s = 1.0 / nA
        b3 = (s * A0, s * A1, s * A2)
    else:
        b3 = column(previous, 2) if previous is not None else E3
    if math.isfinite(yaw):  # the usual case, tried first without building the list of fall-backs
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
    candidates = []
    if previous is not None:
        candidates.append(column(previous, 0))
    candidates += [column(R, 0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)]
    for pdv in candidates:
        # -sk(T) sk(T) PDV = PDV - (PDV . T) T: projection on the plane normal to T
        d = dot(pdv, b3)
        ddv = (pdv[0] - d * b3[0], pdv[1] - d * b3[1], pdv[2] - d * b3[2])
        n = norm(ddv)
        if n > 1e-3:
            b1 = scale(1.0 / n, ddv)
            return columns(b1, cross(b3, b1), b3)
    return IDENTITY  # unreachable: x and y cannot both be parallel to b3


class DesiredRates:
    """``Omega_d`` and ``Omega_d_dot`` (body-desired frame) from successive ``R_d``.

    The analytic route (Lee et al.) needs the jerk and snap of the reference;
    the paper's linearly interpolated trajectory has neither (its
    acceleration is already an impulse), so we differentiate ``R_d``
    numerically on SO(3), ``Omega_d = log(R_d,prev^T R_d) / dt``, and pass
    it and its difference quotient through first-order low-pass filters of
    time constant ``tau`` (``tau = 0`` disables the filter). ``mode='zero'``
    sets both to zero (pure regulation). The first sample gives zeros.
    """

    def __init__(self, tau: float = 0.05, mode: str = "filtered", rate_max: float | None = None):
        if mode not in ("filtered", "zero"):
            raise ValueError(f"desired-rate mode must be 'filtered' or 'zero', got {mode!r}")
        self.tau = tau
        self.mode = mode
        self.rate_max = rate_max  # rad/s: bound of the filtered Omega_d's roll-pitch norm and yaw (None: the paper)
        self.reset()

    def reset(self) -> None:
        self._prev: Mat3 | None = None
        self.omega_d: Vec3 = (0.0, 0.0, 0.0)
        self.omega_d_dot: Vec3 = (0.0, 0.0, 0.0)

    def update(self, R_d: Mat3, dt: float) -> tuple[Vec3, Vec3]:
        prev = self._prev
        self._prev = R_d
        if self.mode == "zero" or prev is None or dt <= 0.0:
            return self.omega_d, self.omega_d_dot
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
        gain = dt / (self.tau + dt)
        w0 = self.omega_d
        w = (w0[0] + gain * (raw[0] - w0[0]), w0[1] + gain * (raw[1] - w0[1]), w0[2] + gain * (raw[2] - w0[2]))
        rmax = self.rate_max
        if rmax is not None:  # the filtered rate the attitude loop follows: roll and pitch in norm, yaw apart
            h = math.hypot(w[0], w[1])
            if h > rmax:
                w = (w[0] * rmax / h, w[1] * rmax / h, w[2])
            if abs(w[2]) > rmax:
                w = (w[0], w[1], math.copysign(rmax, w[2]))
        raw_dot = ((w[0] - w0[0]) / dt, (w[1] - w0[1]) / dt, (w[2] - w0[2]) / dt)
        d0 = self.omega_d_dot
        wd = (
            d0[0] + gain * (raw_dot[0] - d0[0]),
            d0[1] + gain * (raw_dot[1] - d0[1]),
            d0[2] + gain * (raw_dot[2] - d0[2]),
        )
        self.omega_d, self.omega_d_dot = w, wd
        return w, wd
