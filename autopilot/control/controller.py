"""The whole control step: position controller -> desired attitude -> attitude
controller -> Command Signal Resolver (paper Figure 3). Pure: the caller
supplies the state estimate, the reference sample and the step ``dt``.

The step is one compiled kernel (:func:`control_step`; :func:`attitude_step` for an attitude
setpoint) on the controller's vectors (autopilot/control/layout.py): the same kernel for one
:class:`GeometricController` and for a batch of them (autopilot/control/batch.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple


from trisitl_foundation.airframe import Airframe
from trisitl_foundation.compiled import COMPILED, as_floats, jitable, kernel, pmax, pmin, py_pow, vector
from trisitl_foundation.rotations import Mat3, Vec3, mat_t_vec, mat_vec

from autopilot.control.allocation import (
    ActuatorLimits,
    Allocation,
    AllocationModel,
    allocation_from,
    make_resolver,
    resolve_into,
)
from autopilot.control.attitude_control import attitude_control
from autopilot.control.envelope import Envelope, max_collective_thrust, tilt_limited
from autopilot.control.layout import (
    CHI,
    CHI_OUT,
    COLLECTIVE_MAX,
    E_OMEGA,
    E_R,
    E_V,
    E_X,
    ENV_RATE_MAX,
    ENVELOPE,
    FROZEN,
    HAS_R_D_PREV,
    J,
    K_OMEGA,
    K_R,
    LIMITED,
    OMEGA_D_OUT,
    OUTPUT_SIZE,
    PARAM_SIZE,
    R_D,
    R_D_PREV,
    SATURATED,
    STATE_SIZE,
    THRUST,
    THRUST_MAX,
    THRUST_MIN,
    TILT_MAX,
    TILT_MAX_LAND,
    TORQUE,
)
from autopilot.control.position_control import (
    DesiredRates,
    PositionController,
    desired_attitude_of,
    position_accumulate,
    position_update,
    rates_reset,
    rates_update,
)


@dataclass(frozen=True)
class Gains:
    """Controller gains, Table 2 defaults. ``chi_max`` (m s) saturates the
    integrator; ``rates_tau`` (s) filters ``Omega_d`` (see DesiredRates)."""

    k_x: float = 5.6
    k_v: float = 2.8
    k_i: float = 1.2
    k_R: float = 12.8
    k_Omega: float = 7.2
    chi_max: float = 2.0
    rates_tau: float = 0.15


@dataclass(frozen=True)
class VehicleState:
    """The state estimate the controller acts on (NED, body FRD)."""

    position: Vec3
    velocity: Vec3
    R: Mat3
    angular_velocity: Vec3


class ReferenceSample(NamedTuple):  # made by the navigator most control steps: cheaper than a frozen dataclass
    position: Vec3
    velocity: Vec3 = (0.0, 0.0, 0.0)
    acceleration: Vec3 = (0.0, 0.0, 0.0)
    yaw: float = 0.0


class AttitudeReference(NamedTuple):
    """An attitude (or body-rate) setpoint to fly as it is (offboard SET_ATTITUDE_TARGET): the
    position controller is skipped. ``R_d`` body to NED; ``omega_d`` rad/s in the desired body
    frame (feedforward); ``thrust`` the collective thrust normalised 0..1 of the maximum
    collective thrust (:func:`max_collective_thrust`), as PX4 reads SET_ATTITUDE_TARGET.thrust.
    The first four fields are :class:`ReferenceSample`'s and say where the vehicle is (position,
    velocity), the acceleration the setpoint commands and its heading, for whoever reads a
    reference (telemetry, mode changes). A NamedTuple like ReferenceSample (which cannot be
    extended by subclassing), told apart from it by ``isinstance``."""

    position: Vec3
    velocity: Vec3 = (0.0, 0.0, 0.0)
    acceleration: Vec3 = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    R_d: Mat3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    omega_d: Vec3 = (0.0, 0.0, 0.0)
    thrust: float = 0.0


class ControlOutput(NamedTuple):
    """One control step's command and errors. A NamedTuple, not a frozen dataclass: one is made
    every step, and a frozen dataclass's __init__ costs 3 us for these twelve fields."""

    thrust: float  # N, eq (16)
    torque: Vec3  # N m, eq (10)
    R_d: Mat3
    omega_d: Vec3
    e_x: Vec3
    e_v: Vec3
    e_R: Vec3
    e_Omega: Vec3
    chi: Vec3
    allocation: Allocation
    integrator_frozen: bool
    limited: bool = False  # the envelope limited the thrust vector A (tilt or thrust)


@dataclass(frozen=True)
class ResolverConfig:
    kind: str = "closed_form"  # or "newton"
    exact_model: bool = True  # False: the paper's eq (30) torque model
    thrust_condition: str = "magnitude"  # or "vertical" (approximation 13)
    max_iterations: int = 12
    tolerance: float = 1e-10
    # True: on saturation keep roll and pitch, give up thrust, then yaw, then clip
    # (allocation.desaturate); False: clip as the paper's resolver stage did
    desaturate: bool = True


@jitable
def _matrix(S, i):
    """The row-major 3x3 matrix at slot ``i``."""
    return ((S[i], S[i + 1], S[i + 2]), (S[i + 3], S[i + 4], S[i + 5]), (S[i + 6], S[i + 7], S[i + 8]))


@jitable
def _put3(V, i, v):
    V[i], V[i + 1], V[i + 2] = v[0], v[1], v[2]


@jitable
def _put9(V, i, M):
    for r in range(3):
        for c in range(3):
            V[i + 3 * r + c] = M[r][c]


@kernel
def control_step(S, P, out, x, v, R, omega, x_d, v_d, a_d, yaw, dt, landing):
    """One step of the paper's controller (Figure 3) on the vectors ``S``, ``P``, the command into
    ``out``: eqs (14)-(16) with the envelope, the desired attitude (27)-(29), the desired rates,
    eqs (10)-(12), the resolver, then the integrator's anti-windup (frozen while an actuator or the
    envelope is at a limit)."""
    A, f, e_x, e_v, chi, limited = position_update(S, P, x, v, R, x_d, v_d, a_d, landing)
    R_d = desired_attitude_of(A, yaw, R, _matrix(S, R_D_PREV), S[HAS_R_D_PREV] != 0.0)
    _put9(S, R_D_PREV, R_d)
    S[HAS_R_D_PREV] = 1.0
    omega_d, omega_d_dot = rates_update(S, P, R_d, dt)
    J_ = _matrix(P, J)
    tau, e_R, e_W = attitude_control(J_, P[K_R], P[K_OMEGA], R, omega, R_d, omega_d, omega_d_dot)
    resolve_into(S, P, out, tau[0], tau[1], tau[2], f)
    saturated = (
        out[SATURATED] != 0.0 or out[SATURATED + 1] != 0.0 or out[SATURATED + 2] != 0.0 or out[SATURATED + 3] != 0.0
    )
    frozen = saturated or limited  # anti-windup: actuators or envelope at a limit
    position_accumulate(S, P, dt, frozen)
    out[THRUST] = f
    _put3(out, TORQUE, tau)
    _put9(out, R_D, R_d)
    _put3(out, OMEGA_D_OUT, omega_d)
    _put3(out, E_X, e_x)
    _put3(out, E_V, e_v)
    _put3(out, E_R, e_R)
    _put3(out, E_OMEGA, e_W)
    _put3(out, CHI_OUT, chi)
    out[FROZEN] = 1.0 if frozen else 0.0
    out[LIMITED] = 1.0 if limited else 0.0


@kernel
def attitude_step(S, P, out, R, omega, R_d_ref, omega_d_ref, thrust, landing):
    """:meth:`GeometricController.update_attitude` on the vectors: eqs (10)-(12) on the setpoint's
    ``R_d``, ``Omega_d`` (limited by the envelope) and the resolver on its thrust."""
    R_d, omega_d = R_d_ref, omega_d_ref
    f = thrust * P[COLLECTIVE_MAX]
    limited = False
    if P[ENVELOPE] != 0.0:
        R_d, limited = tilt_limited(R_d, P[TILT_MAX_LAND] if landing else P[TILT_MAX])
        if limited:  # the same rotation rate in space, in the clamped frame
            omega_d = mat_t_vec(R_d, mat_vec(R_d_ref, omega_d))
        tmin, tmax = P[THRUST_MIN], P[THRUST_MAX]
        if not tmin <= f <= tmax:
            f, limited = pmin(pmax(f, tmin), tmax), True
        n = py_pow(omega_d[0] * omega_d[0] + omega_d[1] * omega_d[1] + omega_d[2] * omega_d[2], 0.5)
        rmax = P[ENV_RATE_MAX]
        if n > rmax:
            s = rmax / n
            omega_d, limited = (omega_d[0] * s, omega_d[1] * s, omega_d[2] * s), True
    tau, e_R, e_W = attitude_control(_matrix(P, J), P[K_R], P[K_OMEGA], R, omega, R_d, omega_d, (0.0, 0.0, 0.0))
    resolve_into(S, P, out, tau[0], tau[1], tau[2], f)
    # the position loop's memory of R_d: its first Omega_d after this starts from zero, not a jump
    rates_reset(S)
    _put9(S, R_D_PREV, R_d)
    S[HAS_R_D_PREV] = 1.0
    out[THRUST] = f
    _put3(out, TORQUE, tau)
    _put9(out, R_D, R_d)
    _put3(out, OMEGA_D_OUT, omega_d)
    _put3(out, E_X, (0.0, 0.0, 0.0))
    _put3(out, E_V, (0.0, 0.0, 0.0))
    _put3(out, E_R, e_R)
    _put3(out, E_OMEGA, e_W)
    _put3(out, CHI_OUT, (S[CHI], S[CHI + 1], S[CHI + 2]))
    out[FROZEN] = 1.0
    out[LIMITED] = 1.0 if limited else 0.0


def output_from(o: list) -> ControlOutput:
    """The :class:`ControlOutput` of an output vector's values."""
    return ControlOutput(
        o[THRUST],
        (o[TORQUE], o[TORQUE + 1], o[TORQUE + 2]),
        ((o[R_D], o[R_D + 1], o[R_D + 2]), (o[R_D + 3], o[R_D + 4], o[R_D + 5]), (o[R_D + 6], o[R_D + 7], o[R_D + 8])),
        (o[OMEGA_D_OUT], o[OMEGA_D_OUT + 1], o[OMEGA_D_OUT + 2]),
        (o[E_X], o[E_X + 1], o[E_X + 2]),
        (o[E_V], o[E_V + 1], o[E_V + 2]),
        (o[E_R], o[E_R + 1], o[E_R + 2]),
        (o[E_OMEGA], o[E_OMEGA + 1], o[E_OMEGA + 2]),
        (o[CHI_OUT], o[CHI_OUT + 1], o[CHI_OUT + 2]),
        allocation_from(o),
        o[FROZEN] != 0.0,
        o[LIMITED] != 0.0,
    )


def _v3(v) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def _m3(M) -> Mat3:
    return (_v3(M[0]), _v3(M[1]), _v3(M[2]))


def controller_parameters(P, airframe: Airframe, gains: Gains) -> None:
    """Write the attitude loop's slots of a controller's parameter vector ``P`` (the position
    controller, the desired rates and the resolver write theirs)."""
    P[K_R], P[K_OMEGA] = gains.k_R, gains.k_Omega
    for r in range(3):
        for c in range(3):
            P[J + 3 * r + c] = airframe.J[r][c]


class GeometricController:
    """SE(3) geometric controller of the paper with its resolver.

    ``envelope`` (autopilot.control.envelope.Envelope, e.g. ``envelope_from_params``)
    limits the thrust vector's tilt and magnitude; None keeps the paper's
    controller exactly. ``update(..., landing=True)`` uses the landing tilt.

    Its state, parameters and outputs are the vectors ``S``, ``P``, ``O`` of
    autopilot/control/layout.py; ``position``, ``rates`` and ``resolver`` are views of their slots."""

    def __init__(
        self,
        airframe: Airframe,
        gains: Gains | None = None,
        resolver: ResolverConfig | None = None,
        limits: ActuatorLimits | None = None,
        rates_mode: str = "filtered",
        envelope: Envelope | None = None,
    ):
        self.af = airframe
        self.gains = gains or Gains()
        self.resolver_config = resolver or ResolverConfig()
        self.S, self.P, self.O = vector(STATE_SIZE), vector(PARAM_SIZE), vector(OUTPUT_SIZE)
        vectors = (self.S, self.P, self.O)
        rc = self.resolver_config
        model = AllocationModel.from_airframe(airframe, exact=rc.exact_model, thrust=rc.thrust_condition)
        self.resolver = make_resolver(
            rc.kind,
            model,
            limits or ActuatorLimits.from_airframe(airframe),
            airframe.weight,
            rc.max_iterations,
            rc.tolerance,
            rc.desaturate,
            vectors,
        )
        g = self.gains
        self.position = PositionController(airframe.mass, airframe.g, g.k_x, g.k_v, g.k_i, g.chi_max, envelope, vectors)
        self.rates = DesiredRates(g.rates_tau, rates_mode, envelope.rate_max if envelope is not None else None, vectors)
        controller_parameters(self.P, airframe, g)
        self.collective_max = max_collective_thrust(airframe)  # N: AttitudeReference.thrust = 1
        self.P[COLLECTIVE_MAX] = self.collective_max
        self.envelope = envelope
        self.S[HAS_R_D_PREV] = 0.0

    def reset(self) -> None:
        self.position.reset()
        self.rates.reset()
        self.resolver.reset()
        self.S[HAS_R_D_PREV] = 0.0

    def bind(self, S, P, out) -> None:
        """Move the controller's vectors into ``S``, ``P``, ``out`` (a row of a batch,
        autopilot/control/batch.py): their values copied in, the controller and its parts views of
        them from now on."""
        for new, old in ((S, self.S), (P, self.P), (out, self.O)):
            for i in range(len(old)):
                new[i] = old[i]
        self.S, self.P, self.O = S, P, out
        self.position._S, self.position._P = S, P
        self.rates._S, self.rates._P = S, P
        self.resolver._S, self.resolver._P, self.resolver._O = S, P, out

    @property
    def envelope(self) -> Envelope | None:
        return self.position.envelope

    @envelope.setter
    def envelope(self, value: Envelope | None) -> None:
        """Swap the envelope (new parameters) without resetting the controller."""
        self.position.envelope = value
        self.rates.rate_max = value.rate_max if value is not None else None
        if value is not None:
            P = self.P
            P[TILT_MAX], P[TILT_MAX_LAND], P[ENV_RATE_MAX] = value.tilt_max, value.tilt_max_land, value.rate_max

    @property
    def _R_d(self) -> Mat3 | None:
        if self.S[HAS_R_D_PREV] == 0.0:
            return None
        s = as_floats(self.S)
        i = R_D_PREV
        return ((s[i], s[i + 1], s[i + 2]), (s[i + 3], s[i + 4], s[i + 5]), (s[i + 6], s[i + 7], s[i + 8]))

    def update(self, state: VehicleState, ref: ReferenceSample, dt: float, landing: bool = False) -> ControlOutput:
        O = self.O  # noqa: E741  # the outputs vector of autopilot/control/layout.py
        control_step(
            self.S,
            self.P,
            O,
            state.position,
            state.velocity,
            state.R,
            state.angular_velocity,
            ref.position,
            ref.velocity,
            ref.acceleration,
            ref.yaw,
            dt,
            landing,
        )
        return output_from(O.tolist() if COMPILED else O)

    def load_kernels(self) -> None:
        """One control step on copies of the vectors (the controller unchanged): what loads its
        machine code, for :func:`trisitl_foundation.compiled.in_background`."""
        z = (0.0, 0.0, 0.0)
        eye = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
        control_step(self.S.copy(), self.P.copy(), self.O.copy(), z, z, eye, z, z, z, z, 0.0, 0.004, False)

    def update_attitude(
        self, state: VehicleState, ref: AttitudeReference, dt: float, landing: bool = False
    ) -> ControlOutput:
        """Fly an attitude setpoint directly: eqs (10)-(12) on ``R_d``, ``Omega_d`` of the setpoint
        and the resolver on its thrust; eqs (14)-(16) are skipped and the integrator is frozen
        (kept, so position control takes over where it left). With an envelope the tilt of
        ``R_d`` is clamped to MPC_TILTMAX_AIR (MPC_TILTMAX_LND with ``landing``), the thrust to
        [MPC_THR_MIN, MPC_THR_MAX] and ``|Omega_d|`` to TRI_OMEGA_D_MAX (docs/safety.md)."""
        attitude_step(
            self.S,
            self.P,
            self.O,
            _m3(state.R),
            _v3(state.angular_velocity),
            _m3(ref.R_d),
            _v3(ref.omega_d),
            float(ref.thrust),
            bool(landing),
        )
        return output_from(as_floats(self.O))
