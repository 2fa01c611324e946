"""The SITL pair over loopback UDP: real processes, a pymavlink ground station."""

import math
import socket
import struct
import time

import numpy as np
import pytest

from gcs_scripts.vehicle import decode_param, mavlink
from trisitl_foundation import px4_modes
from sitl_helpers import SitlPair

# the modes this vehicle flies: (main, sub) and HEARTBEAT.custom_mode from the repository's one definition
FLOWN = ("POSCTL", "ALTCTL", "OFFBOARD", "AUTO_TAKEOFF", "AUTO_LOITER", "AUTO_RTL", "AUTO_LAND")
PX4_VALUES = {name: px4_modes.custom_mode(name) for name in FLOWN}
MODE_ARGS = {name: px4_modes.MODES[name] for name in FLOWN}


def test_px4_mode_numbers_are_px4s():
    """The one definition (trisitl_foundation.px4_modes) against the custom_mode values PX4 sends
    (docs/sitl.md: main << 16 | sub << 24)."""
    assert PX4_VALUES == {
        "POSCTL": 196608,
        "ALTCTL": 131072,
        "OFFBOARD": 393216,
        "AUTO_TAKEOFF": 33816576,
        "AUTO_LOITER": 50593792,
        "AUTO_RTL": 84148224,
        "AUTO_LAND": 100925440,
    }
    assert px4_modes.custom_mode("HOLD") == PX4_VALUES["AUTO_LOITER"]
    assert px4_modes.custom_mode("ORBIT") == 3 << 16 | 1 << 24 == 16973824  # POSCTL / POSCTL_ORBIT
    assert all(px4_modes.name(px4_modes.custom_mode(n)) == n for n in px4_modes.MODES)


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    p = SitlPair(tmp_path_factory.mktemp("sitl"))
    p.start()
    yield p
    p.stop()


pytestmark = pytest.mark.sitl  # real SITL processes over UDP (tests/README.md)


def test_heartbeat_identifies_a_px4_tricopter(pair):
    v = pair.vehicle
    hb = v.wait("HEARTBEAT")
    assert hb.get_srcSystem() == 1 + pair.instance and hb.get_srcComponent() == 1
    assert hb.type == mavlink.MAV_TYPE_TRICOPTER and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.mavlink_version == 3
    # MAVLink 2 on the wire
    assert v.master.WIRE_PROTOCOL_VERSION == "2.0" or hb.get_msgbuf()[0] == 0xFD


def test_every_mode_has_px4_custom_mode_value(pair):
    v = pair.vehicle
    for _ in range(10):  # OFFBOARD needs a stream already arriving
        v.send_position_ned(0, 0, 0)
        v.pump(0.02)
    for name, (main, sub) in MODE_ARGS.items():
        if name == "OFFBOARD":
            v.send_position_ned(0, 0, 0)
        ack = v.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
        assert ack.target_system == 255 and ack.target_component == 190  # addressed to the requester
        hb = v.wait_mode(name.replace("AUTO_LOITER", "HOLD"), timeout=10)
        assert hb.custom_mode == PX4_VALUES[name]
    # the SET_MODE message too
    v.master.mav.set_mode_send(v.target_system, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_VALUES["AUTO_LOITER"])
    assert (
        v.wait("HEARTBEAT", lambda m: m.custom_mode == PX4_VALUES["AUTO_LOITER"]).custom_mode
        == PX4_VALUES["AUTO_LOITER"]
    )
    # modes this vehicle does not have are refused as unsupported, the mode stays
    ack = v.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 1, 0, check=False)  # MANUAL
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    assert v.wait("HEARTBEAT").custom_mode == PX4_VALUES["AUTO_LOITER"]


def test_autopilot_version_and_command_acks(pair):
    v = pair.vehicle
    ack = v.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    av = v.wait("AUTOPILOT_VERSION")
    for cap in (
        mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
        mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
    ):
        assert av.capabilities & cap
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    v.command(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    assert v.wait("AUTOPILOT_VERSION").uid == av.uid
    # an unknown command gets an honest UNSUPPORTED, addressed to us
    ack = v.command(mavlink.MAV_CMD_DO_SET_SERVO, 1, 1500, check=False)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED and ack.target_system == 255
    # a command that cannot be done now: disarm when already disarmed is fine, takeoff is not
    ack = v.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan, check=False)
    assert ack.result in (mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
    # COMMAND_INT works as COMMAND_LONG does
    v.master.mav.command_int_send(
        v.target_system,
        1,
        0,
        mavlink.MAV_CMD_REQUEST_MESSAGE,
        0,
        0,
        mavlink.MAVLINK_MSG_ID_HOME_POSITION,
        0,
        0,
        0,
        0,
        0,
        0,
    )
    ack = v.wait("COMMAND_ACK", lambda m: m.command == mavlink.MAV_CMD_REQUEST_MESSAGE)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    home = v.wait("HOME_POSITION")
    assert home.latitude == pytest.approx(47.397742e7, abs=2) and home.longitude == pytest.approx(8.545594e7, abs=2)


def test_health_and_telemetry_messages(pair):
    v = pair.vehicle
    st = v.wait("SYS_STATUS")
    for bit in (
        mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO,
        mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
        mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG,
        mavlink.MAV_SYS_STATUS_SENSOR_GPS,
        mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
        mavlink.MAV_SYS_STATUS_PREARM_CHECK,
    ):
        assert st.onboard_control_sensors_present & bit and st.onboard_control_sensors_health & bit
    for name in (
        "ATTITUDE",
        "ATTITUDE_QUATERNION",
        "LOCAL_POSITION_NED",
        "GLOBAL_POSITION_INT",
        "GPS_RAW_INT",
        "EXTENDED_SYS_STATE",
        "SERVO_OUTPUT_RAW",
        "VFR_HUD",
        "MISSION_CURRENT",
    ):
        v.wait(name, timeout=10)
    ess = v.wait("EXTENDED_SYS_STATE")
    assert ess.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    gp = v.wait("GLOBAL_POSITION_INT")
    # mm: on the ground where it started. Home is the EKF's height estimate of a few seconds ago and the
    # RTK fix wanders (Gauss-Markov): the two estimates of one height differ by up to 3 sigma of their
    # difference, sqrt(2) x the EKF's own vertical 1-sigma (ESTIMATOR_STATUS), plus 1 mm of rounding
    sigma = v.wait("ESTIMATOR_STATUS").pos_vert_accuracy
    assert 0.0 < sigma < 0.1
    assert abs(gp.relative_alt) <= 3.0 * math.sqrt(2.0) * sigma * 1000.0 + 1.0, (gp.relative_alt, sigma)
    assert gp.alt == pytest.approx(488000, abs=100)  # mm: the EKF on an RTK fix (1.5 cm vertical, wandering)
    gps = v.wait("GPS_RAW_INT")
    assert gps.fix_type >= 3


def test_set_message_interval_runs_on_the_simulated_clock(pair):
    v = pair.vehicle
    v.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 200_000)  # 5 Hz
    v.pump(0.3)
    stamps = []
    t_end = time.monotonic() + 5
    while len(stamps) < 12 and time.monotonic() < t_end:
        m = v.recv("ATTITUDE", 1.0)
        if m is not None:
            stamps.append(m.time_boot_ms)
    gaps = np.diff(stamps)
    assert np.median(gaps) == pytest.approx(200, abs=8)
    v.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, -1)
    v.pump(0.3)
    assert v.recv("ATTITUDE", 0.5) is None
    v.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 0)  # back to the default
    assert v.wait("ATTITUDE", timeout=5)
    ack = v.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000, check=False)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED


def test_parameter_list_is_complete_and_consistent(pair):
    v = pair.vehicle
    params = v.param_list()
    count = next(iter(params.values())).param_count
    assert len(params) == count
    assert sorted(m.param_index for m in params.values()) == list(range(count))
    for name in (
        "TRI_KX",
        "TRI_KV",
        "TRI_KI",
        "TRI_KR",
        "TRI_KOMEGA",
        "TRI_CHI_MAX",
        "TRI_RESOLVER",
        "TRI_NR_ITER",
        "TRI_CTRL_RATE",
        "MIS_TAKEOFF_ALT",
        "COM_OF_LOSS_T",
        "CAL_ACC0_ID",
        "CAL_GYRO0_ID",
        "CAL_MAG0_ID",
        "SYS_HITL",
    ):
        assert name in params
    assert decode_param(params["TRI_KX"]) == pytest.approx(5.6, rel=1e-6)
    assert params["TRI_RESOLVER"].param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert decode_param(params["CAL_ACC0_ID"]) > 0 and decode_param(params["SYS_HITL"]) == 0
    # read by index gives the same as by name
    v.master.mav.param_request_read_send(v.target_system, 1, b"", params["TRI_KV"].param_index)
    m = v.wait("PARAM_VALUE", lambda m: m.param_id == "TRI_KV")
    assert m.param_index == params["TRI_KV"].param_index and m.param_count == count


def test_parameter_refusals_keep_the_old_value(pair):
    v = pair.vehicle
    assert v.param_set("TRI_KI", 0.9) == pytest.approx(0.9, rel=1e-6)
    n = len(v.statustexts)
    assert v.param_set("TRI_KI", float("nan")) == pytest.approx(0.9, rel=1e-6)
    assert v.param_set("TRI_KOMEGA", 0.8) == pytest.approx(7.2, rel=1e-6)  # fails W1: unstable
    assert v.param_set("TRI_KI", 50.0) == pytest.approx(0.9, rel=1e-6)  # beyond Routh-Hurwitz
    assert v.param_set("MIS_TAKEOFF_ALT", 5000.0) == pytest.approx(2.5)  # out of range
    # wrong type: a float for an INT32 parameter
    assert v.param_set("TRI_RESOLVER", 1.0, mavlink.MAV_PARAM_TYPE_REAL32) == 0
    assert v.param_set("TRI_RESOLVER", 1, mavlink.MAV_PARAM_TYPE_INT32) == 1
    assert v.param_set("TRI_RESOLVER", 0, mavlink.MAV_PARAM_TYPE_INT32) == 0
    v.pump(0.2)
    texts = " | ".join(v.statustexts[n:])
    assert "not finite" in texts and "gain check" in texts and "out of range" in texts and "INT32" in texts
    v.param_set("TRI_KI", 1.2)


def test_arm_takeoff_hover_land_disarm(pair):
    v = pair.vehicle
    assert v.param_set("MIS_TAKEOFF_ALT", 3.0) == pytest.approx(3.0)
    v.set_mode("HOLD")
    v.arm()
    v.wait("HEARTBEAT", lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    v.takeoff()
    v.wait_landed_state(mavlink.MAV_LANDED_STATE_IN_AIR, timeout=30)
    v.wait_mode("HOLD", timeout=30)  # PX4: Hold after the takeoff
    v.pump(1.0)
    # hover: 5 s of simulated time of LOCAL_POSITION_NED within 10 cm of (0, 0, -3)
    t0 = v.wait("LOCAL_POSITION_NED").time_boot_ms
    worst = 0.0
    while True:
        m = v.wait("LOCAL_POSITION_NED")
        worst = max(worst, math.dist((m.x, m.y, m.z), (0.0, 0.0, -3.0)))
        if m.time_boot_ms - t0 > 5000:
            break
    assert worst < 0.10
    # ATTITUDE_TARGET: the attitude and thrust flown; hovering, the hover thrust (weight / maximum collective
    # thrust, 0.456) and Hold's trim of 1.6 deg of roll against the tail rotor's push (on the truth; the EKF's
    # estimate moves it by some tenths: measured -1.27 deg)
    at = v.wait("ATTITUDE_TARGET")
    assert at.thrust == pytest.approx(0.456, abs=0.01)
    w, x, y, z = at.q
    assert math.degrees(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))) == pytest.approx(-1.6, abs=0.8)
    gp = v.wait("GLOBAL_POSITION_INT")
    assert gp.relative_alt == pytest.approx(3000, abs=100)
    v.land()
    v.wait_landed_state(mavlink.MAV_LANDED_STATE_LANDING, timeout=20)
    v.wait_landed_state(mavlink.MAV_LANDED_STATE_ON_GROUND, timeout=60)
    v.wait_disarmed(timeout=30)  # auto-disarm after COM_DISARM_LAND
    assert any("Disarmed" in s for s in v.statustexts)


def test_offboard_square_with_yaw_and_setpoint_loss_fallback(pair):
    v = pair.vehicle
    v.set_mode("HOLD")
    v.arm()
    v.takeoff()
    v.wait_mode("HOLD", timeout=30)
    corners = [(2.0, 0.0, -3.0, 90.0), (2.0, 2.0, -3.0, 180.0), (0.0, 2.0, -3.0, -90.0), (0.0, 0.0, -3.0, 0.0)]
    for _ in range(5):
        v.send_position_ned(0.0, 0.0, -3.0)
        v.pump(0.01)
    v.set_mode("OFFBOARD")
    v.wait_mode("OFFBOARD")
    for x, y, z, yaw_deg in corners:
        yaw = math.radians(yaw_deg)
        reached = False
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            v.send_position_ned(x, y, z, yaw)
            m = v.recv("LOCAL_POSITION_NED", 0.02)
            if m is None:
                continue
            att = v.last.get("ATTITUDE")
            yaw_err = abs((att.yaw - yaw + math.pi) % (2 * math.pi) - math.pi) if att else 9
            if math.dist((m.x, m.y, m.z), (x, y, z)) < 0.20 and yaw_err < math.radians(5):
                reached = True
                break
        assert reached, f"corner {(x, y, z, yaw_deg)} not reached; last {m}"
    # a NaN setpoint is ignored with a STATUSTEXT and changes nothing
    n = len(v.statustexts)
    v.master.mav.set_position_target_local_ned_send(
        0, v.target_system, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b100111111000, math.nan, 0, -3, 0, 0, 0, 0, 0, 0, 0, 0
    )
    v.pump(0.1)
    assert any("not finite" in s for s in v.statustexts[n:])
    # stop streaming: COM_OF_LOSS_T later the vehicle falls back to Hold
    v.wait_mode("HOLD", timeout=15)
    assert any("offboard lost" in s.lower() for s in v.statustexts)
    m = v.wait("LOCAL_POSITION_NED")
    assert math.dist((m.x, m.y, m.z), (0.0, 0.0, -3.0)) < 0.3  # it held where it was
    v.land()
    v.wait_disarmed(timeout=60)


def test_garbage_datagrams_do_not_crash_either_process(pair):
    v = pair.vehicle
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mavlink.MAVLink(None, 255, 190))
    junk = [
        b"",
        b"\x00",
        b"\xfd",
        b"\xfd\x09\x00\x00\x00\xff\xbe\x00\x00",
        hb[:-3],
        hb[:5] + b"\xff" * 20,
        bytes(range(256)),
        b"\xfe" * 300,
        struct.pack("<BBBBBBBBB", 0xFD, 0, 0, 0, 0, 1, 1, 0x42, 0x42) + b"\x00\x00",
    ]
    for port in (18570 + pair.instance, 14580 + pair.instance, 4560 + pair.instance):
        for j in junk:
            s.sendto(j, ("127.0.0.1", port))
    s.close()
    v.pump(0.5)
    assert pair.proc.poll() is None
    ack = v.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    t0 = v.wait("ATTITUDE").time_boot_ms
    assert v.wait("ATTITUDE", lambda m: m.time_boot_ms > t0 + 500).time_boot_ms > t0  # the clock still runs


def test_mavlink1_ground_station_is_answered(pair):
    v = pair.vehicle
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(2.0)
    mav1 = mavlink.MAVLink(None, 250, 190)
    msg = mavlink.MAVLink_command_long_message(
        v.target_system,
        1,
        mavlink.MAV_CMD_REQUEST_MESSAGE,
        0,
        mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
        0,
        0,
        0,
        0,
        0,
        0,
    )
    s.sendto(msg.pack(mav1, force_mavlink1=True), ("127.0.0.1", 18570 + pair.instance))
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    got_ack = False
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and not got_ack:
        try:
            data, _ = s.recvfrom(4096)
        except socket.timeout:
            break
        for m in parser.parse_buffer(data) or []:
            if m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_REQUEST_MESSAGE:
                got_ack = m.target_system == 250
    s.close()
    assert got_ack
