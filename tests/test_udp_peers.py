"""UdpLink's peers: bounded, and forgotten once silent (a flood of senders cannot pin the process).

Real sockets on loopback (one link, many senders), so marked ``sitl``; time is passed in, no sleeping.
"""

from __future__ import annotations

import socket

import pytest

from trisitl_foundation.mavlink_io import MAX_PEERS, PEER_TIMEOUT_S, QUIET_S, UdpLink, mavlink

pytestmark = pytest.mark.sitl  # UDP datagrams between sockets (tests/README.md)


def _heartbeat() -> bytes:
    mav = mavlink.MAVLink(None, 255, 190)
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3).pack(mav)


def _drain(link: UdpLink, now: float, expected: int) -> int:
    got = 0
    for _ in range(200):  # loopback delivers at once; a bounded number of non-blocking polls
        got += len(link.poll(now))
        if got >= expected:
            break
    return got


@pytest.fixture
def link():
    remote = ("127.0.0.1", 9)  # the default destination (discard port): always kept
    ln = UdpLink(("127.0.0.1", 0), remote)
    yield ln
    ln.close()


@pytest.fixture
def senders():
    """``make(n)``: n sockets bound on loopback (their address is what the link sees)."""
    socks = []

    def make(n):
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return socks[-n:]

    yield make
    for s in socks:
        s.close()


def test_peers_are_bounded_the_longest_silent_making_room(link, senders):
    socks = senders(MAX_PEERS + 24)
    hb = _heartbeat()
    for i, s in enumerate(socks):  # one at a time, each heard at its own time
        s.sendto(hb, link.local)
        assert _drain(link, 100.0 + i * 0.01, 1) == 1
    assert len(link.peers) == MAX_PEERS
    assert link.peers_displaced == 24
    kept = {s.getsockname() for s in socks[-MAX_PEERS:]}  # the most recently heard
    assert set(link.peers) == kept
    assert link.remote in link.destinations() and len(link.destinations()) == MAX_PEERS + 1


def test_silent_peers_expire_and_a_talking_one_stays(link, senders):
    quiet, talker = senders(2)
    hb = _heartbeat()
    quiet.sendto(hb, link.local)
    talker.sendto(hb, link.local)
    assert _drain(link, 0.0, 2) == 2
    assert len(link.peers) == 2
    t = 0.0
    while t < PEER_TIMEOUT_S + 2.0:  # the talker keeps its 1 Hz heartbeat, the other is gone
        t += 1.0
        talker.sendto(hb, link.local)
        assert _drain(link, t, 1) == 1
    assert list(link.peers) == [talker.getsockname()]
    assert link.peers_expired == 1
    assert link.destinations() == (talker.getsockname(), link.remote)
    quiet.sendto(hb, link.local)  # a peer that comes back is a peer again
    assert _drain(link, t + 0.5, 1) == 1
    assert quiet.getsockname() in link.peers


def test_an_undecoded_frame_is_kept_only_from_the_paired_peer(senders):
    """The EKF's plant link leaves HIL_STATE_QUATERNION undecoded and keeps the last one (ground truth on request):
    only one from its plant (the link's remote) is kept; anyone else's is logged, never served as the truth."""
    plant, stranger = senders(2)
    ln = UdpLink(("127.0.0.1", 0), plant.getsockname())
    ln.undecoded = frozenset({mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION})
    mav = mavlink.MAVLink(None, 1, 51)
    truth = mavlink.MAVLink_hil_state_quaternion_message(
        7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 1, 2, 3, 0, 0, 0, 0, 0, 0, 0, 0
    )
    try:
        stranger.sendto(truth.pack(mav), ln.local)
        for _ in range(200):
            ln.poll(0.0)
            if not ln.readable():
                break
        assert ln.latest_raw == {}
        plant.sendto(truth.pack(mav), ln.local)
        for _ in range(200):
            ln.poll(0.0)
            if ln.latest_raw:
                break
        raw = ln.latest_raw[mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION]
        assert ln.mav.decode(bytearray(raw)).time_usec == 7
    finally:
        ln.close()


def _param_request(sysid: int = 246) -> bytes:
    mav = mavlink.MAVLink(None, sysid, 191)
    return mavlink.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1).pack(mav)


def test_a_quiet_script_is_left_out_of_broadcasts_but_answered(link, senders):
    """A peer that never sent a HEARTBEAT (a pymavlink script) and has been silent QUIET_S gets no broadcast
    telemetry (it may have stopped reading: its receive buffer would fill and the kernel drop its answers),
    but an answer to its address goes; it is a destination again as soon as it talks. A ground station that
    sent a HEARTBEAT stays a destination until PEER_TIMEOUT_S."""
    script, gcs = senders(2)
    script.settimeout(1.0)
    script.sendto(_param_request(), link.local)
    gcs.sendto(_heartbeat(), link.local)
    assert _drain(link, 0.0, 2) == 2
    addr_script, addr_gcs = script.getsockname(), gcs.getsockname()
    assert {addr_script, addr_gcs} <= set(link.destinations())
    link.expire(QUIET_S + 0.1)
    assert addr_script not in link.destinations() and addr_gcs in link.destinations()
    link.send(mavlink.MAVLink_mission_ack_message(246, 191, mavlink.MAV_MISSION_OPERATION_CANCELLED, 0), addr_script)
    data, _ = script.recvfrom(65535)  # the answer still reaches it
    assert link.parse_datagram(data)[0].get_type() == "MISSION_ACK"
    script.sendto(_param_request(), link.local)  # it talks again: a destination again
    assert _drain(link, QUIET_S + 0.2, 1) == 1
    assert addr_script in link.destinations()
