"""The parameters of estimation: which estimator, the EKF's configuration, the barometer calibration.

Declared here, next to the code that reads them (``ekf.py``'s ``ekf_from_params``, ``baro_calibration.py``;
TRI_ESTIMATOR is read where the estimator is built: the node and the headless vehicle);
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

PARAMS = (*ESTIMATOR, *EKF, *BARO)
