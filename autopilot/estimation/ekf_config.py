"""The EKF's configuration: the noise it assumes, its periods and timeouts, the height reference
(``autopilot/estimation/ekf.py`` puts it together; each part reads its own fields)."""

from __future__ import annotations

from dataclasses import dataclass, replace

from trisitl_foundation.rotations import Vec3


@dataclass
class EkfConfig:
    """Noise the filter assumes (per sample sigmas come from densities and dt)."""

    # defaults: the plant's `default` sensors (docs/sensors.md): the IMU's densities inflated 1.2x and its
    # bias walks 3x for what the filter does not model (actuators changing inside a step, discretisation);
    # NEES on the plant's own sensor models (trisitl/bench/ekf_goals.py) is 0.7-0.9 per axis for those blocks
    gyro_noise: float = 2.9e-4  # rad/s/sqrt(Hz) (BMI088: 2.44e-4)
    accel_noise: float = 2.1e-3  # m/s^2/sqrt(Hz) (BMI088: 1.72e-3)
    gyro_bias_rw: float = 3.0e-6  # rad/s^2/sqrt(Hz) (the plant's BMI088 walk: 9.7e-7)
    accel_bias_rw: float = 1.0e-4  # m/s^3/sqrt(Hz) (the plant's: 3.9e-5)
    gyro_bias_init: float = 0.02  # rad/s, 1 sigma at start (BMI088 turn-on: 1 deg/s)
    accel_bias_init: float = 0.3  # m/s^2 (BMI088 turn-on: 20 mg)
    # GPS position noise floor: the fix's eph/epv take over when they report more. The default RTK
    # receiver reports 0.0085 / 0.0148 m, but its error wanders (correlated over ~100 s) and the filter
    # takes fixes as independent: a floor 2.4x the reported sigma keeps the position NEES at its
    # 3 degrees of freedom. (PX4's EKF2_GPS_P_NOISE floor is 0.5 m, set for uncorrected receivers.)
    gps_pos_noise_h: float = 0.02  # m
    gps_pos_noise_v: float = 0.035  # m
    gps_vel_noise: float = 0.1  # m/s
    gps_delay: float = 0.12  # s (the plant's GPS latency; PX4's EKF2_GPS_DELAY is 0.11)
    baro_noise: float = 0.3  # m (MS5611 at OSR 1024: 0.24 m)
    baro_bias_rw: float = 0.005  # m/sqrt(s): the baro's offset from the GPS height wanders (weather)
    mag_noise: float = 0.002  # gauss (RM3100: 1.5e-4)
    baro_period: float = 0.04  # s: barometer innovations averaged and fused at 25 Hz
    mag_period: float = 0.04  # s: magnetometer innovations averaged and fused at 25 Hz (PX4's EKF2 fuses
    #                           downsampled data too; a fusion costs ~14 us, too much for every sample)
    reset_after: float = 2.0  # s of rejected GPS before a reset to it
    no_aid_timeout: float = 5.0  # s without GPS before horizontal position is invalid
    height_reference: int = 1  # PX4's EKF2_HGT_REF: 0 the barometer, 1 GPS (the height b_baro is relative to)
    predict_period: float = 0.01  # s: PX4's EKF2_PREDICT_US, the covariance prediction's period (whole IMU samples,
    #                               the nearest: 3 at 250 Hz); 0: every sample
    mag_field_ned: Vec3 | None = (
        None  # gauss, NED; None: the world model's field at the origin (trisitl_foundation/earth.py)
    )

    def from_params(self, params) -> "EkfConfig":
        """This configuration with the parameters' values: the height reference, the prediction period and the
        noise (autopilot/estimation/params.py); what no parameter sets (periods of the fusions, timeouts, the
        initial sigmas, the field) kept."""
        h = params["EKF2_GPS_P_NOISE"]
        return replace(
            self,
            height_reference=params.get_int("EKF2_HGT_REF"),
            predict_period=params.get_int("EKF2_PREDICT_US") * 1e-6,
            gps_pos_noise_h=h,
            gps_pos_noise_v=h * GPS_VERTICAL_FLOOR,
            gps_vel_noise=params["EKF2_GPS_V_NOISE"],
            gps_delay=params["EKF2_GPS_DELAY"] / 1000.0,
            baro_noise=params["EKF2_BARO_NOISE"],
            mag_noise=params["EKF2_MAG_NOISE"],
            gyro_noise=params["TRI_EKF_GYR_ND"],
            accel_noise=params["TRI_EKF_ACC_ND"],
            gyro_bias_rw=params["TRI_EKF_GYRB_RW"],
            accel_bias_rw=params["TRI_EKF_ACCB_RW"],
        )


# the GNSS vertical noise floor over the horizontal one: the default RTK receiver's epv / eph (0.0148 / 0.0085)
GPS_VERTICAL_FLOOR = 1.75
