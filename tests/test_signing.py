"""MAVLink 2 signing: the accept rules (trisitl_foundation/signing.py), the vehicle's key handling
(autopilot/mavlink/signing.py), in process. Frames are packed and checked by pymavlink; no clocks (a fixed
one is passed), no waits."""

from __future__ import annotations

import json

import pytest

from autopilot.system.events import WARNING
from autopilot.mavlink.gcs_links import Peer
from autopilot.mavlink.signing import RESTORE_AHEAD, SAVE_EVERY, SigningControl, SigningStore, carries_key
from trisitl_foundation import signing
from trisitl_foundation.mavlink_io import UdpLink, mavlink

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))
T0 = 300_000_000_000  # a timestamp (10 us units since 2015: about 2024-07)
UNIX0 = signing.EPOCH_2015 + T0 / signing.TICKS_PER_S


def _sender(key=KEY, ts=T0, link_id=0, sysid=255, compid=190):
    mav = mavlink.MAVLink(None, sysid, compid)
    if key is not None:
        signing.enable(mav, key, ts, link_id)
    return mav


def _receiver(key=KEY, ts=T0):
    mav = mavlink.MAVLink(None, 1, 1)
    mav.robust_parsing = True
    signing.enable(mav, key, ts)
    guard = signing.StreamGuard(mav)
    return mav, guard


def _heartbeat(mav) -> bytes:
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3).pack(mav)


def _accepts(rx, frame: bytes) -> bool:
    rx.buf, rx.buf_index, rx.expected_length = bytearray(), 0, mavlink.HEADER_LEN_V1 + 2
    msgs = rx.parse_buffer(frame) or []
    return any(m.get_type() != "BAD_DATA" for m in msgs)


def test_timestamp_units_are_10_us_since_2015():
    assert signing.timestamp_at(signing.EPOCH_2015) == 0
    assert signing.timestamp_at(signing.EPOCH_2015 + 1.5) == 150_000
    assert signing.timestamp_at(0.0) == 0  # before 2015: 0, not negative


def test_key_files_hex_or_mavproxy_passphrase(tmp_path):
    import hashlib

    assert signing.parse_key(KEY.hex() + "\n") == KEY
    assert signing.parse_key("hunter2\n") == hashlib.sha256(b"hunter2").digest()  # MAVProxy's passphrase_to_key
    with pytest.raises(signing.SigningKeyError):
        signing.parse_key("  \n")
    with pytest.raises(signing.SigningKeyError):
        signing.read_key_file(tmp_path / "missing")


def test_a_signed_frame_is_accepted_and_its_replay_refused():
    tx = _sender()
    rx, guard = _receiver()
    frame = _heartbeat(tx)
    assert _accepts(rx, frame)
    assert not _accepts(rx, frame)  # the same frame again: its timestamp is not newer
    assert guard.counters.replayed == 1
    assert _accepts(rx, _heartbeat(tx))  # the sender's next frame is newer
    assert guard.counters.refused() == 1


def test_a_forged_frame_far_ahead_does_not_lock_the_sender_out():
    """pymavlink records a stream's timestamp before comparing the signature: a forgery an hour ahead would
    refuse the real sender for an hour. The guard keeps the stream where the last good frame left it."""
    tx = _sender()
    rx, guard = _receiver()
    assert _accepts(rx, _heartbeat(tx))
    forger = _sender(OTHER, T0 + 3600 * signing.TICKS_PER_S)  # same stream (link 0, 255/190), wrong key
    assert not _accepts(rx, _heartbeat(forger))
    assert guard.counters.forged == 1
    assert rx.signing.timestamp < T0 + 3600 * signing.TICKS_PER_S  # ours did not jump either
    assert _accepts(rx, _heartbeat(tx))
    assert guard.counters.refused() == 1


def test_streams_are_per_link_id_and_a_stale_new_stream_is_refused():
    rx, guard = _receiver(ts=T0)
    assert _accepts(rx, _heartbeat(_sender(link_id=0, ts=T0)))
    assert _accepts(rx, _heartbeat(_sender(link_id=1, ts=T0 - 10)))  # another stream: its own timestamps
    old = _sender(link_id=2, ts=T0 - signing.NEW_STREAM_WINDOW - 1)  # more than a minute behind ours
    assert not _accepts(rx, _heartbeat(old))
    assert guard.counters.stale == 1


def test_unsigned_frames_refused_but_for_the_allowlist():
    rx, guard = _receiver()
    plain = _sender(key=None)
    assert not _accepts(rx, _heartbeat(plain))
    radio = mavlink.MAVLink_radio_status_message(200, 180, 90, 80, 70, 0, 0).pack(plain)
    assert _accepts(rx, radio)
    assert (guard.counters.unsigned, guard.counters.allowed_unsigned) == (1, 1)
    assert mavlink.MAVLINK_MSG_ID_HEARTBEAT not in signing.ALLOW_UNSIGNED
    assert {
        mavlink.MAVLINK_MSG_ID_RADIO_STATUS,
        mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE,
        mavlink.MAVLINK_MSG_ID_COLLISION,
    } == signing.ALLOW_UNSIGNED  # PX4's mavlink_sign_control.cpp


def test_a_signed_udp_link_checks_each_frame_once():
    """UdpLink.sign: the frames of a datagram are checked once each (a second, robust pass over a datagram
    with one bad frame would see the good frame's timestamp again and call it a replay); what it sends is
    signed. No datagram crosses a socket: parse_datagram is fed directly."""
    link = UdpLink(("127.0.0.1", 0), None, 1, 1)
    try:
        link.sign(KEY, T0, 0)
        tx, plain = _sender(), _sender(key=None, sysid=254)
        got = link.parse_datagram(_heartbeat(tx) + _heartbeat(plain) + _heartbeat(tx))
        assert [m.get_srcSystem() for m in got] == [255, 255]
        c = link.signing_guard.counters
        assert (c.replayed, c.forged, c.unsigned) == (0, 0, 1)
        out = mavlink.MAVLink(None)
        assert signing.was_signed(out.decode(bytearray(link.pack(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)))))
        link.sign(None)
        assert link.parse_datagram(_heartbeat(plain))  # off: unsigned frames pass again
    finally:
        link.close()


# ------------------------------------------------------------ the vehicle's key
class _Links:
    """What SigningControl uses of GcsLinks: the links, route, say_to."""

    def __init__(self):
        self.links = {"gcs": UdpLink(("127.0.0.1", 0), None, 1, 1), "api": UdpLink(("127.0.0.1", 0), None, 1, 1)}
        self.said: list[str] = []
        self.handlers = {}

    def route(self, msg_type, handler, addressed=True):
        self.handlers[msg_type] = handler

    def say_to(self, peer, severity, text):
        self.said.append(text)

    def close(self):
        for link in self.links.values():
            link.close()


class _Vehicle:
    def __init__(self, tmp_path, start_key=None, clock=UNIX0):
        self.armed = False
        self.links = _Links()
        self.events: list[tuple[int, str]] = []
        self.clock = clock
        self.control = SigningControl(
            tmp_path,
            self.links,
            lambda: self.armed,
            lambda sev, text: self.events.append((sev, text)),
            lambda text: None,
            start_key,
            clock=lambda: self.clock,
        )

    def setup(self, key, ts=T0, signed=True):
        """A SETUP_SIGNING as it reaches the handler (decoded from a frame, signed with ``key`` or not)."""
        tx = _sender(key if signed else None)
        frame = mavlink.MAVLink_setup_signing_message(1, 1, list(key), ts).pack(tx)
        msg = mavlink.MAVLink(None).decode(bytearray(frame))
        self.control.on_setup_signing(msg, Peer("gcs", self.links.links["gcs"], ("127.0.0.1", 14550)))


@pytest.fixture
def vehicle(tmp_path):
    v = _Vehicle(tmp_path)
    yield v
    v.links.close()


def test_the_first_key_may_come_unsigned_and_is_stored(vehicle, tmp_path):
    vehicle.setup(KEY, signed=False)
    assert vehicle.control.key == KEY
    for link in vehicle.links.links.values():
        assert link.mav.signing.secret_key == KEY and link.mav.signing.sign_outgoing
    assert [link.mav.signing.link_id for link in vehicle.links.links.values()] == [0, 1]
    stored = json.loads((tmp_path / "signing.json").read_text())
    assert bytes.fromhex(stored["key"]) == KEY and stored["timestamp"] >= T0


def test_key_change_refused_while_armed_and_unsigned(vehicle):
    vehicle.setup(KEY, signed=False)
    vehicle.armed = True
    vehicle.setup(OTHER, signed=True)  # signed with the new key is not the point: armed refuses any change
    assert vehicle.control.key == KEY
    vehicle.setup(bytes(32), 0)  # nor removed while armed
    assert vehicle.control.key == KEY
    assert vehicle.links.said == ["Signing: key change refused while armed"] * 2
    vehicle.armed = False
    vehicle.setup(OTHER, signed=False)  # the link refuses it before; the handler too
    assert vehicle.control.key == KEY
    assert vehicle.links.said[-1] == "Signing: key change needs a signed message"
    vehicle.setup(OTHER, signed=True)
    assert vehicle.control.key == OTHER


def test_an_all_zero_key_turns_signing_off(vehicle, tmp_path):
    vehicle.setup(KEY, signed=False)
    vehicle.setup(bytes(32), 0, signed=True)
    assert vehicle.control.key is None
    assert all(link.mav.signing.secret_key is None for link in vehicle.links.links.values())
    assert json.loads((tmp_path / "signing.json").read_text())["key"] is None


def test_timestamp_saved_regularly_and_restored_ahead(tmp_path):
    v = _Vehicle(tmp_path, start_key=KEY)
    try:
        saved0 = SigningStore(tmp_path / "signing.json").load()[1]
        v.clock = UNIX0 + SAVE_EVERY / signing.TICKS_PER_S - 1.0  # not yet a SAVE_EVERY further
        v.control.tick(0.0)
        assert SigningStore(tmp_path / "signing.json").load()[1] == saved0
        v.clock = UNIX0 + SAVE_EVERY / signing.TICKS_PER_S
        v.control.tick(1.0)
        saved = SigningStore(tmp_path / "signing.json").load()[1]
        assert saved == signing.timestamp_at(v.clock)
    finally:
        v.links.close()
    # a restart (after a crash) with the clock behind what was saved: ahead of the saved value, kept at once
    w = _Vehicle(tmp_path, clock=UNIX0)
    try:
        assert w.control.key == KEY
        assert w.control.timestamp() == saved + RESTORE_AHEAD
        assert SigningStore(tmp_path / "signing.json").load()[1] == saved + RESTORE_AHEAD
        gcs = w.links.links["gcs"].mav
        mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(gcs)  # one frame sent: ours moved on
        w.control.tick(0.0)  # ahead of the clock: saved at every tick that finds it moved
        assert SigningStore(tmp_path / "signing.json").load()[1] == saved + RESTORE_AHEAD + 1
    finally:
        w.links.close()
    # with the clock past the saved value (it follows the clock): the clock, no lead that quick restarts pile up
    x = _Vehicle(tmp_path, clock=UNIX0 + 100.0)
    try:
        assert x.control.timestamp() == signing.timestamp_at(UNIX0 + 100.0)
    finally:
        x.links.close()


def test_refusals_are_reported(vehicle):
    vehicle.setup(KEY, signed=False)
    gcs = vehicle.links.links["gcs"]
    gcs.signing_guard.counters.replayed = 2
    gcs.signing_guard.counters.unsigned = 3
    vehicle.control.tick(100.0)
    assert vehicle.events[-1] == (WARNING, "Signing: refused 2 replayed, 0 forged, 0 stale, 3 unsigned")


def test_an_unreadable_key_file_stops_the_start(tmp_path):
    (tmp_path / "signing.json").write_text("{broken")
    with pytest.raises(signing.SigningKeyError):
        _Vehicle(tmp_path)


def test_setup_signing_frames_stay_out_of_the_flight_log():
    frame = mavlink.MAVLink_setup_signing_message(1, 1, list(KEY), T0).pack(_sender(None))
    assert carries_key(frame)
    assert not carries_key(_heartbeat(_sender(None)))
