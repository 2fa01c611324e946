"""Failure injection (MAV_CMD_INJECT_FAILURE, PX4's SYS_FAILURE_EN): what the injector accepts
(the unit x type table of docs/safety.md) and what each failure does to the values, pure; and a
GPS outage flown over MAVLink on the EKF with the default sensor noise."""

import math
from types import SimpleNamespace

import pytest
from pymavlink import mavutil

from autopilot.system.failure_injection import (
    ATTRS,
    DELAY,
    GARBAGE_RANGE,
    INTERMITTENT_SPAN,
    UNIT_ACCEL,
    UNIT_BARO,
    UNIT_BATTERY,
    UNIT_GPS,
    UNIT_GYRO,
    UNIT_MAG,
    UNIT_MOTOR,
    UNIT_SERVO,
    WRONG_ACCEL,
    WRONG_BARO_ALT,
    WRONG_GPS_NORTH,
    WRONG_GYRO,
    WRONG_MAG,
    FailureInjector,
)
from autopilot.flight_stack import ActuatorOutputs
from gcs_scripts.vehicle import mavlink, px4_custom_mode
from trisitl_foundation.geodesy import LocalFrame
from trisitl_foundation.hil import DEFAULT_HOME, FIELDS_ACCEL, FIELDS_BARO, FIELDS_GYRO, FIELDS_MAG
from trisitl.testing import SitlPair

GPS, MAG, BARO = mavlink.FAILURE_UNIT_SENSOR_GPS, mavlink.FAILURE_UNIT_SENSOR_MAG, mavlink.FAILURE_UNIT_SENSOR_BARO
OK, OFF, STUCK = mavlink.FAILURE_TYPE_OK, mavlink.FAILURE_TYPE_OFF, mavlink.FAILURE_TYPE_STUCK
ALL = FIELDS_ACCEL | FIELDS_GYRO | FIELDS_MAG | FIELDS_BARO


def hil_sensor(k, t_us=0):
    return SimpleNamespace(
        time_usec=t_us,
        fields_updated=ALL,
        xacc=0.1 * k,
        yacc=0.0,
        zacc=-9.81,
        xgyro=0.01 * k,
        ygyro=0.0,
        zgyro=0.0,
        xmag=0.2 + k,
        ymag=0.0,
        zmag=0.4,
        abs_pressure=955.0 - k,
        pressure_alt=488.0 + k,
        temperature=15.0,
    )


def fix(k, t_us=0):
    return SimpleNamespace(lat=1 + k, lon=2, alt=3, vn=4 + k, ve=5, vd=6, vel=7, cog=8, time_usec=t_us)


SENSOR_UNITS = (UNIT_GYRO, UNIT_ACCEL, UNIT_MAG, UNIT_BARO, UNIT_GPS)
ALL_UNITS = [u for u in range(9)] + [u for u in range(100, 106)]  # FAILURE_UNIT, common.xml
BIT = {UNIT_GYRO: FIELDS_GYRO, UNIT_ACCEL: FIELDS_ACCEL, UNIT_MAG: FIELDS_MAG, UNIT_BARO: FIELDS_BARO}


def expected(unit, ftype):
    """The table of docs/safety.md: every type for the five sensors, ok/off/stuck for motors and
    the servo, ok/off/wrong for the battery (PX4's), nothing else."""
    if unit in SENSOR_UNITS:
        return "accepted"
    if unit in (UNIT_MOTOR, UNIT_SERVO) and ftype in (OK, OFF, STUCK):
        return "accepted"
    if unit == UNIT_BATTERY and ftype in (OK, OFF, mavlink.FAILURE_TYPE_WRONG):
        return "accepted"
    return "unsupported"


@pytest.mark.parametrize("unit", ALL_UNITS)
def test_every_unit_and_type_is_accepted_or_unsupported_as_the_table_says(unit):
    for ftype in range(8):
        r = FailureInjector().command(True, unit, ftype, 0)
        assert r.result == expected(unit, ftype), (unit, ftype, r.text)
    assert FailureInjector().command(True, unit, 8, 0).result == "unsupported"  # no FAILURE_TYPE 8


def test_injector_refuses_what_it_cannot_do_and_keeps_what_it_has():
    f = FailureInjector()
    assert f.command(False, GPS, OFF, 0).result == "denied"  # SYS_FAILURE_EN 0
    assert not f.active
    assert f.command(True, UNIT_BATTERY, STUCK, 0).result == "unsupported"
    assert f.command(True, UNIT_MOTOR, mavlink.FAILURE_TYPE_SLOW, 1).result == "unsupported"
    assert f.command(True, GPS, OFF, 2).result == "denied"  # one GPS only
    assert f.command(True, UNIT_MOTOR, OFF, 4).result == "denied"  # three motors
    assert f.command(True, UNIT_SERVO, OFF, 2).result == "denied"  # one tail servo
    assert f.command(True, math.nan, OFF, 0).result == "denied"
    assert f.command(True, 4.5, OFF, 0).result == "denied"
    assert not f.active and not f.actuators_failed  # nothing refused changed anything
    assert f.command(True, MAG, OFF, 0).result == "accepted"
    assert f.command(True, GPS, 9, 0).result == "unsupported"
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
    f.command(True, UNIT_GYRO, STUCK, 0)
    m = hil_sensor(3)
    assert f.sensor_fields(m) == ALL  # stuck sensors still "update", with the frozen values
    assert (m.xmag, m.abs_pressure, m.pressure_alt, m.xgyro, m.xacc) == (2.2, 953.0, 490.0, 0.02, 0.1 * 3)
    f.command(True, BARO, OK, 0)
    m = hil_sensor(4)
    f.sensor_fields(m)
    assert (m.xmag, m.abs_pressure) == (2.2, 951.0)
    g1 = fix(0, 100)
    assert f.gps(g1) is g1
    f.command(True, GPS, STUCK, 0)
    g2 = SimpleNamespace(lat=10, lon=20, alt=30, vn=40, ve=50, vd=60, vel=70, cog=80, time_usec=200)
    assert (f.gps(g2).lat, g2.vn, g2.time_usec) == (1, 4, 200)
    f.command(True, GPS, OFF, 0)
    assert f.gps(g2) is None
    f.command(True, GPS, OK, 0)
    assert f.gps(g2) is g2


def run_samples(f, unit, n, period_us=4000):
    """``n`` samples of ``unit`` through the injector: (delivered?, values) each."""
    out = []
    for k in range(n):
        if unit == UNIT_GPS:
            g = f.gps(fix(k, k * period_us))
            out.append((g is not None, None if g is None else tuple(getattr(g, a) for a in ATTRS[unit])))
        else:
            m = hil_sensor(k, k * period_us)
            fields = f.sensor_fields(m)
            out.append((bool(fields & BIT[unit]), tuple(getattr(m, a) for a in ATTRS[unit])))
    return out


def clean(unit, k):
    m = fix(k) if unit == UNIT_GPS else hil_sensor(k)
    return tuple(getattr(m, a) for a in ATTRS[unit])


@pytest.mark.parametrize("unit", SENSOR_UNITS)
def test_garbage_is_random_over_the_full_scale_and_seeded(unit):
    f = FailureInjector(seed=7)
    f.command(True, unit, mavlink.FAILURE_TYPE_GARBAGE, 0)
    rows = run_samples(f, unit, 50)
    assert all(ok for ok, _ in rows)
    for _, values in rows:
        assert all(lo <= v <= hi for v, (lo, hi) in zip(values, GARBAGE_RANGE[unit]))
    assert len({values for _, values in rows}) == 50  # no two alike
    assert all(values != clean(unit, k) for k, (_, values) in enumerate(rows))
    again = FailureInjector(seed=7)
    again.command(True, unit, mavlink.FAILURE_TYPE_GARBAGE, 0)
    assert run_samples(again, unit, 50) == rows  # the same seed, the same garbage


@pytest.mark.parametrize(
    "unit, index, offset",
    [
        (UNIT_GYRO, 0, WRONG_GYRO),
        (UNIT_ACCEL, 0, WRONG_ACCEL),
        (UNIT_MAG, 1, WRONG_MAG),
        (UNIT_BARO, 1, WRONG_BARO_ALT),
        (UNIT_GPS, 0, round(WRONG_GPS_NORTH / 111320.0 * 1e7)),
    ],
)
def test_wrong_is_a_constant_offset(unit, index, offset):
    f = FailureInjector()
    f.command(True, unit, mavlink.FAILURE_TYPE_WRONG, 0)
    for k, (ok, values) in enumerate(run_samples(f, unit, 5)):
        good = clean(unit, k)
        assert ok
        assert values[index] == pytest.approx(good[index] + offset)
        assert [v for j, v in enumerate(values) if j != index and not (unit == UNIT_BARO and j == 0)] == [
            v for j, v in enumerate(good) if j != index and not (unit == UNIT_BARO and j == 0)
        ]
    if unit == UNIT_BARO:  # the pressure of a 10 m higher reading: about 1.1 hPa lower here
        assert 1.0 < clean(unit, 4)[0] - values[0] < 1.3
    if unit == UNIT_GPS:  # 20 m north
        assert offset * 1e-7 * 111320.0 == pytest.approx(WRONG_GPS_NORTH, abs=0.01)


@pytest.mark.parametrize("unit", SENSOR_UNITS)
def test_slow_lets_one_update_in_ten_through(unit):
    f = FailureInjector()
    f.command(True, unit, mavlink.FAILURE_TYPE_SLOW, 0)
    rows = run_samples(f, unit, 30)
    assert [k for k, (ok, _) in enumerate(rows) if ok] == [0, 10, 20]
    assert all(values == clean(unit, k) for k, (ok, values) in enumerate(rows) if ok)


@pytest.mark.parametrize("unit", SENSOR_UNITS)
def test_delayed_delivers_the_values_of_half_a_second_ago(unit):
    f = FailureInjector()
    f.command(True, unit, mavlink.FAILURE_TYPE_DELAYED, 0)
    lag = round(DELAY / 0.004)  # samples at 250 Hz
    rows = run_samples(f, unit, 3 * lag)
    assert not any(ok for ok, _ in rows[:lag])  # nothing half a second old yet
    assert all(ok and values == clean(unit, k - lag) for k, (ok, values) in enumerate(rows) if k >= lag)


@pytest.mark.parametrize("unit", SENSOR_UNITS)
def test_intermittent_drops_out_for_random_spans_seeded(unit):
    f = FailureInjector(seed=3)
    f.command(True, unit, mavlink.FAILURE_TYPE_INTERMITTENT, 0)
    rows = run_samples(f, unit, 2500)  # 10 s at 250 Hz
    ok = [d for d, _ in rows]
    assert not ok[0]  # it starts with a drop-out
    changes = [k for k in range(1, len(ok)) if ok[k] != ok[k - 1]]
    spans = [(b - a) * 0.004 for a, b in zip([0] + changes, changes)]
    assert len(spans) >= 9  # 10 s of spans 0.1 to 1 s long
    assert all(INTERMITTENT_SPAN[0] - 0.005 <= s <= INTERMITTENT_SPAN[1] + 0.005 for s in spans)
    assert all(values == clean(unit, k) for k, (d, values) in enumerate(rows) if d)  # good when there
    again = FailureInjector(seed=3)
    again.command(True, unit, mavlink.FAILURE_TYPE_INTERMITTENT, 0)
    assert run_samples(again, unit, 2500) == rows


def out(speeds, angle):
    return ActuatorOutputs(speeds, angle, True)


def test_motor_off_stops_it_stuck_holds_it_and_ok_gives_it_back():
    f = FailureInjector()
    a = out((6000.0, 4300.0, 4300.0), 0.05)
    assert f.actuators(a) is a  # nothing failed: the command itself
    f.command(True, UNIT_MOTOR, OFF, 2)
    assert f.actuators(out((6100.0, 4400.0, 4200.0), 0.06)) == out((6100.0, 0.0, 4200.0), 0.06)
    f.command(True, UNIT_MOTOR, STUCK, 3)  # holds what it is commanded when it jams
    assert f.actuators(out((6100.0, 4400.0, 4200.0), 0.06)).rotor_speeds == (6100.0, 0.0, 4200.0)
    assert f.actuators(out((7000.0, 5000.0, 3000.0), 0.1)).rotor_speeds == (7000.0, 0.0, 4200.0)
    f.command(True, UNIT_MOTOR, OK, 0)  # 0 = all motors
    assert f.actuators(out((1.0, 2.0, 3.0), 0.0)).rotor_speeds == (1.0, 2.0, 3.0)
    f.command(True, UNIT_MOTOR, OFF, 0)
    assert f.actuators(out((1.0, 2.0, 3.0), 0.2)) == out((0.0, 0.0, 0.0), 0.2)
    assert f.command(True, UNIT_MOTOR, OK, 0).result == "accepted" and not f.actuators_failed


def test_servo_off_goes_to_its_centre_and_stuck_holds_its_angle():
    f = FailureInjector()
    f.command(True, UNIT_SERVO, STUCK, 1)
    assert f.actuators(out((6000.0, 4300.0, 4300.0), 0.056)).servo_angle == 0.056  # jammed here
    assert f.actuators(out((6000.0, 4300.0, 4300.0), 0.3)) == out((6000.0, 4300.0, 4300.0), 0.056)
    f.command(True, UNIT_SERVO, OFF, 0)
    assert f.actuators(out((6000.0, 4300.0, 4300.0), 0.3)).servo_angle == 0.0
    f.command(True, UNIT_SERVO, OK, 1)
    assert f.actuators(out((6000.0, 4300.0, 4300.0), 0.3)).servo_angle == 0.3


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
        assert (
            v.command(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SENSOR_VIO, OFF, 0, check=False).result
            == mavlink.MAV_RESULT_UNSUPPORTED
        )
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
    print(
        f"GPS off: health bit after {(t_unhealthy - t_off) / 1000:.2f} s, position invalid after "
        f"{(t_lost - t_off) / 1000:.2f} s; landed {drift:.3f} m from where the GPS went off"
    )


@pytest.mark.sitl
def test_sensor_servo_and_motor_failures_over_mavlink(tmp_path):
    """MAV_CMD_INJECT_FAILURE from a ground station (pymavlink): the COMMAND_ACK results of the
    table, a wrong barometer the EKF gates out (still holding), a jammed tail servo (still
    holding), then motor 2 off: the failure detector terminates the flight, the vehicle falls,
    and the flight log says why."""
    p = SitlPair(tmp_path, params={"SYS_FAILURE_EN": 1})
    v = p.start(60)
    inject = mavlink.MAV_CMD_INJECT_FAILURE
    try:
        for unit, ftype, instance, result in [
            (mavlink.FAILURE_UNIT_SENSOR_OPTICAL_FLOW, OFF, 0, mavlink.MAV_RESULT_UNSUPPORTED),  # none
            (UNIT_MOTOR, mavlink.FAILURE_TYPE_GARBAGE, 1, mavlink.MAV_RESULT_UNSUPPORTED),
            (mavlink.FAILURE_UNIT_SYSTEM_RC_SIGNAL, OFF, 0, mavlink.MAV_RESULT_UNSUPPORTED),
            (UNIT_MOTOR, OFF, 4, mavlink.MAV_RESULT_DENIED),  # three motors
            (BARO, mavlink.FAILURE_TYPE_SLOW, 2, mavlink.MAV_RESULT_DENIED),
        ]:  # one barometer
            assert v.command(inject, unit, ftype, instance, check=False).result == result, (unit, ftype, instance)
        v.arm()
        v.takeoff()
        v.wait_mode("HOLD", 60)
        v.pump(1.0)
        assert v.command(inject, BARO, mavlink.FAILURE_TYPE_WRONG, 0).result == mavlink.MAV_RESULT_ACCEPTED
        assert v.command(inject, UNIT_SERVO, STUCK, 1).result == mavlink.MAV_RESULT_ACCEPTED
        v.pump(2.0)
        assert v.armed and v.last["HEARTBEAT"].custom_mode == px4_custom_mode("HOLD")
        assert {"Failure injection: baro wrong", "Failure injection: servo stuck"} <= set(v.statustexts)
        assert v.command(inject, UNIT_MOTOR, OFF, 2).result == mavlink.MAV_RESULT_ACCEPTED
        t_off = v.wait("ATTITUDE").time_boot_ms
        v.wait_disarmed(10)
        assert "Motor 2 failure: flight terminated" in v.statustexts
        v.wait("ATTITUDE", lambda m: m.time_boot_ms > t_off + 2000, timeout=30)  # fallen by now
    finally:
        p.stop()
    log = mavutil.mavlink_connection(str(p.tlog))
    texts, heights = [], []
    while True:
        m = log.recv_match(type=["STATUSTEXT", "HIL_STATE_QUATERNION"])
        if m is None:
            break
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
        elif m.time_usec * 1e-3 >= t_off:
            heights.append((m.time_usec * 1e-3 - t_off, m.alt * 1e-3 - DEFAULT_HOME[2]))
    assert "Motor 2 failure: flight terminated" in texts
    assert heights[0][1] > 2.0 and abs(heights[-1][1]) < 0.1  # from the hover to the ground
    t_ground = next(t for t, h in heights if h < 0.1)
    assert t_ground < 1500  # ms: 0.1 s to detect, 0.7 s to fall 2.5 m (the time of the ATTITUDE it was sent at)
    print(f"motor 2 off at {heights[0][1]:.2f} m: on the ground {t_ground / 1000:.2f} s later")


@pytest.mark.sitl
def test_flight_termination_over_mavlink(tmp_path):
    """MAV_CMD_DO_FLIGHTTERMINATION from a ground station in a hover: ACCEPTED, the motors stop, the
    vehicle falls; param1 0 is ACCEPTED and changes nothing."""
    p = SitlPair(tmp_path)
    v = p.start(60)
    try:
        v.arm()
        v.takeoff()
        v.wait_mode("HOLD", 60)
        assert v.command(mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 0).result == mavlink.MAV_RESULT_ACCEPTED
        v.pump(0.5)
        assert v.armed
        assert v.command(mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 1).result == mavlink.MAV_RESULT_ACCEPTED
        t_off = v.wait("ATTITUDE").time_boot_ms
        v.wait_disarmed(10)
        assert "Flight termination: motors stopped" in v.statustexts
        ground = v.wait("GLOBAL_POSITION_INT", lambda m: m.relative_alt < 100, timeout=30)
        assert ground.time_boot_ms - t_off < 1500  # ms: 0.71 s to fall 2.5 m
    finally:
        p.stop()
