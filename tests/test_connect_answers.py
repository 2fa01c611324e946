"""What ground stations and test tooling ask for at connect, answered in-process (no sockets): the
message requests, GET_MESSAGE_INTERVAL, DO_SET_ACTUATOR's answer, PX4's _HASH_CHECK and the added streams."""

import math
import struct

from trisitl_foundation.mavlink_io import mavlink
from trisitl_foundation.mavlink_protocol_version import MAVLINK_MSG_ID_PROTOCOL_VERSION

from autopilot.system.command_result import Result
from autopilot.flight_stack import GpsSample, SensorSample
from autopilot.mavlink.commands import CommandContext, run_command
from autopilot.mavlink.params_protocol import HASH_CHECK, HashValue, ParamsProtocol, float_bytes_to_int32, param_hash
from autopilot.system.params import INT32, ParamStore
from test_node_commands import _services as node_services

NAN = math.nan


def _services():
    return node_services()[0]  # test_node_commands's, without its drain record


def _run(s, command, p, link="gcs"):
    return run_command(command, CommandContext(None, tuple(p) + (0.0,) * (7 - len(p)), None, link, s))


def test_protocol_version_is_served_and_decodes():
    s = _services()
    for out in (
        _run(s, mavlink.MAV_CMD_REQUEST_MESSAGE, [MAVLINK_MSG_ID_PROTOCOL_VERSION]),
        _run(s, mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION, [1]),
    ):
        assert out.result.result is Result.ACCEPTED
        buf = out.reply.pack(mavlink.MAVLink(None, 1, 1))
        back = mavlink.MAVLink(None, 255, 190).parse_char(bytearray(buf))
        assert back.get_type() == "PROTOCOL_VERSION" and (back.version, back.min_version, back.max_version) == (
            200,
            100,
            200,
        )
    # on request only
    assert (
        _run(s, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [MAVLINK_MSG_ID_PROTOCOL_VERSION, 1e6]).result.result
        is Result.UNSUPPORTED
    )


def test_what_is_not_served_is_unsupported_without_a_text():
    s = _services()
    for msg_id in (
        397,
        395,
        mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION,
        mavlink.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION,
    ):
        out = _run(s, mavlink.MAV_CMD_REQUEST_MESSAGE, [msg_id])
        assert out.result.result is Result.UNSUPPORTED and out.result.reason == "" and out.reply is None
    assert _run(s, mavlink.MAV_CMD_REQUEST_CAMERA_INFORMATION, [1]).result.result is Result.UNSUPPORTED


def test_get_message_interval_reports_this_links_interval():
    s = _services()

    def interval(msg_id, link="gcs"):
        out = _run(s, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, [msg_id], link)
        assert out.result.ok and out.reply.get_type() == "MESSAGE_INTERVAL" and out.reply.message_id == msg_id
        return out.reply.interval_us

    assert interval(mavlink.MAVLINK_MSG_ID_ATTITUDE) == 50_000  # 20 Hz
    assert interval(mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION) == -1  # served, not streamed by default
    assert interval(12345) == 0  # not available (no such message here)
    assert _run(
        s, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 5000], "api"
    ).result.ok
    assert interval(mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, "api") == 5000
    assert interval(mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, "gcs") == -1
    assert _run(s, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, [NAN]).result.result is Result.DENIED
    assert (
        _run(s, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, [99999.0]).result.result is Result.DENIED
    )  # MESSAGE_INTERVAL.message_id is uint16: not packable


def test_set_actuator_is_accepted_as_px4_s_commander_answers_it():
    s = _services()
    assert _run(s, mavlink.MAV_CMD_DO_SET_ACTUATOR, [NAN] * 6 + [0]).result.result is Result.ACCEPTED
    out = _run(s, mavlink.MAV_CMD_DO_SET_ACTUATOR, [0.5] + [NAN] * 5 + [0])
    assert out.result.result is Result.ACCEPTED and out.result.reason == ""
    assert s.stack.actuator_set.values[0] == 0.5  # what outputs mapped to a peripheral follow (test_actuator_outputs)


def _crc32_bitwise(data: bytes, reg: int = 0) -> int:
    """PX4's crc32part written out bit by bit (reflected 0xEDB88320, from 0, no final inversion)."""
    for b in data:
        reg ^= b
        for _ in range(8):
            reg = (reg >> 1) ^ (0xEDB88320 if reg & 1 else 0)
    return reg


def test_hash_check_is_px4s_and_answers_read_and_list():
    params = ParamStore(1.0)
    reg = 0
    for name in sorted(params.names()):
        v = params[name]
        value = struct.pack("<i", int(v)) if params.definition(name).kind == INT32 else struct.pack("<f", v)
        reg = _crc32_bitwise(name.encode() + value, reg)
    assert param_hash(params) == reg
    sent = []

    class Links:
        def route(self, *a, **k):
            pass

        def reply(self, peer, m):
            sent.append(m)

        def say_to(self, peer, sev, text):
            sent.append(text)

    proto = ParamsProtocol(params, Links(), lambda t: None)
    proto.on_request_read(mavlink.MAVLink_param_request_read_message(1, 1, HASH_CHECK.encode(), -1), None)
    proto.on_request_list(None, None)
    assert [m.param_id for m in sent[:2]] == [HASH_CHECK, HASH_CHECK] and len(sent) == 2 + len(params)
    assert all(m.param_index == 65535 and m.param_type == mavlink.MAV_PARAM_TYPE_UINT32 for m in sent[:2])
    assert float_bytes_to_int32(sent[0].param_value) & 0xFFFFFFFF == reg
    sent.clear()
    proto.on_set(mavlink.MAVLink_param_set_message(1, 1, HASH_CHECK.encode(), 0.0, mavlink.MAV_PARAM_TYPE_UINT32), None)
    assert sent == []  # QGroundControl's "cache matched": nothing to answer, no warning
    params.set("MIS_TAKEOFF_ALT", 3.0)
    assert param_hash(params) != reg
    # a hash whose bits are a signalling NaN goes out bit for bit (a float round trip would quieten it)
    buf = HashValue(0x7F800001, 54).pack(mavlink.MAVLink(None, 1, 1))
    assert struct.unpack("<I", buf[10:14])[0] == 0x7F800001  # the payload's first field, after the 10-byte header
    back = mavlink.MAVLink(None, 255, 190).parse_char(bytearray(buf))  # and it decodes (CRC good)
    assert back.param_id == HASH_CHECK and back.param_index == 65535


def test_sensor_streams_build_from_the_sample_taken():
    s = _services()
    stack, b = s.stack, s.telemetry.builders
    assert b["HIGHRES_IMU"]() is None and b["SCALED_PRESSURE"]() is None and b["ODOMETRY"]() is None
    m = SensorSample(
        1_000_000, 0b1101111111111, (0.1, -0.2, -9.8), (0.01, 0.02, -0.03), (0.2, 0.0, 0.4), 955.5, 488.2, 21.37
    )
    stack.sensor_sample(m)
    stack.after_answer()
    imu = b["HIGHRES_IMU"]()
    assert (imu.time_usec, imu.zacc, imu.zgyro, imu.zmag, imu.abs_pressure, imu.pressure_alt) == (
        1_000_000,
        -9.8,
        -0.03,
        0.4,
        955.5,
        488.2,
    )
    assert imu.fields_updated == 0b1101111111111
    sp = b["SCALED_PRESSURE"]()
    assert sp.press_abs == 955.5 and sp.temperature == 2137
    s.telemetry.sensors.clock = lambda: 1_765_000_000.25
    st = b["SYSTEM_TIME"]()
    assert st.time_unix_usec == 1_765_000_000_250_000
    out = b["ACTUATOR_OUTPUT_STATUS"]()
    assert out.active == 8 and out.actuator[:8] == [900.0] * 8 and len(out.actuator) == 32  # disarmed: PWM_MAIN_DISn
    assert b["HIL_STATE_QUATERNION"]() is None  # no truth wired in-process


def test_gps_raw_int_fills_the_accuracy_extensions():
    s = _services()
    fix = type(
        "Fix",
        (),
        dict(
            fix_type=3,
            lat=473977420,
            lon=85455940,
            alt=488123,
            eph=127,
            epv=204,
            vel=0,
            vn=0,
            ve=0,
            vd=0,
            cog=0,
            satellites_visible=10,
        ),
    )
    s.stack.gps_fix(GpsSample(2_000_000, fix))
    g = s.telemetry.builders["GPS_RAW_INT"]()
    assert (g.alt_ellipsoid, g.h_acc, g.v_acc) == (488123, 1270, 2040)
