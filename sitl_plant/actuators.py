"""Motor and tail-servo dynamics of the plant (pure, deterministic).

Motors: first-order lag of rotor speed with time constant
``motor_time_constant``, command clamped to ``[0, rotor_speed_max *
speed_scale]`` (0 so a disarmed vehicle's rotors stop; the autopilot's resolver
keeps armed rotors at or above ``rotor_speed_min``; ``speed_scale``, 1 unless
a sagging battery lowers it, sitl_plant/battery.py). The lag is advanced with its exact
zero-order-hold solution, so any step size is stable.

Servo: angle clamped to ``+-servo_angle_max``, slew limited to
``servo_rate_max``.

``ideal=True`` (the paper's assumption) applies each command at once: no lag,
no slew limit; the physical limits (maximum speed, servo travel) still hold.

The step is the compiled kernel :func:`actuator_step` on the plant's vectors
(:mod:`sitl_plant.layout`); :class:`Actuators` is the view of those slots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from trisitl_foundation.airframe import ActuatorSpec
from trisitl_foundation.compiled import jitable, pmax, pmin, vector

from sitl_plant.layout import ALPHA, LAG, PARAM_SIZE, ROTOR, SERVO_MAX, SLEW, SPEED_MAX, SPEED_SCALE, STATE_SIZE


@dataclass(frozen=True)
class ActuatorCommand:
    """What the plant's actuators are asked to do: rotor speeds in rpm (the
    units of ``c_T``) and the tail-servo angle in rad."""

    rotor_speeds: tuple[float, float, float]
    servo_angle: float

    @staticmethod
    def stopped() -> "ActuatorCommand":
        return ActuatorCommand((0.0, 0.0, 0.0), 0.0)


@jitable
def actuator_step(S, P, c1, c2, c3, a):
    """Advance the motors and the servo one plant step toward the command (zero-order hold).

    ``c1..c3`` rotor speeds (rpm), ``a`` tail angle (rad); non-finite commands are treated as
    "stop" (a rotor) or "hold" (the servo) rather than poisoning the state."""
    wmax = P[SPEED_MAX] * P[SPEED_SCALE]
    lag = P[LAG]
    c1 = pmin(pmax(c1, 0.0), wmax) if c1 == c1 else 0.0
    c2 = pmin(pmax(c2, 0.0), wmax) if c2 == c2 else 0.0
    c3 = pmin(pmax(c3, 0.0), wmax) if c3 == c3 else 0.0
    S[ROTOR] += lag * (c1 - S[ROTOR])
    S[ROTOR + 1] += lag * (c2 - S[ROTOR + 1])
    S[ROTOR + 2] += lag * (c3 - S[ROTOR + 2])
    amax = P[SERVO_MAX]
    alpha = S[ALPHA]
    a = pmin(pmax(a, -amax), amax) if a == a else alpha
    da = a - alpha
    slew = P[SLEW]
    if da > slew:
        da = slew
    elif da < -slew:
        da = -slew
    S[ALPHA] = alpha + da


def actuator_parameters(P, spec: ActuatorSpec, dt: float, ideal: bool) -> None:
    """Write the actuators' slots of a plant's parameter vector ``P``."""
    tau = spec.motor_time_constant
    P[LAG] = 1.0 if (ideal or tau <= 0.0) else 1.0 - math.exp(-dt / tau)
    P[SPEED_MAX] = spec.rotor_speed_max
    P[SPEED_SCALE] = 1.0
    P[SERVO_MAX] = spec.servo_angle_max
    P[SLEW] = math.inf if ideal else spec.servo_rate_max * dt


class Actuators:
    """The three motors and the servo: a view of their slots in a plant's vectors ``S`` and ``P``
    (its own vectors when none are given)."""

    __slots__ = ("spec", "ideal", "dt", "_S", "_P")

    def __init__(self, spec: ActuatorSpec, dt: float, ideal: bool = False, vectors=None):
        self.spec = spec
        self.ideal = ideal
        self.dt = dt
        self._S, self._P = vectors if vectors is not None else (vector(STATE_SIZE), vector(PARAM_SIZE))
        actuator_parameters(self._P, spec, dt, ideal)

    def reset(self, rotor_speeds=(0.0, 0.0, 0.0), servo_angle: float = 0.0) -> None:
        S = self._S
        S[ROTOR], S[ROTOR + 1], S[ROTOR + 2] = (float(w) for w in rotor_speeds)
        S[ALPHA] = float(servo_angle)

    def step(self, cmd: ActuatorCommand) -> None:
        """Advance one plant step of ``dt`` toward ``cmd`` (zero-order hold)."""
        c1, c2, c3 = cmd.rotor_speeds
        actuator_step(self._S, self._P, float(c1), float(c2), float(c3), float(cmd.servo_angle))

    @property
    def w1(self) -> float:
        return float(self._S[ROTOR])

    @property
    def w2(self) -> float:
        return float(self._S[ROTOR + 1])

    @property
    def w3(self) -> float:
        return float(self._S[ROTOR + 2])

    @property
    def alpha(self) -> float:
        return float(self._S[ALPHA])

    @property
    def speed_scale(self) -> float:
        return float(self._P[SPEED_SCALE])

    @speed_scale.setter
    def speed_scale(self, value: float) -> None:
        self._P[SPEED_SCALE] = value

    @property
    def rotor_speeds(self) -> tuple[float, float, float]:
        S = self._S
        return (float(S[ROTOR]), float(S[ROTOR + 1]), float(S[ROTOR + 2]))
