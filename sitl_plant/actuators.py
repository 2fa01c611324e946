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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from trisitl_foundation.airframe import ActuatorSpec


@dataclass(frozen=True)
class ActuatorCommand:
    """What the plant's actuators are asked to do: rotor speeds in rpm (the
    units of ``c_T``) and the tail-servo angle in rad."""

    rotor_speeds: tuple[float, float, float]
    servo_angle: float

    @staticmethod
    def stopped() -> "ActuatorCommand":
        return ActuatorCommand((0.0, 0.0, 0.0), 0.0)


class Actuators:
    """State of the three motors and the servo."""

    __slots__ = ("spec", "ideal", "dt", "_lag", "_max_slew", "w1", "w2", "w3", "alpha", "speed_scale")

    def __init__(self, spec: ActuatorSpec, dt: float, ideal: bool = False):
        self.spec = spec
        self.ideal = ideal
        self.dt = dt
        tau = spec.motor_time_constant
        self._lag = 1.0 if (ideal or tau <= 0.0) else 1.0 - math.exp(-dt / tau)
        self._max_slew = math.inf if ideal else spec.servo_rate_max * dt
        self.w1 = self.w2 = self.w3 = 0.0
        self.alpha = 0.0
        self.speed_scale = 1.0  # the motors' top speed over rotor_speed_max (the battery's voltage sets it)

    def reset(self, rotor_speeds=(0.0, 0.0, 0.0), servo_angle: float = 0.0) -> None:
        self.w1, self.w2, self.w3 = (float(w) for w in rotor_speeds)
        self.alpha = float(servo_angle)

    def step(self, cmd: ActuatorCommand) -> None:
        """Advance one plant step of ``dt`` toward ``cmd`` (zero-order hold)."""
        wmax = self.spec.rotor_speed_max * self.speed_scale
        lag = self._lag
        c1, c2, c3 = cmd.rotor_speeds
        # non-finite commands are treated as "stop" rather than poisoning the state
        c1 = min(max(c1, 0.0), wmax) if c1 == c1 else 0.0
        c2 = min(max(c2, 0.0), wmax) if c2 == c2 else 0.0
        c3 = min(max(c3, 0.0), wmax) if c3 == c3 else 0.0
        self.w1 += lag * (c1 - self.w1)
        self.w2 += lag * (c2 - self.w2)
        self.w3 += lag * (c3 - self.w3)
        amax = self.spec.servo_angle_max
        a = cmd.servo_angle
        a = min(max(a, -amax), amax) if a == a else self.alpha
        da = a - self.alpha
        slew = self._max_slew
        if da > slew:
            da = slew
        elif da < -slew:
            da = -slew
        self.alpha += da

    @property
    def rotor_speeds(self) -> tuple[float, float, float]:
        return (self.w1, self.w2, self.w3)
