"""The node's command functions and offboard refusal limiter, in-process (no sockets)."""

import math

from trisitl_foundation.airframe import load_airframe
from trisitl_foundation.mavlink_io import mavlink

from autopilot.system.command_result import Result
from autopilot.estimation.estimator import GroundTruthEstimator
from autopilot.flight_stack import FlightStack
from autopilot.mavlink.commands import CommandContext, NodeServices, run_command
from autopilot.mavlink.offboard_input import NoticeLimiter
from autopilot.mavlink.params_protocol import decode_param, float_bytes_to_int32, int32_to_float_bytes
from autopilot.mavlink.telemetry import DEFAULT_RATES, Streams, Telemetry
from autopilot.system.params import ParamStore

NAN = math.nan


def _services():
    af = load_airframe()
    params = ParamStore(af.mass)
    stack = FlightStack(af, params, GroundTruthEstimator())
    streams = {name: Streams(rates) for name, rates in DEFAULT_RATES.items()}
    drained = []
    return NodeServices(stack, params, Telemetry(stack, 1), streams, lambda: drained.append(True)), drained


def _run(services, command, p, frame=None, link="gcs"):
    return run_command(command, CommandContext(None, tuple(p) + (0.0,) * (7 - len(p)), frame, link, services))


def test_request_message_answers_after_the_ack():
    s, _ = _services()
    out = _run(s, mavlink.MAV_CMD_REQUEST_MESSAGE, [mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION])
    assert out.result.result is Result.ACCEPTED
    assert out.reply.get_type() == "AUTOPILOT_VERSION"
    out = _run(s, mavlink.MAV_CMD_GET_HOME_POSITION, [])
    assert out.result.result is Result.TEMPORARILY_REJECTED and out.reply is None  # no home before a fix
    out = _run(s, mavlink.MAV_CMD_REQUEST_MESSAGE, [99999])  # a message not served: UNSUPPORTED, no text
    assert out.result.result is Result.UNSUPPORTED and out.reply is None and out.result.reason == ""
    out = _run(s, mavlink.MAV_CMD_REQUEST_MESSAGE, [-3])  # no message id at all
    assert out.result.result is Result.DENIED and out.reply is None


def test_message_interval_goes_to_the_link_it_came_on():
    s, _ = _services()
    out = _run(s, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [mavlink.MAVLINK_MSG_ID_ATTITUDE, 200_000], link="api")
    assert out.result.ok
    assert s.streams["api"].interval["ATTITUDE"] == 200_000 * 1e-6  # us, as Streams stores it
    assert s.streams["gcs"].interval["ATTITUDE"] == 1 / 20
    assert (
        _run(s, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [mavlink.MAVLINK_MSG_ID_ATTITUDE, 500]).result.result
        is Result.DENIED
    )


def test_unknown_command_and_bad_arguments():
    s, _ = _services()
    assert _run(s, 31999, []).result.result is Result.UNSUPPORTED
    assert _run(s, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [0.5]).result.result is Result.DENIED
    assert _run(s, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, [NAN]).result.result is Result.DENIED
    out = _run(s, mavlink.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, NAN, 0, 0, 10.0], frame=mavlink.MAV_FRAME_LOCAL_NED)
    assert out.result.result is Result.UNSUPPORTED


def test_inject_failure_announces_before_the_ack():
    s, drained = _services()
    assert _run(s, mavlink.MAV_CMD_INJECT_FAILURE, [2, 1, 0]).result.result is Result.DENIED  # SYS_FAILURE_EN 0
    s.params.set("SYS_FAILURE_EN", 1)
    out = _run(s, mavlink.MAV_CMD_INJECT_FAILURE, [2, 1, 0])
    assert out.result.ok and out.result.reason == "" and drained == [True]
    assert s.stack.failures.active


def test_refusal_notices_once_a_second():
    lim = NoticeLimiter(1.0)
    assert [lim.allow(t) for t in (0.0, 0.05, 0.99, 1.0, 1.5, 2.01)] == [True, False, False, True, False, True]


def test_int32_bytewise_round_trip():
    for v in (0, 1, -1, 7, 2**31 - 1, -(2**31)):
        assert float_bytes_to_int32(int32_to_float_bytes(v)) == v
    d = ParamStore(1.0).definition("TRI_ESTIMATOR")
    assert decode_param(d, int32_to_float_bytes(1), mavlink.MAV_PARAM_TYPE_INT32) == 1.0
    assert decode_param(d, 1.0, mavlink.MAV_PARAM_TYPE_INT32) == 1.0  # a client that C-casts


def test_a_ground_station_heartbeat_reaches_the_commander_and_others_do_not():
    """The node's HEARTBEAT hook (autopilot/mavlink/node.py): MAV_TYPE_GCS on the GCS or API link keeps the
    data link alive, on the plant's time; a companion computer's or another vehicle's heartbeat does not, nor
    a GCS's on the view link (the 3-D viewer's)."""
    from types import SimpleNamespace

    from autopilot.mavlink.gcs_links import Peer
    from autopilot.mavlink.node import AutopilotNode

    s, _ = _services()
    fc = s.stack.commander
    fc.time = 12.5
    node = SimpleNamespace(fc=fc)
    gcs, view = Peer("gcs", None, ("127.0.0.1", 40001)), Peer("view", None, ("127.0.0.1", 40002))
    for mav_type in (mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_TYPE_QUADROTOR):
        AutopilotNode._on_heartbeat(node, mavlink.MAVLink_heartbeat_message(mav_type, 8, 0, 0, 4, 3), gcs)
    AutopilotNode._on_heartbeat(node, mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, 8, 0, 0, 4, 3), view)
    assert fc.data_link.last == -math.inf and fc.data_link.deadline == math.inf
    AutopilotNode._on_heartbeat(node, mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, 8, 0, 0, 4, 3), gcs)
    assert fc.data_link.last == 12.5 and fc.data_link.deadline == 12.5 + 10.0  # COM_DL_LOSS_T
