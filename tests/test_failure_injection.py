"""Sensor failure injection (MAV_CMD_INJECT_FAILURE, PX4's SYS_FAILURE_EN) and a GPS outage
flown over MAVLink on the EKF with the default sensor noise."""

import math
from types import SimpleNamespace

import pytest
from pymavlink import mavutil

from autopilot.failure_injection import FailureInjector
from gcs_scripts.vehicle import mavlink, px4_custom_mode
from trisitl.foundation.geodesy import LocalFrame
from trisitl.foundation.hil import DEFAULT_HOME, FIELDS_ACCEL, FIELDS_BARO, FIELDS_GYRO, FIELDS_MAG
from trisitl.testing import SitlPair

GPS, MAG, BARO = mavlink.FAILURE_UNIT_SENSOR_GPS, mavlink.FAILURE_UNIT_SENSOR_MAG, mavlink.FAILURE_UNIT_SENSOR_BARO
OK, OFF, STUCK = mavlink.FAILURE_TYPE_OK, mavlink.FAILURE_TYPE_OFF, mavlink.FAILURE_TYPE_STUCK
ALL = FIELDS_ACCEL | FIELDS_GYRO | FIELDS_MAG | FIELDS_BARO


def hil_sensor(k):
    return SimpleNamespace(fields_updated=ALL, xmag=0.2 + k, ymag=0.0, zmag=0.4, abs_pressure=955.0 - k,
                           pressure_alt=488.0 + k, temperature=15.0)


def test_injector_refuses_what_it_cannot_do_and_keeps_what_it_has():
    f = FailureInjector()
    assert f.command(False, GPS, OFF, 0).result == "denied"  # SYS_FAILURE_EN 0
    assert not f.active
    assert f.command(True, GPS, mavlink.FAILURE_TYPE_GARBAGE, 0).result == "unsupported"
    assert f.command(True, mavlink.FAILURE_UNIT_SYSTEM_MOTOR, OFF, 0).result == "unsupported"
    assert f.command(True, GPS, OFF, 2).result == "denied"  # one GPS only
    assert f.command(True, math.nan, OFF, 0).result == "denied"
    assert f.command(True, 4.5, OFF, 0).result == "denied"
    assert not f.active  # nothing refused changed anything
    assert f.command(True, MAG, OFF, 0).result == "accepted"
    assert f.command(True, GPS, mavlink.FAILURE_TYPE_WRONG, 0).result == "unsupported"
    assert f.failures == {MAG: OFF}  # a refusal keeps what was accepted


def test_off_clears_the_sensor_and_stuck_repeats_its_last_value():
    f = FailureInjector()
    m = hil_sensor(0)
    assert f.sensor_fields(m) == ALL
    f.command(True, MAG, OFF, 0)
    assert f.sensor_fields(hil_sensor(1)) == ALL & ~FIELDS_MAG
    f.command(True, MAG, OK, 0)
    f.sensor_fields(hil_sensor(2))  # the last good sample before it sticks
    f.command(True, BARO, STUCK, 1)
    f.command(True, MAG, STUCK, 0)
    m = hil_sensor(3)
    assert f.sensor_fields(m) == ALL  # stuck sensors still "update", with the frozen values
    assert (m.xmag, m.abs_pressure, m.pressure_alt) == (2.2, 953.0, 490.0)
    f.command(True, BARO, OK, 0)
    m = hil_sensor(4)
    f.sensor_fields(m)
    assert (m.xmag, m.abs_pressure) == (2.2, 951.0)
    g1 = SimpleNamespace(lat=1, lon=2, alt=3, vn=4, ve=5, vd=6, vel=7, cog=8, time_usec=100)
    assert f.gps(g1) is g1
    f.command(True, GPS, STUCK, 0)
    g2 = SimpleNamespace(lat=10, lon=20, alt=30, vn=40, ve=50, vd=60, vel=70, cog=80, time_usec=200)
    assert (f.gps(g2).lat, g2.vn, g2.time_usec) == (1, 4, 200)
    f.command(True, GPS, OFF, 0)
    assert f.gps(g2) is None
    f.command(True, GPS, OK, 0)
    assert f.gps(g2) is g2


def gps_healthy(m):
    return bool(m.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_GPS)


@pytest.mark.sitl
def test_gps_outage_in_flight_degrades_lands_and_recovers(tmp_path):
    """GPS off in a hover: the GPS health bit drops at once, the EKF dead-reckons (the vehicle
    holds) until its 5 s no-aid timeout, then horizontal position is invalid and the vehicle lands;
    GPS back: health and the absolute position come back, and the landing finishes."""
    p = SitlPair(tmp_path, params={"SYS_FAILURE_EN": 1})
    v = p.start(60)
    try:
        assert v.command(mavlink.MAV_CMD_INJECT_FAILURE, GPS, mavlink.FAILURE_TYPE_GARBAGE, 0,
                         check=False).result == mavlink.MAV_RESULT_UNSUPPORTED
        v.arm()
        v.takeoff()
        v.wait_mode("HOLD", 60)
        v.pump(2.0)
        ack = v.command(mavlink.MAV_CMD_INJECT_FAILURE, GPS, OFF, 0)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        t_off = v.wait("ATTITUDE").time_boot_ms
        v.wait("SYS_STATUS", lambda m: not gps_healthy(m), timeout=10)
        t_unhealthy = v.wait("ATTITUDE").time_boot_ms
        assert t_unhealthy - t_off < 2500  # 1 s without a fix (plus the stream period)
        # dead reckoning: still holding, the absolute position still valid for a while
        es = v.wait("ESTIMATOR_STATUS")
        assert es.flags & mavlink.ESTIMATOR_POS_HORIZ_ABS
        assert v.last["HEARTBEAT"].custom_mode == px4_custom_mode("HOLD")
        es = v.wait("ESTIMATOR_STATUS", lambda m: not m.flags & mavlink.ESTIMATOR_POS_HORIZ_ABS, timeout=30)
        t_lost = v.wait("ATTITUDE").time_boot_ms
        assert 4000 < t_lost - t_off < 7000  # EKF no-aid timeout 5 s
        v.wait_mode("LAND", 10)
        assert any("position lost" in s.lower() for s in v.statustexts)
        ack = v.command(mavlink.MAV_CMD_INJECT_FAILURE, GPS, OK, 0)
        v.wait("SYS_STATUS", gps_healthy, timeout=10)
        v.wait("ESTIMATOR_STATUS", lambda m: m.flags & mavlink.ESTIMATOR_POS_HORIZ_ABS, timeout=30)
        v.wait_disarmed(120)
    finally:
        p.stop()
    # the truth from the flight log: where the GPS went off, where it landed
    log = mavutil.mavlink_connection(str(p.tlog))
    frame = LocalFrame(DEFAULT_HOME)
    at_off = last = None
    while True:
        g = log.recv_match(type="HIL_STATE_QUATERNION")
        if g is None:
            break
        pos = frame.to_ned(g.lat * 1e-7, g.lon * 1e-7, g.alt * 1e-3)
        if at_off is None and g.time_usec * 1e-3 >= t_off:  # the same plant clock
            at_off = pos
        last = pos
    assert at_off is not None and at_off[2] < -2.0
    drift = math.dist(at_off[:2], last[:2])
    assert drift < 1.0  # dead reckoning and the blind descent stayed close
    assert abs(last[2]) < 0.05  # on the ground
    print(f"GPS off: health bit after {(t_unhealthy - t_off) / 1000:.2f} s, position invalid after "
          f"{(t_lost - t_off) / 1000:.2f} s; landed {drift:.3f} m from where the GPS went off")
