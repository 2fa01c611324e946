"""EKF2_HGT_REF (autopilot/estimation/height_reference.py): which height sensor the EKF's height follows when the
barometer drifts from the GPS (the weather). A vehicle at rest where its first fix set the origin, ideal sensors
but the baro, which drifts up 0.8 m over 30 s; pure data, no plant (well under a second)."""

import math

import pytest

from autopilot.estimation.ekf import HGT_REF_BARO, HGT_REF_GPS, Ekf, EkfConfig, ekf_from_params
from autopilot.system.params import ParamStore
from trisitl_foundation.earth import MAG_FIELD_ZURICH_NED
from trisitl_foundation.geodesy import LocalFrame

HOME = (47.397742, 8.545594, 488.0)
DT = 0.02  # s: a 50 Hz IMU is plenty for a vehicle at rest
DRIFT_RATE = 0.8 / 30.0  # m/s: the baro reads this much higher every second after it starts drifting
DRIFT_FROM = 5.0  # s


def fly(height_reference: int, seconds: float = 35.0):
    """(estimated height above the origin, the baro's drift, the offset state b_baro) at the end."""
    frame = LocalFrame(HOME)
    # the baro's offset may wander 0.05 m/sqrt(s) (the default 0.005 is for a slower weather than this test's)
    ekf = Ekf(
        EkfConfig(
            height_reference=height_reference, baro_bias_rw=0.05, gps_delay=0.0, mag_field_ned=MAG_FIELD_ZURICH_NED
        )
    )
    lat, lon, alt = frame.to_geodetic(0.0, 0.0, -5.0)  # 5 m above HOME, where the first fix puts the origin
    drift = 0.0
    for k in range(int(seconds / DT)):
        t = k * DT
        drift = max(0.0, t - DRIFT_FROM) * DRIFT_RATE
        ekf.update_imu(t, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0))
        ekf.update_mag(t, MAG_FIELD_ZURICH_NED)  # level, facing north: the field as it is in NED
        ekf.update_baro(t, 955.0, alt + drift)
        if k % 5 == 0:  # 10 Hz GPS
            ekf.update_gps(t, lat, lon, alt, (0.0, 0.0, 0.0), 3, 0.02, 0.03)
        ekf.flush()
    return -ekf.p[2], drift, ekf.b_baro


def test_gps_reference_follows_gps_and_estimates_the_baro_offset():
    height, drift, offset = fly(HGT_REF_GPS)
    assert drift == pytest.approx(0.8, abs=0.001)  # 30 s of drift, to the last 20 ms step
    assert height == pytest.approx(0.0, abs=0.05)  # the GPS height, not the baro's 0.8 m
    assert offset == pytest.approx(-drift, abs=0.1)  # baro height = p_z + b_baro (down): the baro's drift


def test_baro_reference_follows_the_baro_and_estimates_the_gps_offset():
    height, drift, offset = fly(HGT_REF_BARO)
    assert height == pytest.approx(drift, abs=0.05)  # the baro's height
    assert offset == pytest.approx(drift, abs=0.1)  # GPS height = p_z + b (down): the GPS reads lower


def test_the_parameter_selects_it_and_the_default_is_the_filter_as_it_was():
    params = ParamStore(1.0)
    assert params.get_int("EKF2_HGT_REF") == HGT_REF_GPS == EkfConfig().height_reference
    assert ekf_from_params(params).cfg == EkfConfig()
    params.set("EKF2_HGT_REF", 0)
    assert ekf_from_params(params).cfg.height_reference == HGT_REF_BARO
    assert math.isfinite(fly(HGT_REF_BARO, seconds=2.0)[0])
