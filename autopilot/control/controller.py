"""The whole control step: position controller -> desired attitude -> attitude
controller -> Command Signal Resolver (paper Figure 3). Pure: the caller
supplies the state estimate, the reference sample and the step ``dt``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from trisitl_foundation.airframe import Airframe
from trisitl_foundation.rotations import Mat3, Vec3, mat_t_vec, mat_vec

from autopilot.control.allocation import ActuatorLimits, Allocation, AllocationModel, make_resolver
from autopilot.control.attitude_control import attitude_control
from autopilot.control.envelope import Envelope, limit_tilt, max_collective_thrust
from autopilot.control.position_control import DesiredRates, PositionController, desired_attitude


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


class GeometricController:
    """SE(3) geometric controller of the paper with its resolver.

    ``envelope`` (autopilot.control.envelope.Envelope, e.g. ``envelope_from_params``)
    limits the thrust vector's tilt and magnitude; None keeps the paper's
    controller exactly. ``update(..., landing=True)`` uses the landing tilt."""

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
        )
        g = self.gains
        self.position = PositionController(airframe.mass, airframe.g, g.k_x, g.k_v, g.k_i, g.chi_max, envelope)
        self.rates = DesiredRates(g.rates_tau, rates_mode, envelope.rate_max if envelope is not None else None)
        self._R_d: Mat3 | None = None
        self.collective_max = max_collective_thrust(airframe)  # N: AttitudeReference.thrust = 1

    def reset(self) -> None:
        self.position.reset()
        self.rates.reset()
        self.resolver.reset()
        self._R_d = None

    @property
    def envelope(self) -> Envelope | None:
        return self.position.envelope

    @envelope.setter
    def envelope(self, value: Envelope | None) -> None:
        """Swap the envelope (new parameters) without resetting the controller."""
        self.position.envelope = value
        self.rates.rate_max = value.rate_max if value is not None else None

    def update(self, state: VehicleState, ref: ReferenceSample, dt: float, landing: bool = False) -> ControlOutput:
        g = self.gains
        R = state.R
        pos = self.position.update(
            state.position, state.velocity, R, ref.position, ref.velocity, ref.acceleration, landing
        )
        R_d = desired_attitude(pos.thrust_vector, ref.yaw, R, self._R_d)
        self._R_d = R_d
        omega_d, omega_d_dot = self.rates.update(R_d, dt)
        tau, e_R, e_W = attitude_control(
            self.af.J, g.k_R, g.k_Omega, R, state.angular_velocity, R_d, omega_d, omega_d_dot
        )
        alloc = self.resolver.resolve(tau, pos.thrust)
        frozen = alloc.any_saturated or pos.limited  # anti-windup: actuators or envelope at a limit
        self.position.accumulate(dt, frozen)
        return ControlOutput(
            pos.thrust, tau, R_d, omega_d, pos.e_x, pos.e_v, e_R, e_W, pos.chi, alloc, frozen, pos.limited
        )

    def update_attitude(
        self, state: VehicleState, ref: AttitudeReference, dt: float, landing: bool = False
    ) -> ControlOutput:
        """Fly an attitude setpoint directly: eqs (10)-(12) on ``R_d``, ``Omega_d`` of the setpoint
        and the resolver on its thrust; eqs (14)-(16) are skipped and the integrator is frozen
        (kept, so position control takes over where it left). With an envelope the tilt of
        ``R_d`` is clamped to MPC_TILTMAX_AIR (MPC_TILTMAX_LND with ``landing``), the thrust to
        [MPC_THR_MIN, MPC_THR_MAX] and ``|Omega_d|`` to TRI_OMEGA_D_MAX (docs/safety.md)."""
        g = self.gains
        R_d, omega_d = ref.R_d, ref.omega_d
        f = ref.thrust * self.collective_max
        limited = False
        env = self.envelope
        if env is not None:
            R_d, limited = limit_tilt(R_d, env.tilt_max_land if landing else env.tilt_max)
            if limited:  # the same rotation rate in space, in the clamped frame
                omega_d = mat_t_vec(R_d, mat_vec(ref.R_d, omega_d))
            if not env.thrust_min <= f <= env.thrust_max:
                f, limited = min(max(f, env.thrust_min), env.thrust_max), True
            n = (omega_d[0] * omega_d[0] + omega_d[1] * omega_d[1] + omega_d[2] * omega_d[2]) ** 0.5
            if n > env.rate_max:
                s = env.rate_max / n
                omega_d, limited = (omega_d[0] * s, omega_d[1] * s, omega_d[2] * s), True
        tau, e_R, e_W = attitude_control(
            self.af.J, g.k_R, g.k_Omega, state.R, state.angular_velocity, R_d, omega_d, (0.0, 0.0, 0.0)
        )
        alloc = self.resolver.resolve(tau, f)
        # the position loop's memory of R_d: its first Omega_d after this starts from zero, not a jump
        self.rates.reset()
        self._R_d = R_d
        zero = (0.0, 0.0, 0.0)
        return ControlOutput(f, tau, R_d, omega_d, zero, zero, e_R, e_W, self.position.chi, alloc, True, limited)
