"""What an agent's action means: the five layers it may act through (``control_mode=``).

Every action is a vector in ``[-1, 1]^n`` (the action space is float32; a float64 action is scaled
as it is, without a float32 rounding); each layer scales it to its own units
(:class:`ActionScales`) and turns it into the plant's :class:`~sitl_plant.actuators.ActuatorCommand`
through as much of the paper's controller as it leaves to the vehicle:

- ``motors`` (n = 4): the plant's own inputs. Rotors 1-3: ``[-1, 1]`` onto
  ``[rotor_speed_min, rotor_speed_max]`` rpm; the tail servo: onto ``+-servo_angle_max`` rad. No
  controller; the plant's motor lag and servo slew act on them.
- ``rates`` (n = 4): collective thrust (``[-1, 1]`` onto 0..1 of the largest thrust with zero
  torque, :func:`~autopilot.control.envelope.max_collective_thrust`) and roll, pitch and yaw
  rates (``+-rate_max`` rad/s, body FRD). Flown as the autopilot flies offboard body rates
  (:class:`~autopilot.navigator.offboard_attitude.OffboardAttitude`: the rates integrated into an
  attitude within a leash of the vehicle's and within MPC_TILTMAX_AIR), then the attitude
  controller (eqs 10-12) and the resolver.
- ``attitude`` (n = 4): collective thrust as above, roll and pitch (``+-tilt_max`` rad) and yaw
  (``+-pi`` rad) of the desired attitude, flown by the attitude controller and the resolver.
- ``position`` (n = 3): a NED position setpoint, the task's origin ``+- position_range`` m per axis.
- ``velocity`` (n = 3): a NED velocity setpoint, ``+- velocity_max`` m/s per axis.

Position and velocity setpoints are shaped as the autopilot shapes offboard setpoints
(:class:`~autopilot.motion_planning.setpoint_tracker.SetpointTracker` within the MPC_* speed,
acceleration and jerk limits) and flown by the paper's whole controller: the position controller
with its integrator (eqs 14-16), the desired attitude (27-29), the attitude controller and the
Command Signal Resolver. Every layer but ``motors`` acts on the state it is given (the truth or
the EKF's estimate, as the environment observes).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from trisitl_foundation.airframe import Airframe
from trisitl_foundation.compiled import jitable
from trisitl_foundation.rotations import Vec3, rot_from_euler

from autopilot.control.allocation import AllocationModel, hover_trim
from autopilot.control.controller import (
    ControlOutput,
    Gains,
    GeometricController,
    ReferenceSample,
    ResolverConfig,
    VehicleState,
)
from autopilot.control.envelope import max_collective_thrust
from autopilot.motion_planning.setpoint_tracker import SetpointTracker
from autopilot.navigator.offboard_attitude import AttitudeSetpoint, OffboardAttitude
from sitl_plant.actuators import ActuatorCommand

CONTROL_MODES = ("motors", "rates", "attitude", "position", "velocity")
# the parameters of the offboard setpoint tracker's limits, in SetpointTracker.set_limits' order
TRACKER_LIMITS = (
    "MPC_XY_VEL_MAX",
    "MPC_Z_VEL_MAX_UP",
    "MPC_Z_VEL_MAX_DN",
    "MPC_ACC_HOR",
    "MPC_ACC_VERT",
    "MPC_JERK_MAX",
)


@dataclass(frozen=True)
class ActionScales:
    """What an action of magnitude 1 means, per layer."""

    rate_max: float = math.radians(220.0)  # rad/s (rates): PX4's default rate limit
    tilt_max: float = math.radians(45.0)  # rad (attitude roll and pitch): MPC_TILTMAX_AIR's default
    position_range: float = 5.0  # m (position): the setpoint's reach from the task's origin, per axis
    velocity_max: float = 5.0  # m/s (velocity), per axis; the tracker holds MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_*

    def __post_init__(self):
        for name in ("rate_max", "tilt_max", "position_range", "velocity_max"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ValueError(f"action scale {name} must be a positive number, got {v!r}")
        if self.tilt_max >= 0.5 * math.pi:
            raise ValueError(f"action scale tilt_max must be below pi/2 rad, got {self.tilt_max!r}")


@jitable
def from_unit(a: float, lo: float, hi: float) -> float:
    """``[-1, 1]`` onto ``[lo, hi]`` (also compiled into the vector environments' kernel)."""
    return lo + 0.5 * (a + 1.0) * (hi - lo)


def _to_unit(x: float, lo: float, hi: float) -> float:
    return 2.0 * (x - lo) / (hi - lo) - 1.0


class ActionLayer:
    """One layer: ``reset`` at the start of an episode, ``command`` every control step."""

    mode = ""
    size = 4
    labels: tuple[str, ...] = ()

    def __init__(
        self,
        belief: Airframe,
        gains: Gains,
        resolver: ResolverConfig,
        params,
        scales: ActionScales,
        origin: Vec3 = (0.0, 0.0, 0.0),
        yaw: float = 0.0,
    ):
        self.af = belief
        self.scales = scales
        self.origin = origin
        self.yaw = yaw
        self.params = params
        self.gains, self.resolver_config = gains, resolver
        self.output: ControlOutput | None = None  # the controller's last step (None for motors)

    def reset(self, state: VehicleState) -> None:
        self.output = None

    def command(self, a: np.ndarray, state: VehicleState, dt: float) -> ActuatorCommand:
        raise NotImplementedError

    def hold(self, hover_point: Vec3 = (0.0, 0.0, 0.0)) -> np.ndarray:
        """The action that asks for a hover (at ``hover_point`` where the layer takes a place)."""
        raise NotImplementedError

    def _command(self, out: ControlOutput) -> ActuatorCommand:
        self.output = out
        alloc = out.allocation
        return ActuatorCommand(alloc.rotor_speeds, alloc.servo_angle)


class MotorLayer(ActionLayer):
    mode = "motors"
    labels = ("rotor 1 (tail) speed", "rotor 2 speed", "rotor 3 speed", "tail servo angle")

    def command(self, a: np.ndarray, state: VehicleState, dt: float) -> ActuatorCommand:
        act = self.af.actuators
        lo, hi = act.rotor_speed_min, act.rotor_speed_max
        w = cast(tuple[float, float, float], tuple(from_unit(float(x), lo, hi) for x in a[:3]))
        return ActuatorCommand(w, float(a[3]) * act.servo_angle_max)

    def encode(self, rotor_speeds, servo_angle: float) -> np.ndarray:
        """The action of these rotor speeds (rpm) and servo angle (rad), in float64: the environment
        scales a float64 action as it is, so :meth:`command` gives them back to the last bit or so
        (in float32 they would be off by up to 2.4e-4 rpm and 4e-8 rad)."""
        act = self.af.actuators
        lo, hi = act.rotor_speed_min, act.rotor_speed_max
        return np.array([*(_to_unit(w, lo, hi) for w in rotor_speeds), servo_angle / act.servo_angle_max], np.float64)

    def hold(self, hover_point: Vec3 = (0.0, 0.0, 0.0)) -> np.ndarray:
        cmd = trim_command(self.af)
        return self.encode(cmd.rotor_speeds, cmd.servo_angle).astype(np.float32)  # in the action space


class _ControllerLayer(ActionLayer):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.controller = GeometricController(self.af, self.gains, self.resolver_config)


class _Navigator:
    """What :class:`OffboardAttitude` reads of the navigator: the parameters, the hover thrust
    (normalised, as the flight stack sets it) and g."""

    def __init__(self, params, airframe: Airframe):
        self.params = params
        self.hover_thrust = airframe.weight / max_collective_thrust(airframe)
        self.g = airframe.g


class _AttitudeLayer(_ControllerLayer):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.nav = _Navigator(self.params, self.af)
        self.attitude = OffboardAttitude(self.nav)

    def reset(self, state: VehicleState) -> None:
        super().reset(state)
        self.controller.reset()
        self.attitude.reset(state)  # type: ignore[arg-type]  # it reads R, position and velocity, which a VehicleState has

    def _fly(self, setpoint: AttitudeSetpoint, state: VehicleState, dt: float) -> ActuatorCommand:
        ref = self.attitude.step(state, dt, setpoint)  # type: ignore[arg-type]  # (as in reset)
        return self._command(self.controller.update_attitude(state, ref, dt))


class RatesLayer(_AttitudeLayer):
    mode = "rates"
    labels = ("collective thrust", "roll rate", "pitch rate", "yaw rate")

    def command(self, a: np.ndarray, state: VehicleState, dt: float) -> ActuatorCommand:
        r = self.scales.rate_max
        rates = (float(a[1]) * r, float(a[2]) * r, float(a[3]) * r)
        return self._fly(AttitudeSetpoint(None, rates, None, from_unit(float(a[0]), 0.0, 1.0)), state, dt)

    def hold(self, hover_point: Vec3 = (0.0, 0.0, 0.0)) -> np.ndarray:
        return np.array([_to_unit(self.nav.hover_thrust, 0.0, 1.0), 0.0, 0.0, 0.0], np.float32)


class AttitudeLayer(_AttitudeLayer):
    mode = "attitude"
    labels = ("collective thrust", "roll", "pitch", "yaw")

    def command(self, a: np.ndarray, state: VehicleState, dt: float) -> ActuatorCommand:
        tilt = self.scales.tilt_max
        R_d = rot_from_euler(float(a[1]) * tilt, float(a[2]) * tilt, float(a[3]) * math.pi)
        return self._fly(AttitudeSetpoint(R_d, None, None, from_unit(float(a[0]), 0.0, 1.0)), state, dt)

    def hold(self, hover_point: Vec3 = (0.0, 0.0, 0.0)) -> np.ndarray:
        return np.array([_to_unit(self.nav.hover_thrust, 0.0, 1.0), 0.0, 0.0, self.yaw / math.pi], np.float32)


class _SetpointLayer(_ControllerLayer):
    size = 3

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.tracker = SetpointTracker()
        self.tracker.set_limits(*(float(self.params[k]) for k in TRACKER_LIMITS))

    def reset(self, state: VehicleState) -> None:
        super().reset(state)
        self.controller.reset()
        self.tracker.reset(state.position, state.velocity)

    def _fly(self, position: Vec3 | None, velocity: Vec3 | None, state: VehicleState, dt: float) -> ActuatorCommand:
        p, v, acc = self.tracker.step(dt, position, velocity, None)
        return self._command(self.controller.update(state, ReferenceSample(p, v, acc, self.yaw), dt))


@jitable
def position_setpoint(a: Sequence[float] | np.ndarray, origin: Vec3, position_range: float) -> Vec3:
    """The position layer's NED setpoint (m) of action ``a`` (already within ``[-1, 1]``): ``origin
    + a * position_range`` per axis. The environments' origin is (0, 0, 0); a policy flown on an
    autopilot puts it where the task's origin is in the autopilot's local frame (the hover point)."""
    r, o = position_range, origin
    return (o[0] + float(a[0]) * r, o[1] + float(a[1]) * r, o[2] + float(a[2]) * r)


def position_action(setpoint: Vec3, origin: Vec3, position_range: float) -> np.ndarray:
    """The position layer's action (float32) of a NED setpoint: :func:`position_setpoint`'s inverse."""
    r, o = position_range, origin
    return np.array([(setpoint[i] - o[i]) / r for i in range(3)], np.float32)


class PositionLayer(_SetpointLayer):
    mode = "position"
    labels = ("north setpoint", "east setpoint", "down setpoint")

    def command(self, a: np.ndarray, state: VehicleState, dt: float) -> ActuatorCommand:
        return self._fly(position_setpoint(a, self.origin, self.scales.position_range), None, state, dt)

    def hold(self, hover_point: Vec3 = (0.0, 0.0, 0.0)) -> np.ndarray:
        return position_action(hover_point, self.origin, self.scales.position_range)


class VelocityLayer(_SetpointLayer):
    mode = "velocity"
    labels = ("north velocity", "east velocity", "down velocity")

    def command(self, a: np.ndarray, state: VehicleState, dt: float) -> ActuatorCommand:
        s = self.scales.velocity_max
        return self._fly(None, (float(a[0]) * s, float(a[1]) * s, float(a[2]) * s), state, dt)

    def hold(self, hover_point: Vec3 = (0.0, 0.0, 0.0)) -> np.ndarray:
        return np.zeros(3, np.float32)


LAYERS: dict[str, type[ActionLayer]] = {
    c.mode: c for c in (MotorLayer, RatesLayer, AttitudeLayer, PositionLayer, VelocityLayer)
}


def layer_class(mode: str) -> type[ActionLayer]:
    try:
        return LAYERS[mode]
    except KeyError:
        raise ValueError(f"control_mode must be one of {', '.join(CONTROL_MODES)}, got {mode!r}") from None


def trim_command(airframe: Airframe, exact: bool = True) -> ActuatorCommand:
    """The hover trim ``airframe`` believes in (docs/flight-model.md, "Hover trim"): rotor speeds
    (rpm) and tail angle (rad) of zero torque at ``f = m g``."""
    f1, f2, f3, alpha = hover_trim(AllocationModel.from_airframe(airframe, exact=exact), airframe.weight)
    return ActuatorCommand(
        (math.sqrt(f1 / airframe.c_T), math.sqrt(f2 / airframe.c_T), math.sqrt(f3 / airframe.c_T)), alpha
    )
