"""The flight battery of the plant (pure, deterministic, scalar floats; docs/battery.md).

A LiPo pack of ``cells`` in series, capacity ``C`` (Ah), internal resistance
``R`` (ohm, the pack's), feeding the three motors through ESCs of efficiency
``eta`` and the avionics (a constant ``I_av``):

    P_i  = tau_i omega_i = c_Q w_i^2 * w_i (2 pi / 60)     shaft power of rotor i (w_i in rpm)
    E    = cells * OCV(SoC)                                 open-circuit voltage (LiPo curve)
    V    = E - R (I_p + I_av)                               terminal voltage
    V I_p = sum P_i / eta                                   the propulsion current, solved exactly:
    I_p  = (E' - sqrt(E'^2 - 4 R P)) / (2 R),  E' = E - R I_av,  P = sum P_i / eta
    dSoC/dt = -drain (I_p + I_av) / (3600 C)                stops at ``min_level``

The motors' top speed follows the terminal voltage: ``rotor_speed_max`` is
reached at the nominal 3.7 V a cell and above, ``rotor_speed_max * V /
(3.7 cells)`` below (a motor's loaded speed is about Kv times its voltage), so
a tired, sagging battery saturates sooner. The scale a step computes applies
to the next step's commands (the one-step delay breaks the loop speed ->
current -> voltage -> speed).

``drain`` multiplies the charge drawn (20: a 16-minute pack is empty in 48 s,
for long sessions the other way round: 0.1) and ``min_level`` is the floor
draining stops at, as PX4 SITL's simulated battery (SIM_BAT_DRAIN, SIM_BAT_MIN_PCT).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from trisitl_foundation.airframe import BatterySpec

RPM_TO_RAD_S = 2.0 * math.pi / 60.0
CELL_NOMINAL = 3.7  # V: a LiPo cell's nominal voltage, where the motors reach rotor_speed_max
# Open-circuit voltage of a LiPo cell (V, at rest) at state of charge 0, 0.05, ..., 1 (a common hobby table)
LIPO_OCV = (
    3.27,
    3.61,
    3.69,
    3.71,
    3.73,
    3.75,
    3.77,
    3.79,
    3.80,
    3.82,
    3.84,
    3.85,
    3.87,
    3.91,
    3.95,
    3.98,
    4.02,
    4.08,
    4.11,
    4.15,
    4.20,
)
_N = len(LIPO_OCV) - 1


def cell_ocv(soc: float) -> float:
    """Open-circuit voltage of one cell at state of charge ``soc`` (0..1, clamped), V."""
    x = min(max(soc, 0.0), 1.0) * _N
    i = min(int(x), _N - 1)
    return LIPO_OCV[i] + (x - i) * (LIPO_OCV[i + 1] - LIPO_OCV[i])


def shaft_power(c_Q: float, w: float) -> float:
    """``tau omega`` of one rotor at ``w`` rpm, W (c_Q per rpm^2, the airframe's)."""
    return c_Q * w * w * w * RPM_TO_RAD_S


def propulsion_current(spec: BatterySpec, emf: float, power: float) -> float:
    """The current that delivers ``power`` (electrical, W) at the terminals of a pack of open-circuit
    voltage ``emf`` with the avionics drawing too, A; beyond the pack's maximum power, the current of it."""
    R = spec.internal_resistance
    e = emf - R * spec.avionics_current
    if R <= 0.0:
        return power / e
    d = e * e - 4.0 * R * power
    return (e - math.sqrt(d)) / (2.0 * R) if d > 0.0 else e / (2.0 * R)


@dataclass(frozen=True)
class BatteryConfig:
    spec: BatterySpec
    drain: float = 1.0  # multiplier of the charge drawn
    min_level: float = 0.0  # state of charge draining stops at, 0..1
    initial_level: float = 1.0

    def __post_init__(self):
        if not (self.drain >= 0.0 and math.isfinite(self.drain)):
            raise ValueError(f"battery drain must be >= 0, got {self.drain}")
        if not 0.0 <= self.min_level <= self.initial_level <= 1.0:
            raise ValueError(f"need 0 <= battery minimum {self.min_level} <= initial level {self.initial_level} <= 1")


class Battery:
    """State of the pack: ``soc`` (0..1), ``current`` (A), ``voltage`` (terminal, V), ``consumed`` (Ah,
    drain included), ``energy`` (J, drain included) and ``speed_scale``, the motors' top-speed factor."""

    __slots__ = (
        "config",
        "spec",
        "dt",
        "_k",
        "_per_step",
        "_v_nominal",
        "soc",
        "current",
        "voltage",
        "consumed",
        "energy",
        "speed_scale",
    )

    def __init__(self, config: BatteryConfig, c_Q: float, dt: float):
        self.config = config
        spec = self.spec = config.spec
        self.dt = dt
        self._k = c_Q * RPM_TO_RAD_S / spec.propulsion_efficiency  # electrical W per rpm^3
        self._per_step = config.drain * dt / 3600.0  # Ah drawn per A per step, drain included
        self._v_nominal = CELL_NOMINAL * spec.cells
        self.soc = config.initial_level
        self.consumed = self.energy = 0.0
        self.current = spec.avionics_current
        self.voltage = self.open_circuit_voltage - spec.internal_resistance * self.current
        self.speed_scale = min(1.0, self.voltage / self._v_nominal)

    @property
    def open_circuit_voltage(self) -> float:
        return self.spec.cells * cell_ocv(self.soc)

    def step(self, w1: float, w2: float, w3: float) -> float:
        """One step of ``dt`` with the rotors at ``w1..w3`` rpm; returns the motors' top-speed factor.
        :func:`cell_ocv` and :func:`propulsion_current` written out (the plant's per-step path)."""
        spec = self.spec
        x = self.soc * _N  # cell_ocv; soc stays within [min_level, 1]
        i = int(x)
        if i >= _N:
            i = _N - 1
        emf = spec.cells * (LIPO_OCV[i] + (x - i) * (LIPO_OCV[i + 1] - LIPO_OCV[i]))
        power = self._k * (w1 * w1 * w1 + w2 * w2 * w2 + w3 * w3 * w3)
        R = spec.internal_resistance
        i_av = spec.avionics_current
        if R > 0.0:  # propulsion_current
            e = emf - R * i_av
            d = e * e - 4.0 * R * power
            current = ((e - math.sqrt(d)) / (2.0 * R) if d > 0.0 else e / (2.0 * R)) + i_av
        else:
            current = power / emf + i_av
        v = emf - R * current
        self.current, self.voltage = current, v
        drawn = current * self._per_step
        self.consumed += drawn
        self.energy += drawn * 3600.0 * v
        floor = self.config.min_level
        if self.soc > floor:
            soc = self.soc - drawn / spec.capacity
            self.soc = soc if soc > floor else floor
        s = v / self._v_nominal
        self.speed_scale = s = s if s < 1.0 else 1.0
        return s


def endurance(config: BatteryConfig, shaft_power_w: float, dt: float = 1.0) -> float:
    """Seconds (of simulated time, ``drain`` included) a constant ``shaft_power_w`` (all rotors) takes the pack
    from its initial level to ``min_level`` (to empty when 0): the model's prediction of the hover endurance.
    Constant power, so the current rises as the voltage falls."""
    spec = config.spec
    if config.drain == 0.0:
        return math.inf if config.initial_level > config.min_level else 0.0
    soc, t = config.initial_level, 0.0
    power = shaft_power_w / spec.propulsion_efficiency
    while soc > config.min_level + 1e-12:
        i = propulsion_current(spec, spec.cells * cell_ocv(soc), power) + spec.avionics_current
        soc -= config.drain * i * dt / 3600.0 / spec.capacity
        t += dt
    return t
