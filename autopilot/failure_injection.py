"""Sensor failure injection, PX4's way (pure: no sockets, no clock).

PX4 SITL takes ``MAV_CMD_INJECT_FAILURE`` (param1 FAILURE_UNIT, param2
FAILURE_TYPE, param3 instance, 0 = all) when ``SYS_FAILURE_EN`` is 1 and
applies it where the simulator's data enter the autopilot: the sensor drops
out (``off``) or repeats its last value (``stuck``) before any estimator
sees it. So does trisitl: the HIL shell (autopilot/mavlink/) passes
every HIL_SENSOR and HIL_GPS through :meth:`FailureInjector.sensor_fields`
and :meth:`FailureInjector.gps`, and the EKF's health, the failsafes and the
telemetry react as they would to a real failure.

Supported: ``off`` and ``ok`` for gyro, accelerometer, magnetometer,
barometer and GPS; ``stuck`` for the magnetometer, barometer and GPS. Any
other unit or type is refused as UNSUPPORTED (as PX4 refuses what neither it
nor the simulator implements), an instance other than 0 or 1 as DENIED
(there is one of each sensor); with ``SYS_FAILURE_EN`` 0 every injection is
DENIED.
"""

from __future__ import annotations

from dataclasses import dataclass

from trisitl.foundation.hil import FIELDS_ACCEL, FIELDS_BARO, FIELDS_GYRO, FIELDS_MAG

# MAVLink FAILURE_UNIT and FAILURE_TYPE (common.xml)
UNIT_GYRO, UNIT_ACCEL, UNIT_MAG, UNIT_BARO, UNIT_GPS = 0, 1, 2, 3, 4
TYPE_OK, TYPE_OFF, TYPE_STUCK = 0, 1, 2
UNIT_NAMES = {UNIT_GYRO: "gyro", UNIT_ACCEL: "accel", UNIT_MAG: "mag", UNIT_BARO: "baro", UNIT_GPS: "gps"}
TYPE_NAMES = {0: "ok", 1: "off", 2: "stuck", 3: "garbage", 4: "wrong", 5: "slow", 6: "delayed", 7: "intermittent"}
SUPPORTED = {UNIT_GYRO: {TYPE_OK, TYPE_OFF}, UNIT_ACCEL: {TYPE_OK, TYPE_OFF},
             UNIT_MAG: {TYPE_OK, TYPE_OFF, TYPE_STUCK}, UNIT_BARO: {TYPE_OK, TYPE_OFF, TYPE_STUCK},
             UNIT_GPS: {TYPE_OK, TYPE_OFF, TYPE_STUCK}}
_FIELDS = {UNIT_GYRO: FIELDS_GYRO, UNIT_ACCEL: FIELDS_ACCEL, UNIT_MAG: FIELDS_MAG, UNIT_BARO: FIELDS_BARO}
# HIL_SENSOR attributes a stuck sensor keeps repeating
_STUCK_ATTRS = {UNIT_MAG: ("xmag", "ymag", "zmag"), UNIT_BARO: ("abs_pressure", "pressure_alt", "temperature")}


@dataclass(frozen=True)
class InjectResult:
    result: str  # "accepted", "denied" or "unsupported"
    text: str


class FailureInjector:
    """The active failures of one vehicle and how they change what the sensors deliver."""

    def __init__(self):
        self.failures: dict[int, int] = {}  # unit -> type, only units that are failed
        self._stuck: dict[int, tuple] = {}  # unit -> the values it repeats
        self._last: dict[int, tuple] = {}  # unit -> its last good values (what "stuck" freezes)
        self._last_gps = None

    @property
    def active(self) -> bool:
        return bool(self.failures)

    def command(self, enabled: bool, unit, ftype, instance) -> InjectResult:
        """MAV_CMD_INJECT_FAILURE's params 1-3 (floats off the wire)."""
        try:
            u, t, i = int(unit), int(ftype), int(instance)
            if (u, t, i) != (unit, ftype, instance):
                raise ValueError
        except (TypeError, ValueError, OverflowError):
            return InjectResult("denied", "Failure injection: unit, type and instance must be whole numbers")
        if not enabled:
            return InjectResult("denied", "Failure injection is disabled: set SYS_FAILURE_EN to 1")
        if u not in SUPPORTED or t not in SUPPORTED[u]:
            what = f"{UNIT_NAMES.get(u, f'unit {u}')} {TYPE_NAMES.get(t, f'type {t}')}"
            return InjectResult("unsupported", f"Failure injection: {what} not supported")
        if i not in (0, 1):
            return InjectResult("denied", f"Failure injection: no {UNIT_NAMES[u]} instance {i} (one of each)")
        name = f"{UNIT_NAMES[u]} {TYPE_NAMES[t]}"
        if t == TYPE_OK:
            self.failures.pop(u, None)
            self._stuck.pop(u, None)
            return InjectResult("accepted", f"Failure injection: {UNIT_NAMES[u]} ok")
        self.failures[u] = t
        if t == TYPE_STUCK:
            last = self._last_gps if u == UNIT_GPS else self._last.get(u)
            if last is not None:
                self._stuck[u] = last
        return InjectResult("accepted", f"Failure injection: {name}")

    def sensor_fields(self, m) -> int:
        """The ``fields_updated`` of a HIL_SENSOR after the failures: off sensors' bits cleared,
        stuck sensors' values replaced (on ``m``) by the ones they froze at."""
        f = m.fields_updated
        for u, attrs in _STUCK_ATTRS.items():
            if self.failures.get(u) == TYPE_STUCK:
                values = self._stuck.setdefault(u, tuple(getattr(m, a) for a in attrs))
                for a, v in zip(attrs, values):
                    setattr(m, a, v)
            elif f & _FIELDS[u]:
                self._last[u] = tuple(getattr(m, a) for a in attrs)
        for u, t in self.failures.items():
            if t == TYPE_OFF and u in _FIELDS:
                f &= ~_FIELDS[u]
        return f

    def gps(self, m):
        """The HIL_GPS the autopilot gets instead of ``m``: None while the GPS is off, the frozen
        fix (with ``m``'s time) while it is stuck."""
        t = self.failures.get(UNIT_GPS)
        if t is None:
            self._last_gps = m
            return m
        if t == TYPE_OFF:
            return None
        frozen = self._stuck.setdefault(UNIT_GPS, m)
        if frozen is not m:
            for a in ("lat", "lon", "alt", "vn", "ve", "vd", "vel", "cog"):
                setattr(m, a, getattr(frozen, a))
        return m
