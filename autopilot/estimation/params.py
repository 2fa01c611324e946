"""The parameters of estimation: which estimator, the EKF's configuration, the barometer calibration.

Declared here, next to the code that reads them (``ekf_config.py``'s ``EkfConfig.from_params``,
``baro_calibration.py``; TRI_ESTIMATOR is read where the estimator is built: the node and the headless vehicle);
``autopilot/parameters.py`` puts the groups in the PARAM_VALUE order.
"""

from __future__ import annotations

from autopilot.system.params import FLOAT, INT32, ParamDef

# --- the estimator
ESTIMATOR: tuple[ParamDef, ...] = (
    ParamDef(
        "TRI_ESTIMATOR",
        1,
        0,
        1,
        INT32,
        "state estimator: 0 ground truth (HIL_STATE_QUATERNION), 1 EKF (default)",
        reboot=True,
    ),
)

# --- EKF height reference and prediction (ekf.py; EKF2_HGT_REF values; 2 range, 3 vision not fitted)
EKF: tuple[ParamDef, ...] = (
    ParamDef(
        "EKF2_HGT_REF",
        1,
        0,
        1,
        INT32,
        "EKF height reference: 0 barometer, 1 GPS (the baro's offset estimated)",
        reboot=True,
    ),
    ParamDef(
        "EKF2_PREDICT_US",
        10000,
        1000,
        20000,
        INT32,
        "EKF covariance prediction period (us): the IMU samples in it are predicted as one step "
        "(the nearest whole number of samples: 3 at 250 Hz)",
        unit="us",
        reboot=True,
    ),
)

# --- the noise the EKF assumes (ekf_config.py's EkfConfig.from_params; applied in flight, the filter's state
# kept). The measurement sigmas have PX4's EKF2_* names and meaning (a floor under the receiver's own accuracy for
# GPS); the IMU's are noise densities and random walks, as this filter integrates them (PX4's EKF2_GYR_NOISE and
# EKF2_ACC_NOISE are sigmas per prediction step, another quantity), so their names are this vehicle's own
NOISE: tuple[ParamDef, ...] = (
    ParamDef(
        "EKF2_GPS_P_NOISE",
        0.02,
        0.001,
        10.0,
        FLOAT,
        "GNSS horizontal position noise floor (the fix's eph when larger); the vertical floor is 1.75 times it",
        unit="m",
    ),
    ParamDef("EKF2_GPS_V_NOISE", 0.1, 0.01, 5.0, FLOAT, "GNSS velocity noise", unit="m/s"),
    ParamDef("EKF2_GPS_DELAY", 120.0, 0.0, 300.0, FLOAT, "GNSS measurement delay relative to the IMU", unit="ms"),
    ParamDef("EKF2_BARO_NOISE", 0.3, 0.01, 15.0, FLOAT, "barometric altitude noise", unit="m"),
    ParamDef("EKF2_MAG_NOISE", 0.002, 0.0001, 1.0, FLOAT, "magnetometer noise", unit="gauss"),
    ParamDef("TRI_EKF_GYR_ND", 2.9e-4, 1e-6, 0.1, FLOAT, "gyro noise density", unit="rad/s/sqrt(Hz)"),
    ParamDef("TRI_EKF_ACC_ND", 2.1e-3, 1e-5, 1.0, FLOAT, "accelerometer noise density", unit="m/s^2/sqrt(Hz)"),
    ParamDef("TRI_EKF_GYRB_RW", 3.0e-6, 1e-9, 1e-2, FLOAT, "gyro bias random walk", unit="rad/s^2/sqrt(Hz)"),
    ParamDef("TRI_EKF_ACCB_RW", 1.0e-4, 1e-8, 1.0, FLOAT, "accelerometer bias random walk", unit="m/s^3/sqrt(Hz)"),
)

# --- barometer calibration (baro_calibration.py, docs/estimation.md); PX4's sensors module
BARO: tuple[ParamDef, ...] = (
    ParamDef(
        "SENS_BAR_AUTOCAL",
        1,
        0,
        3,
        INT32,
        "barometer auto calibration (bits): 0 the offset against the GNSS "
        "altitude once per start, on the ground (bit 1, PX4's thrust compensation, is not modelled)",
    ),
    ParamDef(
        "CAL_BARO0_OFF",
        0.0,
        -1e4,
        1e4,
        FLOAT,
        "barometer 0 offset (Pa), subtracted from its pressure; SENS_BAR_AUTOCAL writes it",
        unit="Pa",
    ),
)

PARAMS = (*ESTIMATOR, *EKF, *NOISE, *BARO)
