"""Sensor models of the plant (pure): IMU, magnetometer, barometer, GPS.

Two layers, one instance per vehicle, no global state:

- the ideal sensors (:meth:`SensorModel.imu`, ``mag``, ``baro``, ``gps``):
  the truth in the units of the MAVLink HIL messages;
- :meth:`SensorModel.read`: what the plant sends for one sensor step, the
  ideal readings plus the error models of a :class:`NoiseConfig` (white
  noise, bias random walks, a turn-on bias, a Gauss-Markov GPS position
  error, GPS latency). ``PlantCore.readings()`` (the plant process) and an
  in-process harness both call it, so both see the same samples.

The noise is drawn from ``random.Random`` streams seeded from ``seed``
(per-step noise, turn-on biases, GPS), scalar draws only, no numpy: the same
seed and the same truth give the same samples, bit for bit. The ``off`` preset is the ideal
sensors exactly. Every method takes the plant's
:class:`~sitl_plant.dynamics.PlantOutputs`; the geodetic position is
computed once per step (:meth:`SensorModel.geodetic`) and passed to the
sensors that need it. Numbers and sources: ``docs/sensors.md``.
"""

from __future__ import annotations

import dataclasses
import math
import random
import tomllib
from dataclasses import dataclass, field
from typing import Any, NamedTuple, cast

from trisitl_foundation.geodesy import LocalFrame, local_frame
from trisitl_foundation.hil import DEFAULT_HOME
from trisitl_foundation.rotations import Vec3

from sitl_plant.dynamics import PlantOutputs

# The Earth's field at the home, NED, gauss: WMM2025 at epoch 2026.0 (trisitl_foundation/earth.py, the one world
# model both sides use; 48364 nT, declination 3.55 deg, inclination 63.52 deg at PX4's Zurich home).
from trisitl_foundation.earth import MAG_FIELD_ZURICH_NED, magnetic_field_ned  # noqa: E402,F401

# The standard atmosphere of the barometer model: trisitl_foundation/atmosphere.py (the autopilot's too)
from trisitl_foundation.atmosphere import isa_altitude, isa_pressure, isa_temperature  # noqa: E402,F401


# ------------------------------------------------------------ noise numbers
# Data sheet values the `default` preset is built from (docs/sensors.md has
# the documents, the conversions and what is assumed rather than specified).
# Bosch says its "typical" values are 1 sigma (min/max are 3 sigma).
_DEG = math.pi / 180.0
_G = 9.80665  # m/s^2 per g
BIAS_WALK_HORIZON_S = 100.0  # a bias random walk spreads by the bias instability in this time (1 sigma)
CEP_TO_SIGMA = 1.0 / math.sqrt(2.0 * math.log(2.0))  # circular normal: CEP (50 %) = 1.1774 sigma per axis
GPS_VERTICAL_FACTOR = 1.6  # vertical / horizontal error (VDOP/HDOP in open sky; u-blox gives no vertical figure)

# Bosch BMI088 IMU
BMI088_GYRO_NOISE_DENSITY = 0.014 * _DEG  # 0.014 deg/s/sqrt(Hz) = 2.443e-4 rad/s/sqrt(Hz)
BMI088_GYRO_BIAS_INSTABILITY = 2.0 * _DEG / 3600.0  # 2 deg/h = 9.696e-6 rad/s
BMI088_GYRO_ZERO_RATE_OFFSET = 1.0 * _DEG  # +-1 deg/s typical = 0.01745 rad/s
BMI088_ACCEL_NOISE_DENSITY = 175e-6 * _G  # 175 ug/sqrt(Hz) = 1.716e-3 m/s^2/sqrt(Hz)
ACCEL_BIAS_INSTABILITY = 0.04e-3 * _G  # 0.04 mg = 3.92e-4 m/s^2: ASSUMED, the BMI088 data sheet gives none
BMI088_ACCEL_ZERO_G_OFFSET = 20e-3 * _G  # +-20 mg typical = 0.196 m/s^2
# PNI RM3100 magnetometer at cycle count 200 (PX4's setting): 15 nT noise
RM3100_NOISE_GAUSS = 15e-9 / 1e-4  # 1.5e-4 gauss
# TE MS5611 barometer at OSR 1024 (PX4's setting): RMS resolution 0.027 mbar
MS5611_NOISE_PA = 0.027 * 100.0  # 2.7 Pa (about 0.24 m at 488 m)
BARO_BIAS_RANDOM_WALK = 0.2  # Pa/sqrt(s): ASSUMED (the data sheet gives only +-1 mbar/year): 0.4 m in 10 min
# u-blox ZED-F9P GNSS in RTK fixed mode (the `default`): 0.01 m + 1 ppm CEP horizontal, 0.01 m + 1 ppm R50
# vertical (the 1 ppm is 1 mm per km from the base: nothing at a test field), velocity 0.05 m/s (50 %)
F9P_RTK_CEP_M = 0.01
F9P_RTK_R50_V_M = 0.01
R50_TO_SIGMA = 1.0 / 0.6745  # normal: half the samples within 0.6745 sigma
F9P_VEL_50_MS = 0.05
# u-blox NEO-M9N GNSS (the `m9n` preset, no corrections): 1.5 m CEP horizontal (= 1.274 m per axis),
# velocity 0.05 m/s (50 %)
M9N_VEL_50_MS = 0.05
GPS_MARKOV_TAU_S = 100.0  # ASSUMED correlation time of the wandering error (minutes-scale in practice)
GPS_LATENCY_S = 0.12  # fix-to-message latency of a u-blox at 10 Hz (PX4's EKF2_GPS_DELAY default is 0.11 s)


class NoiseConfigError(ValueError):
    """A sensor noise file (or configuration) that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class NoiseConfig:
    """All the numbers of the sensor error models, SI units, per axis, 1 sigma.

    Densities are per sqrt(Hz); the per-sample sigma at the sensor rate f is
    ``density * sqrt(f)`` for white noise and ``random_walk * sqrt(1/f)`` for
    a random-walk step. The TOML file of ``--sensor-noise FILE`` names them
    ``[section] key``: the field ``gyro_noise_density`` is ``[gyro] noise_density``.
    """

    gyro_noise_density: float = 0.0  # rad/s/sqrt(Hz), white noise
    gyro_bias_random_walk: float = 0.0  # rad/s^2/sqrt(Hz) (rad/s per sqrt(s)), in-run bias
    gyro_turn_on_bias: float = 0.0  # rad/s, drawn once per run
    accel_noise_density: float = 0.0  # m/s^2/sqrt(Hz)
    accel_bias_random_walk: float = 0.0  # m/s^3/sqrt(Hz)
    accel_turn_on_bias: float = 0.0  # m/s^2
    mag_noise: float = 0.0  # gauss, white noise per sample
    mag_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # gauss, body FRD, constant (hard-iron residual)
    baro_noise: float = 0.0  # Pa, white noise per sample
    baro_bias_random_walk: float = 0.0  # Pa/sqrt(s)
    baro_offset: float = 0.0  # Pa, constant: where the bias walk starts (a sensor off its calibration)
    gps_pos_markov_h: float = 0.0  # m, first-order Gauss-Markov position error, each horizontal axis
    gps_pos_markov_v: float = 0.0  # m, vertical
    gps_markov_tau: float = GPS_MARKOV_TAU_S  # s, its correlation time
    gps_pos_white_h: float = 0.0  # m, white position noise per fix, each horizontal axis
    gps_pos_white_v: float = 0.0  # m
    gps_vel_h: float = 0.0  # m/s, white velocity noise per fix, each horizontal axis
    gps_vel_v: float = 0.0  # m/s
    gps_latency: float = 0.0  # s: the HIL_GPS sent at t carries the fix of t - latency (rounded to sensor steps)
    gps_fix_type: int = 3  # HIL_GPS fix_type (GPS_FIX_TYPE): 3 3D, 4 DGPS, 5 RTK float, 6 RTK fixed
    name: str = field(default="custom", compare=False)

    def __post_init__(self):
        for f in _NUMBER_FIELDS:
            v = getattr(self, f)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not math.isfinite(v)
                or (v < 0.0 and f != "baro_offset")
            ):  # an offset has either sign
                raise NoiseConfigError(f"noise {self.name}: {f} must be a finite number >= 0, got {v!r}")
        if not self.gps_markov_tau > 0.0:
            raise NoiseConfigError(f"noise {self.name}: gps_markov_tau must be > 0, got {self.gps_markov_tau!r}")
        if isinstance(self.gps_fix_type, bool) or self.gps_fix_type not in GPS_FIX_TYPES:
            raise NoiseConfigError(
                f"noise {self.name}: gps_fix_type must be one of {GPS_FIX_TYPES}, got {self.gps_fix_type!r}"
            )
        off = tuple(self.mag_offset)
        if len(off) != 3 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in off):
            raise NoiseConfigError(f"noise {self.name}: mag_offset must be 3 finite numbers, got {self.mag_offset!r}")
        object.__setattr__(self, "mag_offset", tuple(float(v) for v in off))

    @property
    def is_off(self) -> bool:
        """No error at all: the ideal sensors."""
        return all(getattr(self, f) == 0.0 for f in _NUMBER_FIELDS if f != "gps_markov_tau") and not any(
            self.mag_offset
        )

    @property
    def gps_sigma_h(self) -> float:
        """Total horizontal position sigma per axis (m): what eph reports."""
        return math.hypot(self.gps_pos_markov_h, self.gps_pos_white_h)

    @property
    def gps_sigma_v(self) -> float:
        return math.hypot(self.gps_pos_markov_v, self.gps_pos_white_v)


_NUMBER_FIELDS = tuple(
    f.name for f in dataclasses.fields(NoiseConfig) if f.name not in ("name", "mag_offset", "gps_fix_type")
)
GPS_FIX_TYPES = (3, 4, 5, 6)  # what a receiver with a position reports: 3D, DGPS, RTK float, RTK fixed

OFF = NoiseConfig(name="off")
# `default`: a Pixhawk-class flight controller (BMI088, RM3100, MS5611) with an RTK GNSS (ZED-F9P, RTK fixed)
_F9P_H = F9P_RTK_CEP_M * CEP_TO_SIGMA  # 0.0085 m per axis
_F9P_V = F9P_RTK_R50_V_M * R50_TO_SIGMA  # 0.0148 m
DEFAULT = NoiseConfig(
    gyro_noise_density=BMI088_GYRO_NOISE_DENSITY,
    gyro_bias_random_walk=BMI088_GYRO_BIAS_INSTABILITY / math.sqrt(BIAS_WALK_HORIZON_S),
    gyro_turn_on_bias=BMI088_GYRO_ZERO_RATE_OFFSET,
    accel_noise_density=BMI088_ACCEL_NOISE_DENSITY,
    accel_bias_random_walk=ACCEL_BIAS_INSTABILITY / math.sqrt(BIAS_WALK_HORIZON_S),
    accel_turn_on_bias=BMI088_ACCEL_ZERO_G_OFFSET,
    mag_noise=RM3100_NOISE_GAUSS,
    baro_noise=MS5611_NOISE_PA,
    baro_bias_random_walk=BARO_BIAS_RANDOM_WALK,
    # 0.01 m CEP -> 0.0085 m per axis, split into a wandering 0.008 m and a white 0.003 m (sqrt of squares:
    # 0.0085 m); vertical 0.0148 m = 0.014 m wandering + 0.005 m white
    gps_pos_markov_h=0.008,
    gps_pos_markov_v=0.014,
    gps_markov_tau=GPS_MARKOV_TAU_S,
    gps_pos_white_h=0.003,
    gps_pos_white_v=0.005,
    gps_vel_h=F9P_VEL_50_MS * CEP_TO_SIGMA,
    gps_vel_v=F9P_VEL_50_MS * CEP_TO_SIGMA * GPS_VERTICAL_FACTOR,
    gps_latency=GPS_LATENCY_S,
    gps_fix_type=6,  # RTK fixed
    name="default",
)
# `m9n`: the same flight controller with a standard GNSS receiver (u-blox NEO-M9N, no corrections)
M9N = dataclasses.replace(
    DEFAULT,
    # 1.5 m CEP -> 1.274 m per axis, split into a wandering 1.25 m and a white 0.25 m (sqrt of squares: 1.275 m)
    gps_pos_markov_h=1.25,
    gps_pos_markov_v=1.25 * GPS_VERTICAL_FACTOR,
    gps_pos_white_h=0.25,
    gps_pos_white_v=0.25 * GPS_VERTICAL_FACTOR,
    gps_vel_h=M9N_VEL_50_MS * CEP_TO_SIGMA,
    gps_vel_v=M9N_VEL_50_MS * CEP_TO_SIGMA * GPS_VERTICAL_FACTOR,
    gps_fix_type=3,
    name="m9n",
)
PRESETS = {"off": OFF, "default": DEFAULT, "m9n": M9N}


_SECTIONS: dict[str, dict[str, str]] = {}  # TOML section -> key -> NoiseConfig field
for _f in dataclasses.fields(NoiseConfig):
    if _f.name != "name":
        _sec, _key = _f.name.split("_", 1)
        _SECTIONS.setdefault(_sec, {})[_key] = _f.name
_MAX_LATENCY_S = 5.0


def _number(value, where: str, minimum: float | None = 0.0, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise NoiseConfigError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise NoiseConfigError(f"{where}: must be finite, got {value!r}")
    if positive and not v > 0.0:
        raise NoiseConfigError(f"{where}: must be > 0, got {value!r}")
    if minimum is not None and v < minimum:
        raise NoiseConfigError(f"{where}: must be >= {minimum:g}, got {value!r}")
    return v


def noise_config_from_dict(data: dict, source: str = "<dict>") -> NoiseConfig:
    """A :class:`NoiseConfig` from parsed TOML: ``base`` (``default`` unless given) overridden key by key."""
    if not isinstance(data, dict):
        raise NoiseConfigError(f"sensor noise file {source}: expected a table, got {type(data).__name__}")
    base_name = data.get("base", "default")
    if base_name not in PRESETS:
        raise NoiseConfigError(
            f"sensor noise file {source}: key 'base': expected one of "
            f"{', '.join(repr(k) for k in PRESETS)}, got {base_name!r}"
        )
    values: dict[str, Any] = {}
    for sec, table in data.items():
        if sec == "base":
            continue
        if sec not in _SECTIONS:
            raise NoiseConfigError(
                f"sensor noise file {source}: unknown key {sec!r} (known: base, "
                f"{', '.join(f'[{s}]' for s in _SECTIONS)})"
            )
        if not isinstance(table, dict):
            raise NoiseConfigError(f"sensor noise file {source}: key {sec!r} must be a table [{sec}], got {table!r}")
        for key, value in table.items():
            name = _SECTIONS[sec].get(key)
            where = f"sensor noise file {source}: key '{sec}.{key}'"
            if name is None:
                raise NoiseConfigError(f"{where}: unknown key (known in [{sec}]: {', '.join(_SECTIONS[sec])})")
            if name == "mag_offset":
                if not isinstance(value, list) or len(value) != 3:
                    raise NoiseConfigError(f"{where}: expected 3 numbers [x, y, z] (gauss, body FRD), got {value!r}")
                values[name] = tuple(_number(v, where, minimum=None) for v in value)
            elif name == "gps_fix_type":
                if isinstance(value, bool) or value not in GPS_FIX_TYPES:
                    raise NoiseConfigError(
                        f"{where}: expected one of {', '.join(map(str, GPS_FIX_TYPES))} "
                        f"(3D, DGPS, RTK float, RTK fixed), got {value!r}"
                    )
                values[name] = int(value)
            elif name == "baro_offset":  # Pa, either sign
                values[name] = _number(value, where, minimum=None)
            elif name == "gps_markov_tau":
                values[name] = _number(value, where, positive=True)
            else:
                v = _number(value, where)
                if name == "gps_latency" and v > _MAX_LATENCY_S:
                    raise NoiseConfigError(
                        f"{where}: {v:g} s is more than {_MAX_LATENCY_S:g} s (seconds: 0.12 is 120 ms)"
                    )
                values[name] = v
    return dataclasses.replace(PRESETS[base_name], name=source, **values)


def load_noise_config(path) -> NoiseConfig:
    """Read a ``--sensor-noise`` TOML file; :class:`NoiseConfigError` naming the file and the key."""
    source = str(path)
    try:
        with open(source, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise NoiseConfigError(f"sensor noise file {source}: cannot read it: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise NoiseConfigError(f"sensor noise file {source}: not valid TOML: {exc}") from None
    return noise_config_from_dict(data, source)


def noise_config(spec) -> NoiseConfig:
    """``None`` or a preset name (``"off"``, ``"default"``, ``"m9n"``), a :class:`NoiseConfig`, or the path
    of a TOML file."""
    if spec is None:
        return OFF
    if isinstance(spec, NoiseConfig):
        return spec
    if isinstance(spec, str) and spec in PRESETS:
        return PRESETS[spec]
    return load_noise_config(spec)


# ------------------------------------------------------------------ readings
class GpsFix(NamedTuple):
    """A fix in HIL_GPS units."""

    lat: int  # deg * 1e7
    lon: int  # deg * 1e7
    alt: int  # mm, AMSL (see trisitl_foundation.geodesy on the geoid)
    vn: int  # cm/s
    ve: int
    vd: int
    vel: int  # ground speed, cm/s
    cog: int  # course over ground, cdeg 0..35999 (0 when not moving)
    eph: int  # cm
    epv: int  # cm
    fix_type: int
    satellites_visible: int


class Readings(NamedTuple):
    """One sensor step, in HIL units (what ``PlantCore.readings()`` sends)."""

    geo: tuple[float, float, float]  # TRUE (lat deg, lon deg, alt m): for the ground truth, not a sensor
    accel: tuple[float, float, float]  # m/s^2, body FRD, specific force
    gyro: tuple[float, float, float]  # rad/s, body FRD
    mag: tuple[float, float, float]  # gauss, body FRD
    baro: tuple[float, float, float]  # (abs pressure hPa, temperature degC, pressure altitude m)
    gps: GpsFix | None  # the fix sent at this step, None when no HIL_GPS is due


def _stream(seed: int, name: str) -> random.Random:
    """One independent, reproducible stream per sensor (string seeds hash with SHA-512, not ``hash()``)."""
    return random.Random(f"trisitl.sensors/{seed}/{name}")


class SensorModel:
    """All sensors of one vehicle; one instance per vehicle, no global state.

    ``rate`` and ``gps_rate`` are the plant's sensor and HIL_GPS rates (the
    step numbers given to :meth:`read` count sensor steps of ``1/rate``).
    """

    def __init__(
        self,
        home=DEFAULT_HOME,
        mag_field_ned=None,
        seed: int | None = 0,
        gps_eph_cm: int = 30,
        gps_epv_cm: int = 40,
        gps_satellites: int = 10,
        noise: NoiseConfig | str | None = None,
        rate: float = 250.0,
        gps_rate: float = 10.0,
    ):
        if not (rate > 0.0 and math.isfinite(rate)) or not (0.0 < gps_rate <= rate):
            raise ValueError(f"need 0 < gps rate <= rate, got rate {rate}, gps rate {gps_rate}")
        self.frame: LocalFrame = local_frame(tuple(float(v) for v in home))
        self.home = self.frame.home
        if mag_field_ned is None:  # the world model's field at the home
            mag_field_ned = magnetic_field_ned(*self.home)
        self.mag_field_ned = tuple(float(v) for v in mag_field_ned)
        self.seed = 0 if seed is None else int(seed)
        self.gps_eph_cm = int(gps_eph_cm)
        self.gps_epv_cm = int(gps_epv_cm)
        self.gps_satellites = int(gps_satellites)
        self.dt_us = round(1e6 / rate)
        if self.dt_us < 1:
            raise ValueError(f"rate {rate} Hz is above 1 MHz")
        self.gps_period_us = round(1e6 / gps_rate)
        self.noise = noise_config(noise)
        self.noisy = not self.noise.is_off  # stateful: read() must see every step once, in order
        self.last_step: int | None = None
        self._cache: Readings | None = None
        self.gps_latency_steps = 0
        if self.noisy:
            self._setup_noise()

    # ------------------------------------------------------------ ideal sensors
    def geodetic(self, out: PlantOutputs) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m) of the vehicle."""
        p = out.state.position
        return self.frame.to_geodetic(p[0], p[1], p[2])

    def imu(self, out: PlantOutputs) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(accel m/s^2, gyro rad/s), body FRD: specific force and body rates."""
        return out.specific_force, out.state.angular_velocity

    def mag(self, out: PlantOutputs) -> tuple[float, float, float]:
        """Earth field in body FRD, gauss: ``R^T B_ned``."""
        R = out.R
        bn, be, bd = self.mag_field_ned
        return (
            R[0][0] * bn + R[1][0] * be + R[2][0] * bd,
            R[0][1] * bn + R[1][1] * be + R[2][1] * bd,
            R[0][2] * bn + R[1][2] * be + R[2][2] * bd,
        )

    def baro(self, out: PlantOutputs, geo: tuple[float, float, float] | None = None) -> tuple[float, float, float]:
        """(abs pressure hPa, temperature degC, pressure altitude m) at the vehicle's altitude."""
        alt = (geo or self.geodetic(out))[2]
        return isa_pressure(alt) * 0.01, isa_temperature(alt) - 273.15, alt

    def gps(self, out: PlantOutputs, geo: tuple[float, float, float] | None = None) -> GpsFix:
        """A 3D fix; velocity is NED at home (the tangent plane's tilt is negligible over a flight)."""
        lat, lon, alt = geo or self.geodetic(out)
        vn, ve, vd = out.state.velocity
        return self._fix(lat, lon, alt, vn, ve, vd, self.gps_eph_cm, self.gps_epv_cm)

    def _fix(self, lat, lon, alt, vn, ve, vd, eph, epv) -> GpsFix:
        gs = math.hypot(vn, ve)
        cog = round(math.degrees(math.atan2(ve, vn)) * 100.0) % 36000 if gs > 0.0 else 0
        return GpsFix(
            clamp_int(lat * 1e7, -900000000, 900000000),
            clamp_int(lon * 1e7, -1800000000, 1800000000),
            clamp_int(alt * 1000.0, -(2**31), 2**31 - 1),
            clamp_int(vn * 100.0, -32767, 32767),
            clamp_int(ve * 100.0, -32767, 32767),
            clamp_int(vd * 100.0, -32767, 32767),
            clamp_int(gs * 100.0, 0, 65534),
            cog,
            eph,
            epv,
            self.noise.gps_fix_type,
            self.gps_satellites,
        )

    def gps_due(self, step: int) -> bool:
        """HIL_GPS at its own rate, as a pure function of the sensor step (deterministic)."""
        dt, P = self.dt_us, self.gps_period_us
        return step == 0 or (step * dt) // P != ((step - 1) * dt) // P

    # --------------------------------------------------------- sensor readings
    def read(self, out: PlantOutputs, step: int) -> Readings:
        """The readings of sensor step ``step`` (the plant's ``step_index``) for the truth ``out``.

        Ideal when the noise is off (a pure function then). With noise the
        model has state: call it for every step, in order; asking again for
        the step just read returns the same readings (a re-sent HIL_SENSOR
        carries the same numbers).
        """
        if not self.noisy:
            geo = self.geodetic(out)
            acc, gyro = self.imu(out)
            return Readings(
                geo, acc, gyro, self.mag(out), self.baro(out, geo), self.gps(out, geo) if self.gps_due(step) else None
            )
        last = self.last_step
        if step == last:
            return self._cache  # type: ignore[return-value]  # read at last_step: the reading cached then
        if last is not None and step != last + 1:
            raise ValueError(f"noisy sensors are read once per step, in order: step {step} after step {last}")
        return self._read_noisy(out, step, last is None)

    @property
    def gyro_bias(self) -> tuple[float, float, float]:
        """Gyro bias (rad/s, body) in the last reading: turn-on plus random walk (zeros when off)."""
        return cast(Vec3, tuple(self._gb)) if self.noisy else (0.0, 0.0, 0.0)

    @property
    def accel_bias(self) -> tuple[float, float, float]:
        """Accelerometer bias (m/s^2, body) in the last reading."""
        return cast(Vec3, tuple(self._ab)) if self.noisy else (0.0, 0.0, 0.0)

    @property
    def baro_bias(self) -> float:
        """Barometer bias (Pa) in the last reading."""
        return self._pb if self.noisy else 0.0

    @property
    def gps_error_ned(self) -> tuple[float, float, float]:
        """The Gauss-Markov part of the position error (m, NED) of the last fix sent (white part not included)."""
        return self._sent_error if self.noisy else (0.0, 0.0, 0.0)

    def _setup_noise(self) -> None:
        c = self.noise
        dt = self.dt_us * 1e-6
        rate_sqrt, dt_sqrt = math.sqrt(1.0 / dt), math.sqrt(dt)
        # three independent streams: the per-step noise of IMU, mag and baro (18 normals a step, whatever the
        # sigmas, so one sensor's numbers never shift another's), the turn-on biases, the GPS
        self._rnd = _stream(self.seed, "step").random
        turn_on, gps = _stream(self.seed, "turn-on"), _stream(self.seed, "gps")
        self._gps_g = gps.gauss
        # per-sample sigmas
        self._gw, self._gq = c.gyro_noise_density * rate_sqrt, c.gyro_bias_random_walk * dt_sqrt
        self._aw, self._aq = c.accel_noise_density * rate_sqrt, c.accel_bias_random_walk * dt_sqrt
        self._mw, self._moff = c.mag_noise, tuple(float(v) for v in c.mag_offset)
        self._pw, self._pq = c.baro_noise, c.baro_bias_random_walk * dt_sqrt
        # turn-on biases, drawn once (gyro x y z, then accel), then the walks start from them
        g = turn_on.gauss
        self._gb = [c.gyro_turn_on_bias * g() for _ in range(3)]
        self._ab = [c.accel_turn_on_bias * g() for _ in range(3)]
        self._pb = float(c.baro_offset)
        # GPS: first-order Gauss-Markov position error advanced once per fix, started stationary
        T = self.gps_period_us * 1e-6
        a = math.exp(-T / c.gps_markov_tau)
        self._gm_a = a
        self._gm_ch = c.gps_pos_markov_h * math.sqrt(1.0 - a * a)
        self._gm_cv = c.gps_pos_markov_v * math.sqrt(1.0 - a * a)
        g = gps.gauss
        self._en, self._ee, self._ed = c.gps_pos_markov_h * g(), c.gps_pos_markov_h * g(), c.gps_pos_markov_v * g()
        self.gps_latency_steps = round(c.gps_latency * 1e6 / self.dt_us)
        self._eph = min(65535, round(100.0 * c.gps_sigma_h)) if c.gps_sigma_h > 0.0 else self.gps_eph_cm
        self._epv = min(65535, round(100.0 * c.gps_sigma_v)) if c.gps_sigma_v > 0.0 else self.gps_epv_cm
        self._pending: dict[int, tuple[GpsFix, tuple]] = {}  # send step -> (fix, its Gauss-Markov error)
        self._sent_error = (0.0, 0.0, 0.0)

    def _noisy_fix(self, out: PlantOutputs) -> tuple[GpsFix, tuple[float, float, float]]:
        c, g = self.noise, self._gps_g
        a = self._gm_a
        self._en = en = a * self._en + self._gm_ch * g()
        self._ee = ee = a * self._ee + self._gm_ch * g()
        self._ed = ed = a * self._ed + self._gm_cv * g()
        st = out.state
        p, v = st.position, st.velocity
        wh, wv, vh, vv = c.gps_pos_white_h, c.gps_pos_white_v, c.gps_vel_h, c.gps_vel_v
        lat, lon, alt = self.frame.to_geodetic(p[0] + en + wh * g(), p[1] + ee + wh * g(), p[2] + ed + wv * g())
        return (
            self._fix(lat, lon, alt, v[0] + vh * g(), v[1] + vh * g(), v[2] + vv * g(), self._eph, self._epv),
            (en, ee, ed),
        )

    def _read_noisy(self, out: PlantOutputs, step: int, first: bool) -> Readings:
        st = out.state
        pos = st.position
        geo = self.frame.to_geodetic(pos[0], pos[1], pos[2])  # self.geodetic(out)
        z = _normals18(self._rnd)
        gb, ab = self._gb, self._ab
        if not first:  # the biases walk one step before each sample after the first
            q = self._gq
            gb[0] += q * z[0]
            gb[1] += q * z[1]
            gb[2] += q * z[2]
            q = self._aq
            ab[0] += q * z[3]
            ab[1] += q * z[4]
            ab[2] += q * z[5]
            self._pb += self._pq * z[16]
        # IMU: truth + bias + white noise
        w, s = self._gw, st.angular_velocity
        gyro = (s[0] + gb[0] + w * z[6], s[1] + gb[1] + w * z[7], s[2] + gb[2] + w * z[8])
        w, s = self._aw, out.specific_force
        acc = (s[0] + ab[0] + w * z[9], s[1] + ab[1] + w * z[10], s[2] + ab[2] + w * z[11])
        # magnetometer: field (self.mag(out), written out) + constant offset + white noise
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = out.R
        bn, be, bd = self.mag_field_ned
        o, w = self._moff, self._mw
        mag = (
            r00 * bn + r10 * be + r20 * bd + o[0] + w * z[12],
            r01 * bn + r11 * be + r21 * bd + o[1] + w * z[13],
            r02 * bn + r12 * be + r22 * bd + o[2] + w * z[14],
        )
        # barometer: ISA pressure + walking bias + white noise; the pressure altitude is that pressure's
        alt = geo[2]
        p = isa_pressure(alt) + self._pb + self._pw * z[15]
        if p < 1.0:  # far outside any flight: keep the logarithm defined
            p = 1.0
        baro = (p * 0.01, isa_temperature(alt) - 273.15, isa_altitude(p))
        # GPS: the fix made now is sent gps_latency_steps later
        L, due, pending = self.gps_latency_steps, self.gps_due, self._pending
        if first:  # before the first latency has passed, the receiver reports the first position it had
            for k in range(step, step + L):
                if due(k):
                    pending[k] = self._noisy_fix(out)
        dt, P = self.dt_us, self.gps_period_us  # due(k), written out for the two steps of every call
        k = step + L
        if k == 0 or (k * dt) // P != ((k - 1) * dt) // P:
            pending[k] = self._noisy_fix(out)
        fix = None
        if step == 0 or (step * dt) // P != ((step - 1) * dt) // P:
            fix, self._sent_error = pending.pop(step)
        r = Readings(geo, acc, gyro, mag, baro, fix)
        self.last_step, self._cache = step, r
        return r


_TWO_PI = 2.0 * math.pi


def _normals18(rnd) -> tuple:
    """18 independent standard normals from ``rnd = Random.random``: nine Box-Muller pairs.

    The algorithm of ``Random.gauss`` (which keeps the second of each pair
    for its next call), unrolled: 2.0 us for 18 instead of 5.3 us in calls.
    """
    t = _TWO_PI * rnd()
    r = _sqrt(-2.0 * _log(1.0 - rnd()))
    z0 = _cos(t) * r
    z1 = _sin(t) * r  # noqa: E702
    t = _TWO_PI * rnd()
    r = _sqrt(-2.0 * _log(1.0 - rnd()))
    z2 = _cos(t) * r
    z3 = _sin(t) * r  # noqa: E702
    t = _TWO_PI * rnd()
    r = _sqrt(-2.0 * _log(1.0 - rnd()))
    z4 = _cos(t) * r
    z5 = _sin(t) * r  # noqa: E702
    t = _TWO_PI * rnd()
    r = _sqrt(-2.0 * _log(1.0 - rnd()))
    z6 = _cos(t) * r
    z7 = _sin(t) * r  # noqa: E702
    t = _TWO_PI * rnd()
    r = _sqrt(-2.0 * _log(1.0 - rnd()))
    z8 = _cos(t) * r
    z9 = _sin(t) * r  # noqa: E702
    t = _TWO_PI * rnd()
    r = _sqrt(-2.0 * _log(1.0 - rnd()))
    z10 = _cos(t) * r
    z11 = _sin(t) * r  # noqa: E702
    t = _TWO_PI * rnd()
    r = _sqrt(-2.0 * _log(1.0 - rnd()))
    z12 = _cos(t) * r
    z13 = _sin(t) * r  # noqa: E702
    t = _TWO_PI * rnd()
    r = _sqrt(-2.0 * _log(1.0 - rnd()))
    z14 = _cos(t) * r
    z15 = _sin(t) * r  # noqa: E702
    t = _TWO_PI * rnd()
    r = _sqrt(-2.0 * _log(1.0 - rnd()))
    z16 = _cos(t) * r
    z17 = _sin(t) * r  # noqa: E702
    return (z0, z1, z2, z3, z4, z5, z6, z7, z8, z9, z10, z11, z12, z13, z14, z15, z16, z17)


_sqrt, _log, _cos, _sin = math.sqrt, math.log, math.cos, math.sin


def clamp_int(x: float, lo: int, hi: int) -> int:
    """Round into a MAVLink integer field; a non-finite value becomes 0 rather than crash the packer."""
    if x != x:
        return 0
    return lo if x <= lo else hi if x >= hi else round(x)
