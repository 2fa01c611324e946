"""What QGroundControl asks a PX4 vehicle at connect, replayed over the wire (pymavlink, the GCS link),
and what PX4's own test tooling reads from a SITL (the API link): every request gets its answer, the
COMMAND_ACK and the message it asks for, or an honest refusal; nothing is left unanswered.

The sequence is QGroundControl's InitialConnectStateMachine (src/Vehicle/InitialConnectStateMachine.cc):
REQUEST_MESSAGE AUTOPILOT_VERSION, PROTOCOL_VERSION, the standard modes (AVAILABLE_MODES), the component
information (COMPONENT_METADATA, then the older COMPONENT_INFORMATION), PARAM_REQUEST_LIST (PX4's
_HASH_CHECK first), then the mission, fence and rally downloads; then what runs beside it (the gimbal
and camera managers' requests, home, SYSTEM_TIME and TIMESYNC, message intervals)."""

import math
import sys
import time

import pytest

from gcs_scripts.mission import MissionClient
from gcs_scripts.mission_files import MissionItem
from gcs_scripts.vehicle import Vehicle, mavlink
from sitl_helpers import SitlPair
from trisitl_foundation.hil import ports_for
from trisitl_foundation.mavlink_protocol_version import (
    MAVLINK_MSG_ID_PROTOCOL_VERSION,
    MAVLink_protocol_version_message,
)

pytestmark = pytest.mark.sitl  # real SITL processes over UDP (tests/README.md)

ACCEPTED, UNSUPPORTED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_UNSUPPORTED
AVAILABLE_MODES, COMPONENT_INFORMATION, COMPONENT_METADATA = 435, 395, 397  # not in pymavlink's common dialect
ANSWER_S = 5.0  # wall seconds for one answer (a loaded machine); never a timing assertion


def _decode_protocol_version(v: Vehicle) -> None:
    """Let this connection's dialect decode PROTOCOL_VERSION (pymavlink 2.4.50's lacks it)."""
    sys.modules[type(v.master.mav).__module__].mavlink_map.setdefault(
        MAVLINK_MSG_ID_PROTOCOL_VERSION, MAVLink_protocol_version_message
    )


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    p = SitlPair(tmp_path_factory.mktemp("qgc"))
    p.start()
    _decode_protocol_version(p.vehicle)
    yield p
    p.stop()


class Replay:
    """Requests sent as QGroundControl sends them (COMMAND_LONG from 255/190, target component 1 unless
    given), each waited for; what went unanswered is collected, not raised, so one run names all of it."""

    def __init__(self, v: Vehicle):
        self.v = v
        self.unanswered: list[str] = []

    def ack(self, what: str, command: int, *params, component: int = 1, results=(ACCEPTED,)):
        p = list(params) + [0.0] * (7 - len(params))
        self.v.master.mav.command_long_send(self.v.target_system, component, command, 0, *p)
        ack = self.v.recv("COMMAND_ACK", ANSWER_S, lambda m: m.command == command)
        if ack is None:
            self.unanswered.append(f"{what}: no COMMAND_ACK")
        elif ack.result not in results:
            self.unanswered.append(f"{what}: COMMAND_ACK {ack.result}, expected one of {results}")
        elif (ack.target_system, ack.target_component) != (255, 190):
            self.unanswered.append(f"{what}: COMMAND_ACK addressed to {ack.target_system}/{ack.target_component}")
        return ack

    def message(self, what: str, msg_type, condition=None):
        m = self.v.recv(msg_type, ANSWER_S, condition)
        if m is None:
            self.unanswered.append(f"{what}: no {msg_type}")
        return m

    def request_message(self, what: str, msg_id: int, msg_type, *params, results=(ACCEPTED,), component: int = 1):
        ack = self.ack(what, mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id, *params, component=component, results=results)
        if ack is not None and ack.result == ACCEPTED and msg_type is not None:
            return self.message(what, msg_type)
        return None

    def download(self, mission_type: int) -> list:
        v = self.v
        v.master.mav.mission_request_list_send(v.target_system, 1, mission_type)
        count = self.message(
            f"MISSION_REQUEST_LIST type {mission_type}", "MISSION_COUNT", lambda m: m.mission_type == mission_type
        )
        items = []
        for seq in range(count.count if count is not None else 0):
            v.master.mav.mission_request_int_send(v.target_system, 1, seq, mission_type)
            items.append(
                self.message(
                    f"MISSION_REQUEST_INT {seq} type {mission_type}",
                    "MISSION_ITEM_INT",
                    lambda m, seq=seq: m.seq == seq and m.mission_type == mission_type,
                )
            )
        if count is not None and count.count:
            v.master.mav.mission_ack_send(v.target_system, 1, mavlink.MAV_MISSION_ACCEPTED, mission_type)
        return items


def test_qgroundcontrols_connect_sequence_is_answered(pair):
    v = pair.vehicle
    # a mission, a fence and a rally point on the vehicle, so the downloads carry items
    home = v.wait("HOME_POSITION", timeout=10)
    lat, lon = home.latitude, home.longitude
    MissionClient(v).upload([MissionItem(0, 6, 16, 1, 1, 0, 0, 0, math.nan, lat + 900, lon, 5.0)])
    MissionClient(v, mission_type=1).upload(
        [
            MissionItem(i, 0, 5004, 0, 1, 4, 0, 0, 0, (lat + dy) / 1e7, (lon + dx) / 1e7, 0)
            for i, (dy, dx) in enumerate(((-20000, -20000), (-20000, 20000), (20000, 20000), (20000, -20000)))
        ]
    )
    MissionClient(v, mission_type=2).upload(
        [MissionItem(0, 3, 5100, 0, 1, 0, 0, 0, 0, (lat + 500) / 1e7, lon / 1e7, 10)]
    )
    r = Replay(v)
    v.hello()
    # --- InitialConnectStateMachine
    av = r.request_message("AUTOPILOT_VERSION", mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION")
    assert av is None or av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    pv = r.request_message("PROTOCOL_VERSION", MAVLINK_MSG_ID_PROTOCOL_VERSION, "PROTOCOL_VERSION")
    assert pv is None or pv.max_version == 200  # else QGroundControl would fall back to MAVLink 1
    # standard modes: answered by the standard-modes work when it is there, UNSUPPORTED until then
    modes = r.ack(
        "AVAILABLE_MODES", mavlink.MAV_CMD_REQUEST_MESSAGE, AVAILABLE_MODES, 0, results=(ACCEPTED, UNSUPPORTED)
    )
    if modes is not None and modes.result == ACCEPTED:
        r.message("AVAILABLE_MODES", ["AVAILABLE_MODES", f"UNKNOWN_{AVAILABLE_MODES}"])
    r.request_message("COMPONENT_METADATA", COMPONENT_METADATA, None, results=(UNSUPPORTED,))
    r.request_message("COMPONENT_INFORMATION", COMPONENT_INFORMATION, None, results=(UNSUPPORTED,))
    v.master.mav.param_request_list_send(v.target_system, 1)
    first = r.message("PARAM_REQUEST_LIST", "PARAM_VALUE")
    assert first is None or (first.param_id == "_HASH_CHECK" and first.param_index == 65535)
    indices = set()
    while first is not None and len(indices) < first.param_count:
        m = r.message(f"PARAM_VALUE {len(indices)} of {first.param_count}", "PARAM_VALUE")
        if m is None:
            break
        indices.add(m.param_index)
    assert first is None or indices == set(range(first.param_count))
    mission, fence, rally = (r.download(t) for t in (0, 1, 2))
    assert [len(mission), len(fence), len(rally)] == [1, 4, 1]
    # --- beside it: gimbal and camera managers ask the autopilot component; home; time
    r.request_message(
        "GIMBAL_MANAGER_INFORMATION", mavlink.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION, None, results=(UNSUPPORTED,)
    )
    r.request_message("CAMERA_INFORMATION", mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION, None, results=(UNSUPPORTED,))
    r.ack("REQUEST_CAMERA_INFORMATION", mavlink.MAV_CMD_REQUEST_CAMERA_INFORMATION, 1, results=(UNSUPPORTED,))
    r.request_message("HOME_POSITION", mavlink.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION")
    r.ack("GET_HOME_POSITION", mavlink.MAV_CMD_GET_HOME_POSITION)
    r.message("GET_HOME_POSITION", "HOME_POSITION")
    r.ack("REQUEST_AUTOPILOT_CAPABILITIES", mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    r.message("REQUEST_AUTOPILOT_CAPABILITIES", "AUTOPILOT_VERSION")
    r.ack("REQUEST_PROTOCOL_VERSION", mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1)
    r.message("REQUEST_PROTOCOL_VERSION", "PROTOCOL_VERSION")
    st = r.request_message("SYSTEM_TIME", mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, "SYSTEM_TIME")
    assert st is None or abs(st.time_unix_usec * 1e-6 - time.time()) < 3600  # the host's clock, not the plant's
    v.master.mav.system_time_send(int(time.time() * 1e6), 0)  # QGroundControl sends its time: nothing to answer
    # MAVProxy's stream-rate request (no answer is defined; ignored: streams go by SET_MESSAGE_INTERVAL)
    v.master.mav.request_data_stream_send(v.target_system, 1, mavlink.MAV_DATA_STREAM_ALL, 4, 1)
    ts1 = 123_456_789
    v.master.mav.timesync_send(0, ts1)
    sync = r.message("TIMESYNC", "TIMESYNC", lambda m: m.ts1 == ts1)
    assert sync is None or sync.tc1 > 0  # the vehicle's clock in ns, our ts1 echoed
    # message intervals, per message, as QGroundControl's MAVLink inspector sets them
    r.ack(
        "SET_MESSAGE_INTERVAL HIGHRES_IMU",
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
        mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
        100_000,
    )
    r.message("HIGHRES_IMU", "HIGHRES_IMU")
    r.ack("GET_MESSAGE_INTERVAL", mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HIGHRES_IMU)
    iv = r.message(
        "GET_MESSAGE_INTERVAL", "MESSAGE_INTERVAL", lambda m: m.message_id == mavlink.MAVLINK_MSG_ID_HIGHRES_IMU
    )
    assert iv is None or iv.interval_us == 100_000
    # a command to another component (a camera) is not this vehicle's to answer
    v.master.mav.command_long_send(
        v.target_system,
        mavlink.MAV_COMP_ID_CAMERA,
        mavlink.MAV_CMD_REQUEST_MESSAGE,
        0,
        mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION,
        0,
        0,
        0,
        0,
        0,
        0,
    )
    stray = v.recv("COMMAND_ACK", 1.0, lambda m: m.command == mavlink.MAV_CMD_REQUEST_MESSAGE)
    assert stray is None
    assert r.unanswered == []


def test_what_px4_test_tooling_reads_on_the_api_link(pair):
    """Ground truth (HIL_STATE_QUATERNION, which PX4 SITL serves its MAVSDK test harness on request) and
    the plotted streams, asked for on the API link (14540 + N) with SET_MESSAGE_INTERVAL."""
    api = Vehicle(f"udpin:127.0.0.1:{ports_for(pair.instance).api_remote}", timeout=30)
    try:
        api.connect(30, hello=True)
        r = Replay(api)
        streams = {
            "HIL_STATE_QUATERNION": 20_000,
            "ODOMETRY": 50_000,
            "HIGHRES_IMU": 50_000,
            "SCALED_PRESSURE": 100_000,
            "SYSTEM_TIME": 500_000,
            "ACTUATOR_OUTPUT_STATUS": 100_000,
        }
        for name, interval in streams.items():
            r.ack(
                f"SET_MESSAGE_INTERVAL {name}",
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                getattr(mavlink, f"MAVLINK_MSG_ID_{name}"),
                interval,
            )
        got = {name: r.message(name, name) for name in streams}
        assert r.unanswered == []
        truth, gp = got["HIL_STATE_QUATERNION"], api.wait("GLOBAL_POSITION_INT")
        assert truth.get_srcSystem() == api.target_system and truth.get_srcComponent() == 1
        assert truth.lat == pytest.approx(gp.lat, abs=50) and truth.lon == pytest.approx(gp.lon, abs=50)  # ~5 mm
        assert truth.alt == pytest.approx(488000, abs=200)  # mm: on the ground at home
        assert math.isclose(sum(q * q for q in truth.attitude_quaternion), 1.0, abs_tol=1e-5)
        imu = got["HIGHRES_IMU"]
        # at rest: the specific force is gravity's, up to the default BMI088's turn-on bias and noise
        assert imu.zacc < -9.0 and math.hypot(imu.xacc, imu.yacc, imu.zacc) == pytest.approx(9.81, abs=0.8)
        assert imu.fields_updated & 0b111111 == 0b111111  # accel and gyro fresh in every sample
        assert got["SCALED_PRESSURE"].press_abs == pytest.approx(955, abs=5)  # hPa at 488 m
        odo = got["ODOMETRY"]
        assert (odo.frame_id, odo.child_frame_id) == (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD)
        assert odo.pose_covariance[0] > 0 and math.isnan(odo.velocity_covariance[0])  # the EKF's, and unknown
        out = got["ACTUATOR_OUTPUT_STATUS"]
        assert out.active == 8 and out.actuator[:8] == [900.0] * 8  # disarmed: every output at PWM_MAIN_DISn
        gps = api.wait("GPS_RAW_INT")
        assert gps.alt_ellipsoid == gps.alt and gps.h_acc > 0 and gps.v_acc > 0
        # the ground truth arrives at the rate asked (on the plant's clock: 50 Hz)
        stamps = [m.time_usec for m in (api.recv("HIL_STATE_QUATERNION", ANSWER_S) for _ in range(11)) if m]
        assert len(stamps) == 11
        gaps = sorted(b - a for a, b in zip(stamps, stamps[1:]))
        assert gaps[len(gaps) // 2] == pytest.approx(20_000, abs=4_000)
        # the GCS link was not asked: it does not get the truth
        assert pair.vehicle.recv("HIL_STATE_QUATERNION", 1.0) is None
    finally:
        api.close()
