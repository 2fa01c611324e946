"""An error-state extended Kalman filter: attitude, velocity, position, gyro and
accelerometer biases from HIL_SENSOR and HIL_GPS (pure: data and time in).

Split as PX4's EKF2 splits its filter:

- ``ekf_core.py``: the nominal state (p, v, q, b_g, b_a and the height offset
  b_baro) and its 16-state error covariance; alignment; the prediction
  (strapdown at every IMU sample, ``P <- F P F^T + Q`` once per filter period,
  EKF2_PREDICT_US); the fusion every aiding source goes through (chi-square
  gate at 99.99 %, Joseph's form, P symmetrised, the error state injected).
- the aiding sources, each its own state and fusing into the core:
  ``gps_fusion.py`` (position and velocity, delayed by ``gps_delay``; a reset
  to GPS after ``reset_after`` s of rejections), ``baro_fusion.py`` (height,
  averaged at 25 Hz), ``mag_fusion.py`` (the field vector, ``h = R^T m``,
  averaged at 25 Hz), and ``height_reference.py`` (EKF2_HGT_REF: whose height
  the filter's follows, and whose offset b_baro is).
- this module: :class:`Ekf`, the :class:`Estimator` the flight stack talks to.
  Non-finite or out-of-range IMU samples never reach the filter (each aiding
  source checks its own). Health: attitude once aligned; horizontal position
  while GPS was fused within ``no_aid_timeout`` (dead reckoning in between).
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.estimation.baro_fusion import BaroHeightControl
from autopilot.estimation.ekf_config import EkfConfig
from autopilot.estimation.ekf_core import EkfCore
from autopilot.estimation.estimator import Estimate, Estimator, EstimatorHealth
from autopilot.estimation.gps_fusion import GpsControl
from autopilot.estimation.height_reference import HGT_REF_BARO, HGT_REF_GPS, HeightReference
from autopilot.estimation.mag_fusion import MagControl
from autopilot.estimation.params import NOISE

__all__ = ["HGT_REF_BARO", "HGT_REF_GPS", "Ekf", "EkfConfig", "ekf_from_params"]


def ekf_from_params(params) -> "Ekf":
    """The EKF as the parameters configure it (:meth:`EkfConfig.from_params`)."""
    return Ekf(EkfConfig().from_params(params))


def _floats(name: str, doc: str) -> property:
    """One of the core's 3-vectors (lists of floats: the hot loop is scalar), read and written as an array."""
    return property(
        lambda self: np.array(getattr(self.core, name)),
        lambda self, x: setattr(self.core, name, [float(c) for c in x]),
        doc=doc,
    )


# the configuration's fields a parameter change sets in flight (the rest are read at the start only)
LIVE_FIELDS = (
    "gps_pos_noise_h",
    "gps_pos_noise_v",
    "gps_vel_noise",
    "gps_delay",
    "baro_noise",
    "mag_noise",
    "gyro_noise",
    "accel_noise",
    "gyro_bias_rw",
    "accel_bias_rw",
)


class Ekf(Estimator):
    """The filter: its core and its aiding sources, behind the :class:`Estimator` interface."""

    def __init__(self, config: EkfConfig | None = None):
        self.cfg = config or EkfConfig()
        self.reset()

    live_params = tuple(d.name for d in NOISE)

    def apply_params(self, params) -> None:
        """A noise parameter changed: the configuration's noise takes the
        parameters' values in place, the state and covariance kept. The height reference and the prediction
        period take effect at the next start (their declarations say so)."""
        new = self.cfg.from_params(params)
        for name in LIVE_FIELDS:
            setattr(self.cfg, name, getattr(new, name))
        self.core.configured()

    def reset(self) -> None:
        self.core = core = EkfCore(self.cfg)
        self.height = HeightReference(core, self.cfg.height_reference)
        self.gps = GpsControl(core, self.height)
        self.baro = BaroHeightControl(core, self.height)
        self.mag = MagControl(core)
        self._aid = (self.gps.pos, self.gps.vel, self.baro.aid, self.mag.aid)
        self.t_imu_sample = -math.inf  # the last valid IMU sample
        self.imu_rejected = 0  # IMU samples out of range or not finite

    # ----------------------------------------------------------------- state
    p = _floats("pos", "Position, m, local NED.")
    v = _floats("vel", "Velocity, m/s, NED.")
    bg = _floats("gyro_bias", "Gyro bias, rad/s.")
    ba = _floats("accel_bias", "Accelerometer bias, m/s^2.")

    @property
    def P(self) -> np.ndarray:
        """The error-state covariance, with any prediction still pending made first."""
        return self.core.P

    @P.setter
    def P(self, value: np.ndarray) -> None:
        self.core.P = value

    @property
    def q(self):
        """Attitude, body FRD to NED (w, x, y, z)."""
        return self.core.q

    @property
    def b_baro(self) -> float:
        """m, down: the offset of the height sensor that is not the reference (``height_reference.py``)."""
        return self.core.b_baro

    @property
    def aligned(self) -> bool:
        return self.core.aligned

    @property
    def field(self):
        """The Earth's field at the origin, NED, gauss (None before the origin)."""
        return self.core.field

    @property
    def origin(self):
        return self.core.origin

    # ---------------------------------------------------- aid-source status
    @property
    def test_ratio(self) -> dict[str, float]:
        """Innovation test ratios by aiding source (1 = at the gate)."""
        return {a.name: a.test_ratio for a in self._aid}

    @property
    def innovation(self) -> dict:
        """The last innovation by aiding source, of those tested so far (the flight log's estimator_innovations)."""
        return {a.name: a.innovation for a in self._aid if a.innovation is not None}

    @property
    def fused(self) -> dict[str, int]:
        return {a.name: a.fused for a in self._aid}

    @property
    def rejected(self) -> dict[str, int]:
        """Updates rejected at the gate by aiding source, and IMU samples rejected (``imu``)."""
        out = {a.name: a.rejected for a in self._aid}
        out["imu"] = self.imu_rejected
        return out

    @property
    def resets(self) -> int:
        """Position and velocity resets to GPS."""
        return self.gps.resets

    # ---------------------------------------------------------------- inputs
    def initialize(self, t: float, q, velocity, lat: float, lon: float, alt: float) -> None:
        """Start aligned at a known state (a simulation study's "initialised from truth"),
        the local origin at (lat, lon, alt)."""
        self.core.initialize(t, q, velocity, lat, lon, alt)

    def update_imu(self, t, accel, gyro):
        a0, a1, a2 = accel
        g0, g1, g2 = gyro
        # (finite, so max(abs(...)) > limit is "one outside [-limit, limit]", without six calls)
        if (
            not math.isfinite(a0 + a1 + a2 + g0 + g1 + g2)
            or not (-240.0 <= a0 <= 240.0 and -240.0 <= a1 <= 240.0 and -240.0 <= a2 <= 240.0)
            or not (-35.0 <= g0 <= 35.0 and -35.0 <= g1 <= 35.0 and -35.0 <= g2 <= 35.0)
        ):
            self.imu_rejected += 1  # beyond any real IMU's range (BMI088: 24 g, 2000 deg/s): a bad sample, skip it
            return
        self.t_imu_sample = t
        core = self.core
        if core.aligned:
            core.predict(t, accel, gyro)
        else:
            core.level(t, accel)

    def flush(self) -> None:
        """Make the pending covariance prediction once it spans the filter period (``predict_period``).
        The autopilot calls it after it has answered the HIL_SENSOR, so the 16x16 product is off the
        lockstep's critical path; reading ``P`` or any update makes it anyway, over the samples so far."""
        core = self.core
        pend = core.pending
        if pend is not None and pend[8] >= pend[9]:
            core.propagate()

    def update_gps(self, t, lat, lon, alt, vel_ned, fix_type, eph=None, epv=None):
        self.gps.update(t, lat, lon, alt, vel_ned, fix_type, eph, epv)

    def update_baro(self, t, pressure_hpa, altitude):
        self.baro.update(t, pressure_hpa, altitude)

    def baro_reset(self) -> None:
        """The baro's calibration changed: its zero is taken again at the next reading (``baro_fusion.py``)."""
        self.baro.reset()

    def update_mag(self, t, mag):
        self.mag.update(t, mag)

    def update_ground_truth(self, *args) -> None:
        pass  # the EKF does not look at the simulator's truth

    # --------------------------------------------------------------- outputs
    def position_valid(self, t: float) -> bool:
        core = self.core
        return core.aligned and t - core.t_pos_aided <= self.cfg.no_aid_timeout

    def estimate(self, t):
        core = self.core
        if not core.aligned or core.origin is None or core.t_pos_aided == -math.inf:
            return None
        if t - self.t_imu_sample > 0.5:
            return None
        return Estimate(
            t,
            tuple(core.pos),
            tuple(core.vel),
            core.rot(),
            core.q,
            core.omega,
            horizontal_valid=self.position_valid(t),
            to_geodetic=core.frame.to_geodetic,  # type: ignore[union-attr]  # (an origin: a frame)
        )

    def health(self, t):
        imu = t - self.t_imu_sample <= 0.5
        pos = self.position_valid(t)
        aligned = self.core.aligned
        return EstimatorHealth(
            aligned,
            aligned and pos,
            pos,
            pos and self.core.origin is not None,
            imu,
            imu,
            t - self.mag.t_sample <= 0.5,
            t - self.baro.t_sample <= 0.5,
            t - self.gps.t_sample <= 1.0,
        )

    def std(self) -> np.ndarray:
        """1-sigma of the error state (m, m/s, rad, rad/s, m/s^2, m)."""
        return np.sqrt(np.clip(np.diag(self.P), 0.0, None))
