"""Failure injection, PX4's way (pure: no sockets, no clock).

PX4 takes ``MAV_CMD_INJECT_FAILURE`` (param1 FAILURE_UNIT, param2
FAILURE_TYPE, param3 instance, 0 = all) when ``SYS_FAILURE_EN`` is 1. Its
sensor failures are applied where the simulator's data enter the autopilot,
before any estimator sees them; its motor failures in the control allocator,
which zeroes the failed motor's output. So does trisitl:

- sensors: the flight stack passes every HIL_SENSOR and HIL_GPS through
  :meth:`FailureInjector.sensor_fields` and :meth:`FailureInjector.gps`,
  and the EKF's health, the failsafes and the telemetry react as they would
  to a real failure;
- motors and the tail servo: the flight stack passes its actuator outputs
  through :meth:`FailureInjector.actuators` before they go to the plant, so
  the plant's exact model flies with the dead rotor or the jammed tail, and
  the autopilot's "ESC telemetry" (what the motors were actually given,
  beside what the allocator asked) feeds the motor failure detector
  (autopilot/commander/failure_detector.py).

What each unit x type does is the table in docs/safety.md ("Failure
injection"). Any other unit or type is refused as UNSUPPORTED (as PX4
refuses what neither it nor the simulator implements; the battery too, for
now: this vehicle has no battery model yet), an instance that does not exist
as DENIED (one of each sensor, motors 1..3, servo 1; 0 = all); with
``SYS_FAILURE_EN`` 0 every injection is DENIED. Random failures (garbage,
intermittent) draw from one seeded generator: a run is reproducible.
"""

from __future__ import annotations

import math
import random
from collections import deque
from dataclasses import dataclass

from trisitl_foundation.hil import FIELDS_ACCEL, FIELDS_BARO, FIELDS_GYRO, FIELDS_MAG

# MAVLink FAILURE_UNIT and FAILURE_TYPE (common.xml)
UNIT_GYRO, UNIT_ACCEL, UNIT_MAG, UNIT_BARO, UNIT_GPS = 0, 1, 2, 3, 4
UNIT_BATTERY, UNIT_MOTOR, UNIT_SERVO = 100, 101, 102
TYPE_OK, TYPE_OFF, TYPE_STUCK, TYPE_GARBAGE, TYPE_WRONG, TYPE_SLOW, TYPE_DELAYED, TYPE_INTERMITTENT = range(8)
UNIT_NAMES = {
    UNIT_GYRO: "gyro",
    UNIT_ACCEL: "accel",
    UNIT_MAG: "mag",
    UNIT_BARO: "baro",
    UNIT_GPS: "gps",
    UNIT_BATTERY: "battery",
    UNIT_MOTOR: "motor",
    UNIT_SERVO: "servo",
}
TYPE_NAMES = {
    TYPE_OK: "ok",
    TYPE_OFF: "off",
    TYPE_STUCK: "stuck",
    TYPE_GARBAGE: "garbage",
    TYPE_WRONG: "wrong",
    TYPE_SLOW: "slow",
    TYPE_DELAYED: "delayed",
    TYPE_INTERMITTENT: "intermittent",
}
SENSOR_TYPES = frozenset(TYPE_NAMES)  # every type means something for a sensor
ACTUATOR_TYPES = frozenset((TYPE_OK, TYPE_OFF, TYPE_STUCK))  # a motor or servo runs, stops or jams
SUPPORTED = {
    UNIT_GYRO: SENSOR_TYPES,
    UNIT_ACCEL: SENSOR_TYPES,
    UNIT_MAG: SENSOR_TYPES,
    UNIT_BARO: SENSOR_TYPES,
    UNIT_GPS: SENSOR_TYPES,
    UNIT_MOTOR: ACTUATOR_TYPES,
    UNIT_SERVO: ACTUATOR_TYPES,
    UNIT_BATTERY: frozenset((TYPE_OK, TYPE_OFF, TYPE_WRONG)),
}  # PX4's: the pack gone, or a false level
INSTANCES = {UNIT_MOTOR: 3, UNIT_SERVO: 1, UNIT_BATTERY: 1}  # instances 1..n (0 = all); one of each sensor

# HIL_SENSOR fields and attributes of each sensor unit; HIL_GPS attributes of a fix
_FIELDS = {UNIT_GYRO: FIELDS_GYRO, UNIT_ACCEL: FIELDS_ACCEL, UNIT_MAG: FIELDS_MAG, UNIT_BARO: FIELDS_BARO}
ATTRS = {
    UNIT_GYRO: ("xgyro", "ygyro", "zgyro"),
    UNIT_ACCEL: ("xacc", "yacc", "zacc"),
    UNIT_MAG: ("xmag", "ymag", "zmag"),
    UNIT_BARO: ("abs_pressure", "pressure_alt", "temperature"),
    UNIT_GPS: ("lat", "lon", "alt", "vn", "ve", "vd", "vel", "cog"),
}

# garbage: uniform over each sensor's full scale, as uninitialised memory would read
GARBAGE_RANGE = {
    UNIT_GYRO: ((-34.9, 34.9),) * 3,  # 2000 deg/s
    UNIT_ACCEL: ((-156.9, 156.9),) * 3,  # 16 g
    UNIT_MAG: ((-4.0, 4.0),) * 3,  # gauss
    UNIT_BARO: ((300.0, 1100.0), (-500.0, 9000.0), (-40.0, 85.0)),  # hPa, m, degC
    UNIT_GPS: (
        (-900000000, 900000000),
        (-1800000000, 1800000000),
        (-1000000, 10000000),
        (-32767, 32767),
        (-32767, 32767),
        (-32767, 32767),
        (0, 65535),
        (0, 35999),
    ),
}
# wrong: a plausible value off by a constant (a miscalibrated or disturbed sensor)
WRONG_GYRO = 0.1  # rad/s added about body x (5.7 deg/s: a bias step)
WRONG_ACCEL = 1.0  # m/s^2 added along body x
WRONG_MAG = 0.2  # gauss added along body y (a magnetised payload: tens of degrees of heading)
WRONG_BARO_ALT = 10.0  # m the barometer reads too high (its pressure lowered to match)
WRONG_GPS_NORTH = 20.0  # m the fix is placed north of the truth
_M_PER_DEG_LAT = 111320.0  # near enough for a constant offset
BARO_SCALE_HEIGHT = 8434.0  # m, the isothermal atmosphere's: the pressure of WRONG_BARO_ALT more height
BATTERY_THRESHOLDS = {1: "BAT_LOW_THR", 2: "BAT_CRIT_THR", 3: "BAT_EMERGEN_THR"}  # SYS_FAIL_BAT_LVL
BATTERY_MARGIN = 0.01  # wrong: the remaining charge reported this far below the chosen threshold (PX4's)
SLOW_DIVISOR = 10  # slow: one update in ten gets through
DELAY = 0.5  # s (plant clock): delayed values are this old, stamped now
INTERMITTENT_SPAN = (0.1, 1.0)  # s: intermittent data come and go for random spans this long


@dataclass(frozen=True)
class InjectResult:
    result: str  # "accepted", "denied" or "unsupported"
    text: str


class _SensorFailure:
    """The state one failed sensor keeps: stuck's frozen values, slow's count, delayed's queue,
    intermittent's on/off schedule."""

    __slots__ = ("type", "frozen", "count", "queue", "dropping", "toggle_at")

    def __init__(self, ftype: int, last):
        self.type = ftype
        self.frozen = last  # stuck: the values it repeats (the last good ones, or the next)
        self.count = 0
        self.queue: deque = deque()
        self.dropping = False
        self.toggle_at = -math.inf


class FailureInjector:
    """The active failures of one vehicle and how they change what the sensors deliver and
    what the motors and the servo do."""

    def __init__(self, seed: int = 0):
        self.failures: dict[int, int] = {}  # sensor unit -> type, only sensors that are failed
        self.motors: dict[int, int] = {}  # motor index 0..2 -> type (off or stuck)
        self.servo: int | None = None  # the servo's failure type, None while it works
        self._sensor: dict[int, _SensorFailure] = {}
        self._last: dict[int, tuple] = {}  # sensor unit -> its last good values (what "stuck" freezes)
        self._held_motor: dict[int, float] = {}  # stuck motor -> the speed it holds (rpm)
        self._held_servo: float | None = None
        self.battery_failure: int | None = None  # off or wrong, None while the pack reports truly
        self._rng = random.Random(seed)

    @property
    def active(self) -> bool:
        """A sensor is failed (the flight stack passes samples through only then)."""
        return bool(self.failures)

    @property
    def actuators_failed(self) -> bool:
        return bool(self.motors) or self.servo is not None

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
        n = INSTANCES.get(u, 1)
        if not 0 <= i <= n:
            return InjectResult(
                "denied",
                f"Failure injection: no {UNIT_NAMES[u]} instance {i} "
                f"({'one of each' if n == 1 else f'1 to {n}, 0 = all'})",
            )
        name = f"{UNIT_NAMES[u]}{f' {i}' if u == UNIT_MOTOR and i else ''} {TYPE_NAMES[t]}"
        if u == UNIT_MOTOR:
            for k in range(n) if i == 0 else (i - 1,):
                self._set_motor(k, t)
        elif u == UNIT_SERVO:
            self.servo = None if t == TYPE_OK else t
            self._held_servo = None  # stuck: at the next command's angle
        elif u == UNIT_BATTERY:
            self.battery_failure = None if t == TYPE_OK else t
        elif t == TYPE_OK:
            self.failures.pop(u, None)
            self._sensor.pop(u, None)
        else:
            self.failures[u] = t
            self._sensor[u] = _SensorFailure(t, self._last.get(u))
        return InjectResult("accepted", f"Failure injection: {name}")

    def _set_motor(self, k: int, t: int) -> None:
        self._held_motor.pop(k, None)  # stuck: at the next command's speed
        if t == TYPE_OK:
            self.motors.pop(k, None)
        else:
            self.motors[k] = t

    # ================================================================ battery
    def battery(self, reading: tuple, params) -> tuple[float, float, float | None, float | None] | None:
        """The plant's battery reading (voltage, current, remaining, consumed) as the autopilot gets
        it, PX4's way: ``off`` suppresses the report (the pack reads disconnected), ``wrong`` reports
        the warning level SYS_FAIL_BAT_LVL asks for (1 low, 2 critical, 3 emergency), the remaining
        charge just below that threshold, so that stage of the battery failsafe triggers."""
        if self.battery_failure == TYPE_OFF:
            return None
        threshold = BATTERY_THRESHOLDS.get(params.get_int("SYS_FAIL_BAT_LVL"), "BAT_CRIT_THR")
        voltage, current, _, consumed = reading
        return voltage, current, max(params[threshold] - BATTERY_MARGIN, 0.0), consumed

    # ================================================================ sensors
    def sensor_fields(self, m) -> int:
        """The ``fields_updated`` of a HIL_SENSOR after the failures: the bits of sensors that
        deliver nothing now cleared, the values of the others changed on ``m`` as their failure
        says."""
        f = m.fields_updated
        t = m.time_usec * 1e-6
        for u, bit in _FIELDS.items():
            s = self._sensor.get(u)
            if s is None:
                if f & bit:
                    self._last[u] = tuple(getattr(m, a) for a in ATTRS[u])
                continue
            if s.type == TYPE_STUCK:  # a stuck sensor still "updates", with the frozen values
                _stick(s, u, m)
                continue
            if f & bit and not self._deliver(s, u, t, m):
                f &= ~bit
        return f

    def gps(self, m):
        """The HIL_GPS the autopilot gets instead of ``m``: ``m`` itself (changed as the GPS's
        failure says, its time kept), or None when the GPS delivers nothing now."""
        s = self._sensor.get(UNIT_GPS)
        if s is None:
            self._last[UNIT_GPS] = tuple(getattr(m, a) for a in ATTRS[UNIT_GPS])
            return m
        if s.type == TYPE_STUCK:
            _stick(s, UNIT_GPS, m)
            return m
        return m if self._deliver(s, UNIT_GPS, m.time_usec * 1e-6, m) else None

    def _deliver(self, s: _SensorFailure, u: int, t: float, m) -> bool:
        """One update of a failed sensor (off, garbage, wrong, slow, delayed, intermittent):
        False when it delivers nothing, else True with ``m``'s values changed."""
        ft = s.type
        if ft == TYPE_OFF:
            return False
        if ft == TYPE_GARBAGE:
            rng = self._rng
            ints = u == UNIT_GPS
            # (ints: UNIT_GPS's ranges are ints)
            _set(m, u, tuple(rng.randint(lo, hi) if ints else rng.uniform(lo, hi) for lo, hi in GARBAGE_RANGE[u]))  # type: ignore[arg-type]
            return True
        if ft == TYPE_WRONG:
            _wrong(m, u)
            return True
        if ft == TYPE_SLOW:
            s.count += 1
            return s.count % SLOW_DIVISOR == 1  # the first update, then one in ten
        if ft == TYPE_DELAYED:
            q = s.queue
            q.append((t, tuple(getattr(m, a) for a in ATTRS[u])))
            while len(q) > 1 and q[1][0] <= t - DELAY + 1e-9:
                q.popleft()  # q[0]: the newest update at least DELAY old
            if q[0][0] > t - DELAY + 1e-9:
                return False  # nothing that old yet
            _set(m, u, q[0][1])
            return True
        # intermittent: on and off for random spans
        if t >= s.toggle_at:  # the first update starts a drop-out
            s.dropping = not s.dropping
            s.toggle_at = t + self._rng.uniform(*INTERMITTENT_SPAN)
        return not s.dropping

    # ============================================================== actuators
    def actuators(self, out):
        """The actuator outputs the plant gets instead of ``out`` (an ActuatorOutputs, armed):
        an off motor stopped, a stuck motor at the speed it was commanded when it failed (the first
        command after the injection, one sample later), the servo off at its centre (0 rad, its
        failsafe position once the signal stops), a stuck servo at the angle it had."""
        if not self.motors and self.servo is None:
            return out
        speeds = list(out.rotor_speeds)
        for k, t in self.motors.items():
            speeds[k] = 0.0 if t == TYPE_OFF else self._held_motor.setdefault(k, speeds[k])
        angle = out.servo_angle
        if self.servo == TYPE_OFF:
            angle = 0.0
        elif self.servo == TYPE_STUCK:
            if self._held_servo is None:
                self._held_servo = angle
            angle = self._held_servo
        return out._replace(rotor_speeds=(speeds[0], speeds[1], speeds[2]), servo_angle=angle)


def _set(m, u: int, values) -> None:
    for a, v in zip(ATTRS[u], values):
        setattr(m, a, v)


def _stick(s: _SensorFailure, u: int, m) -> None:
    """A stuck sensor's values on ``m``: the ones it froze at (its last good ones, or the first
    it delivered after it stuck)."""
    if s.frozen is None:
        s.frozen = tuple(getattr(m, a) for a in ATTRS[u])
    else:
        _set(m, u, s.frozen)


def _wrong(m, u: int) -> None:
    if u == UNIT_GYRO:
        m.xgyro += WRONG_GYRO
    elif u == UNIT_ACCEL:
        m.xacc += WRONG_ACCEL
    elif u == UNIT_MAG:
        m.ymag += WRONG_MAG
    elif u == UNIT_BARO:
        m.pressure_alt += WRONG_BARO_ALT
        m.abs_pressure *= math.exp(-WRONG_BARO_ALT / BARO_SCALE_HEIGHT)
    else:
        m.lat += round(WRONG_GPS_NORTH / _M_PER_DEG_LAT * 1e7)
