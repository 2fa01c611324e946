"""A parameter that changes is announced on every link, whoever changed it (PX4's MavlinkParametersManager:
each link sends PARAM_VALUE for the parameters changed since its last look, besides the reply to a PARAM_SET).

In-process: the real :class:`autopilot.mavlink.node.AutopilotNode` with socket-less links that record what
is sent and where (an address: a reply to one peer; none: every destination of the link). Messages come in
through the node's own GcsLinks.service, as from the wire.
"""

from __future__ import annotations

from unittest import mock

import pytest

from autopilot.mavlink import node as node_module
from autopilot.mavlink import node_sockets
from autopilot.mavlink.params_protocol import float_bytes_to_int32, int32_to_float_bytes
from fuzz_harness import RecordingLink
from trisitl_foundation.mavlink_io import mavlink

GCS_PEER = ("127.0.0.1", 40001)  # a ground station on the GCS link (its udpout port)
API_PEER = ("127.0.0.1", 40002)  # a MAVSDK on the API link


class AddressedLink(RecordingLink):
    """Records (address or None, message) of every send; ``incoming`` is what the next poll returns."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.sends: list = []
        self.incoming: list = []

    def send(self, msg, addr=None) -> bytes:
        self.sends.append((addr, msg))
        return super().send(msg, addr)

    def poll(self, now=None, limit=0):
        out, self.incoming = self.incoming, []
        return out


@pytest.fixture
def node(tmp_path, airframe):
    with mock.patch.object(node_sockets, "UdpLink", AddressedLink):
        n = node_module.AutopilotNode(airframe, 0, tmp_path / "state", {"TRI_ESTIMATOR": 0}, None, quiet=True)
    yield n
    n.close()


def _param_values(link, name: str) -> list:
    """(address, value as the wire carries it) of every PARAM_VALUE ``name`` sent on ``link``."""
    return [(addr, m.param_value) for addr, m in link.sends if m.get_type() == "PARAM_VALUE" and m.param_id == name]


def _set(node, link, peer, name: str, wire_value: float, ptype: int) -> None:
    msg = mavlink.MAVLink_param_set_message(node.sysid, 1, name.encode(), wire_value, ptype)
    msg._header = mavlink.MAVLink_header(msg.id, srcSystem=245, srcComponent=190)
    link.incoming.append((msg, peer))
    node.links.service(force=True)


def test_a_param_set_is_answered_then_announced_on_both_links(node):
    api, gcs = node.api, node.gcs
    api.sends.clear(), gcs.sends.clear()
    _set(node, api, API_PEER, "SYS_FAILURE_EN", int32_to_float_bytes(1), mavlink.MAV_PARAM_TYPE_INT32)
    assert node.params.get_int("SYS_FAILURE_EN") == 1
    one = int32_to_float_bytes(1)
    # the reply to the sender first, then the announcement on every link (the sender's among them)
    assert [(a, float_bytes_to_int32(v)) for a, v in _param_values(api, "SYS_FAILURE_EN")] == [(API_PEER, 1), (None, 1)]
    assert _param_values(gcs, "SYS_FAILURE_EN") == [(None, one)]


def test_a_change_by_the_vehicle_itself_is_announced_on_both_links(node):
    node.api.sends.clear(), node.gcs.sends.clear()
    node.params.set("MIS_TAKEOFF_ALT", 7.5)  # no PARAM_SET: the autopilot's own change
    node.drain_events()  # what the node does after every step and every message
    for link in (node.api, node.gcs):
        assert _param_values(link, "MIS_TAKEOFF_ALT") == [(None, 7.5)]


def test_nothing_is_announced_when_nothing_changed(node):
    api, gcs = node.api, node.gcs
    _set(node, gcs, GCS_PEER, "MIS_TAKEOFF_ALT", node.params["MIS_TAKEOFF_ALT"], mavlink.MAV_PARAM_TYPE_REAL32)
    _set(node, gcs, GCS_PEER, "MIS_TAKEOFF_ALT", 1e6, mavlink.MAV_PARAM_TYPE_REAL32)  # refused: out of range
    assert [a for a, _ in _param_values(gcs, "MIS_TAKEOFF_ALT")] == [GCS_PEER, GCS_PEER]  # the two replies only
    assert _param_values(api, "MIS_TAKEOFF_ALT") == []
