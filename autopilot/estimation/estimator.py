"""State estimation behind one interface (pure: time and data come in as arguments).

:class:`GroundTruthEstimator` passes the simulator's ground truth
(HIL_STATE_QUATERNION) through, as PX4 SITL can; the EKF (``autopilot/estimation/ekf.py``)
implements the same interface from HIL_SENSOR and HIL_GPS.

The local NED origin is the first valid position (PX4's EKF origin); the
estimate carries it so the shell can convert to and from geodetic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

from trisitl_foundation.geodesy import geodetic_to_ned
from trisitl_foundation.rotations import Mat3, Vec3, quat_to_rot

if TYPE_CHECKING:
    import numpy as np


class Estimate:
    """One estimate of the vehicle's state (read-only by convention).

    ``lat``/``lon``/``alt`` are given, or worked out from ``position`` with
    ``to_geodetic`` the first time they are read: the controller never needs
    them, only telemetry and global commands do, so an estimator made 250
    times a second need not convert every one."""

    __slots__ = (
        "time",
        "position",
        "velocity",
        "R",
        "quaternion",
        "angular_velocity",
        "horizontal_valid",
        "_geo",
        "_to_geodetic",
    )

    def __init__(
        self,
        time: float,
        position: Vec3,
        velocity: Vec3,
        R: Mat3,
        quaternion,
        angular_velocity: Vec3,
        lat: float | None = None,
        lon: float | None = None,
        alt: float | None = None,
        horizontal_valid: bool = True,
        to_geodetic=None,
    ):
        self.time = time  # s, plant clock
        self.position = position  # m, local NED from the origin
        self.velocity = velocity  # m/s, NED
        self.R = R  # body FRD -> NED
        self.quaternion = quaternion
        self.angular_velocity = angular_velocity  # rad/s, body
        self.horizontal_valid = horizontal_valid  # False: dead reckoning past its timeout (no GPS)
        if lat is None and to_geodetic is None:
            raise ValueError("an Estimate needs lat, lon, alt or a to_geodetic function")
        # (lat, lon, alt) come together: given lat, lon and alt are too
        self._geo: tuple[float, float, float] | None = None if lat is None else (lat, lon, alt)  # type: ignore[assignment]
        self._to_geodetic = to_geodetic

    @property
    def geodetic(self) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m AMSL)."""
        if self._geo is None:
            self._geo = tuple(self._to_geodetic(*self.position))
        return self._geo

    lat = property(lambda self: self.geodetic[0])
    lon = property(lambda self: self.geodetic[1])
    alt = property(lambda self: self.geodetic[2])


class EstimatorHealth(NamedTuple):
    """What the estimator can be trusted for now (a NamedTuple: telemetry and the flight log ask for one
    several times a second, and a frozen dataclass's __init__ costs four times as much)."""

    attitude: bool
    velocity: bool
    position: bool  # local position
    global_position: bool
    gyro: bool
    accel: bool
    mag: bool
    baro: bool
    gps: bool


class Estimator:
    """Interface. Feed it what arrives; ask it for the estimate."""

    origin: tuple[float, float, float] | None = None  # lat, lon, alt of local NED (0, 0, 0)

    @property
    def test_ratio(self) -> dict[str, float]:
        """Innovation test ratios by aiding source (1 = at the gate), when it has any."""
        return {}

    @property
    def innovation(self) -> dict:
        """The last innovation by aiding source (a float or a 3-vector), when it has any."""
        return {}

    def update_imu(self, t: float, accel: Vec3, gyro: Vec3) -> None: ...
    def update_mag(self, t: float, mag: Vec3) -> None: ...
    def update_baro(self, t: float, pressure_hpa: float, altitude: float) -> None: ...
    def update_gps(
        self,
        t: float,
        lat: float,
        lon: float,
        alt: float,
        vel_ned: Vec3,
        fix_type: int,
        eph: float | None = None,
        epv: float | None = None,
    ) -> None: ...
    def update_ground_truth(
        self, t: float, q, omega: Vec3, lat: float, lon: float, alt: float, vel_ned: Vec3
    ) -> None: ...
    def baro_reset(self) -> None:
        """The barometer's calibration changed: start its offset again from the next reading (EKF2 resets
        its baro bias on a new calibration_count); nothing for an estimator without one."""

    def flush(self) -> None:
        """Finish deferred work now (the EKF's covariance prediction); the shell calls it once the
        step's answer is out."""

    def estimate(self, t: float) -> Estimate | None:
        raise NotImplementedError

    def health(self, t: float) -> EstimatorHealth:
        raise NotImplementedError

    def std(self) -> Sequence[float] | np.ndarray | None:
        """1-sigma of the position estimate (north, east, down, m) and more, or None when it
        keeps no covariance."""
        return None

    def reset(self) -> None:
        """Forget everything, keep the configuration (a restarted simulator: a new vehicle state).
        In place: the shell's parts hold on to this object."""
        raise NotImplementedError

    live_params: tuple[str, ...] = ()  # the parameters it takes in flight (apply_params)

    def apply_params(self, params) -> None:
        """Take the values of :attr:`live_params` (the flight stack calls it when one of them changes).
        An estimator without parameters has nothing to do."""


class GroundTruthEstimator(Estimator):
    """The simulator's truth, made stale after ``timeout`` s without an update."""

    def __init__(self, timeout: float = 0.5):
        self.timeout = timeout
        self.reset()

    def reset(self) -> None:
        self.origin = None
        self._est: Estimate | None = None
        self._t_sensor = {"imu": -math.inf, "mag": -math.inf, "baro": -math.inf, "gps": -math.inf}

    def update_imu(self, t, accel, gyro):
        # a NaN or inf anywhere makes the sum non-finite: one check instead of six
        if math.isfinite(accel[0] + accel[1] + accel[2] + gyro[0] + gyro[1] + gyro[2]):
            self._t_sensor["imu"] = t

    def update_mag(self, t, mag):
        if math.isfinite(mag[0] + mag[1] + mag[2]):
            self._t_sensor["mag"] = t

    def update_baro(self, t, pressure_hpa, altitude):
        if math.isfinite(pressure_hpa) and pressure_hpa > 0.0:
            self._t_sensor["baro"] = t

    def update_gps(self, t, lat, lon, alt, vel_ned, fix_type, eph=None, epv=None):
        if fix_type >= 3 and all(math.isfinite(v) for v in (lat, lon, alt)):
            self._t_sensor["gps"] = t

    def update_ground_truth(self, t, q, omega, lat, lon, alt, vel_ned):
        total = q[0] + q[1] + q[2] + q[3] + omega[0] + omega[1] + omega[2] + lat + lon + alt
        if not math.isfinite(total + vel_ned[0] + vel_ned[1] + vel_ned[2]):
            return  # a non-finite sample is dropped, the previous estimate stands (and ages)
        qw, qx, qy, qz = q
        n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        if not (0.5 < n < 1.5):
            return
        q = (qw / n, qx / n, qy / n, qz / n)
        if self.origin is None:
            self.origin = (lat, lon, alt)
        pos = geodetic_to_ned(self.origin, lat, lon, alt)
        self._est = Estimate(t, pos, tuple(vel_ned), quat_to_rot(q), q, tuple(omega), lat, lon, alt)

    def estimate(self, t):
        e = self._est
        if e is None or t - e.time > self.timeout:
            return None
        return e

    def health(self, t):
        fresh = self.estimate(t) is not None
        ok = {k: t - v <= self.timeout for k, v in self._t_sensor.items()}
        return EstimatorHealth(
            fresh,
            fresh,
            fresh,
            fresh and self.origin is not None,
            ok["imu"],
            ok["imu"],
            ok["mag"],
            ok["baro"],
            ok["gps"],
        )
