"""Airframe description file (TOML), shared by the plant and the autopilot.

The plant and the autopilot never import each other; the airframe file and
the MAVLink wire are all they share. Keys follow Table 1's symbols; the
actuator section holds limits and dynamics that the paper leaves out (it
assumes ideal actuators), chosen on purpose and documented in
``docs/airframe.md``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from trisitl_foundation.rotations import Mat3

DEFAULT_AIRFRAME = "paper_trirotor.toml"


class AirframeError(ValueError):
    """A missing, malformed or out-of-range key in an airframe file."""


@dataclass(frozen=True)
class ActuatorSpec:
    rotor_speed_min: float  # rpm (the units of c_T): idle speed while armed
    rotor_speed_max: float  # rpm
    motor_time_constant: float  # s, first-order lag of rotor speed
    servo_angle_max: float  # rad, |alpha| limit of the tail servo
    servo_rate_max: float  # rad/s, tail servo slew-rate limit


@dataclass(frozen=True)
class BatterySpec:
    """The flight battery (``[battery]``, docs/battery.md): a LiPo pack and what draws on it."""

    cells: int  # in series
    capacity: float  # Ah
    internal_resistance: float  # ohm, the whole pack's (cells, wiring, connectors)
    propulsion_efficiency: float  # shaft power / electrical power of motor + ESC, 0..1
    avionics_current: float  # A drawn whatever the rotors do (flight controller, GPS, radio)


@dataclass(frozen=True)
class Airframe:
    name: str
    mass: float  # kg
    g: float  # m/s^2
    c_T: float  # N per rpm^2
    c_Q: float  # N m per rpm^2
    J: Mat3  # kg m^2, body FRD
    l1: float  # m, tail rotor arm (rotor 1 at (+l1, 0, 0))
    l2: float  # m, longitudinal offset of rotors 2 and 3 (at x = -l2)
    l3: float  # m, lateral offset of rotors 2 and 3 (at y = +-l3)
    actuators: ActuatorSpec
    drag_coefficient: float = 0.0  # N s^2/m^2, isotropic quadratic drag; 0 = the paper's drag-free model
    source: str = "<built-in>"
    battery: BatterySpec | None = None  # None: no battery modelled (the rotors never run short of voltage)

    @property
    def k(self) -> float:
        """Reaction-torque arm ``c_Q / c_T`` in metres (0.019677 m, docs/flight-model.md)."""
        return self.c_Q / self.c_T

    @property
    def thrust_max(self) -> float:
        return self.c_T * self.actuators.rotor_speed_max**2

    @property
    def weight(self) -> float:
        return self.mass * self.g


_REQUIRED_SCALARS = ("mass", "g", "c_T", "c_Q", "l1", "l2", "l3")
_ACTUATOR_KEYS = (
    "rotor_speed_min",
    "rotor_speed_max",
    "motor_time_constant",
    "servo_angle_max",
    "servo_rate_max",
)


def _number(table: dict, key: str, where: str, *, positive: bool = True, allow_zero: bool = False) -> float:
    if key not in table:
        raise AirframeError(f"{where}: missing key '{key}'")
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise AirframeError(f"{where}: key '{key}' must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise AirframeError(f"{where}: key '{key}' must be finite, got {value!r}")
    if positive and (value < 0.0 or (value == 0.0 and not allow_zero)):
        raise AirframeError(f"{where}: key '{key}' must be {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return value


def _inertia(table: dict, where: str) -> Mat3:
    if "J" not in table:
        raise AirframeError(f"{where}: missing key 'J'")
    J = table["J"]
    ok = isinstance(J, list) and len(J) == 3 and all(isinstance(r, list) and len(r) == 3 for r in J)
    if ok:
        ok = all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for r in J for x in r)
    if not ok:
        raise AirframeError(f"{where}: key 'J' must be a 3x3 list of numbers (kg m^2), got {J!r}")
    M = tuple(tuple(float(x) for x in r) for r in J)
    if any(abs(M[i][j] - M[j][i]) > 1e-12 * max(1.0, abs(M[i][j])) for i in range(3) for j in range(3)):
        raise AirframeError(f"{where}: key 'J' must be symmetric, got {J!r}")
    # positive definite via leading principal minors (Sylvester)
    m1 = M[0][0]
    m2 = M[0][0] * M[1][1] - M[0][1] * M[1][0]
    m3 = (
        M[0][0] * (M[1][1] * M[2][2] - M[1][2] * M[2][1])
        - M[0][1] * (M[1][0] * M[2][2] - M[1][2] * M[2][0])
        + M[0][2] * (M[1][0] * M[2][1] - M[1][1] * M[2][0])
    )
    if not (m1 > 0 and m2 > 0 and m3 > 0):
        raise AirframeError(f"{where}: key 'J' must be positive definite, got {J!r}")
    return M  # type: ignore[return-value]


def parse_airframe(data: dict, source: str) -> Airframe:
    """Validate a decoded TOML table; every error names the key and the file."""
    values = {key: _number(data, key, source) for key in _REQUIRED_SCALARS}
    J = _inertia(data, source)
    act = data.get("actuators")
    if not isinstance(act, dict):
        raise AirframeError(f"{source}: missing table '[actuators]'")
    where = f"{source} [actuators]"
    a = {
        key: _number(act, key, where, allow_zero=key in ("rotor_speed_min", "motor_time_constant"))
        for key in _ACTUATOR_KEYS
    }
    if a["rotor_speed_min"] >= a["rotor_speed_max"]:
        raise AirframeError(f"{where}: key 'rotor_speed_min' must be below 'rotor_speed_max'")
    if a["servo_angle_max"] >= math.pi / 2:
        raise AirframeError(f"{where}: key 'servo_angle_max' must be below pi/2 rad, got {a['servo_angle_max']}")
    drag = 0.0
    if "aero" in data:
        if not isinstance(data["aero"], dict):
            raise AirframeError(f"{source}: 'aero' must be a table")
        if "drag_coefficient" in data["aero"]:
            drag = _number(data["aero"], "drag_coefficient", f"{source} [aero]", allow_zero=True)
    battery = _battery(data["battery"], f"{source} [battery]") if "battery" in data else None
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise AirframeError(f"{source}: key 'name' must be a string")
    frame = Airframe(
        name=name, J=J, actuators=ActuatorSpec(**a), drag_coefficient=drag, source=source, battery=battery, **values
    )
    if frame.thrust_max * 3 <= frame.weight:
        raise AirframeError(
            f"{where}: 'rotor_speed_max' gives {3 * frame.thrust_max:.2f} N in all, "
            f"not enough to lift {frame.weight:.2f} N"
        )
    return frame


def _battery(table, where: str) -> BatterySpec:
    if not isinstance(table, dict):
        raise AirframeError(f"{where}: must be a table")
    cells = _number(table, "cells", where)
    if cells != int(cells) or not 1 <= cells <= 14:
        raise AirframeError(f"{where}: key 'cells' must be a whole number 1..14, got {table['cells']!r}")
    eff = _number(table, "propulsion_efficiency", where)
    if eff > 1.0:
        raise AirframeError(f"{where}: key 'propulsion_efficiency' must be at most 1, got {eff!r}")
    return BatterySpec(
        int(cells),
        _number(table, "capacity_mah", where) * 1e-3,
        _number(table, "internal_resistance", where, allow_zero=True),
        eff,
        _number(table, "avionics_current", where, allow_zero=True),
    )


def load_airframe(path: str | Path | None = None) -> Airframe:
    """Load an airframe file; ``None`` loads the shipped paper vehicle."""
    if path is None:
        ref = resources.files("trisitl_foundation.airframes").joinpath(DEFAULT_AIRFRAME)
        text = ref.read_text(encoding="utf-8")
        source = f"<trisitl>/foundation/airframes/{DEFAULT_AIRFRAME}"
    else:
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise AirframeError(f"{p}: cannot read airframe file: {exc.strerror or exc}") from exc
        source = str(p)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise AirframeError(f"{source}: not valid TOML: {exc}") from exc
    return parse_airframe(data, source)
