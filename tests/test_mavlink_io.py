"""UdpLink.parse_datagram: the fast decode of the HIL messages gives what pymavlink's decode gives."""

from __future__ import annotations

import random

import pytest

from trisitl_foundation.mavlink_io import FAST_DECODE_IDS, UdpLink, mavlink


def _random_hil(rng: random.Random):
    f = lambda: rng.choice([0.0, rng.uniform(-1e3, 1e3), -0.0, 1e-30])  # noqa: E731 zeros: MAVLink 2 trims them
    i = lambda lo, hi: rng.choice([0, rng.randint(lo, hi)])  # noqa: E731
    return [
        mavlink.MAVLink_hil_sensor_message(
            i(0, 2**63), f(), f(), f(), f(), f(), f(), f(), f(), f(), f(), f(), f(), f(), i(0, 2**32 - 1), i(0, 255)
        ),
        mavlink.MAVLink_hil_state_quaternion_message(
            i(0, 2**63),
            [f(), f(), f(), f()],
            f(),
            f(),
            f(),
            i(-(2**31), 2**31 - 1),
            i(-(2**31), 2**31 - 1),
            i(-(2**31), 2**31 - 1),
            i(-32767, 32767),
            i(-32767, 32767),
            i(-32767, 32767),
            i(0, 65535),
            i(0, 65535),
            i(-32767, 32767),
            i(-32767, 32767),
            i(-32767, 32767),
        ),
        mavlink.MAVLink_hil_gps_message(
            i(0, 2**63),
            i(0, 6),
            i(-(2**31), 2**31 - 1),
            i(-(2**31), 2**31 - 1),
            i(-(2**31), 2**31 - 1),
            i(0, 65535),
            i(0, 65535),
            i(0, 65535),
            i(-32767, 32767),
            i(-32767, 32767),
            i(-32767, 32767),
            i(0, 65535),
            i(0, 255),
        ),
        mavlink.MAVLink_hil_actuator_controls_message(i(0, 2**63), [f() for _ in range(16)], i(0, 255), i(0, 2**63)),
    ]


def _same(a, b) -> None:
    assert type(a) is type(b)
    assert a.get_header().__dict__ == b.get_header().__dict__
    assert a.get_msgbuf() == b.get_msgbuf()
    assert a.get_payload() == b.get_payload()
    assert a.get_crc() == b.get_crc()
    assert a.get_type() == b.get_type() and a.get_signed() == b.get_signed()
    for name in a.get_fieldnames():
        assert repr(getattr(a, name)) == repr(getattr(b, name)), name  # repr: -0.0 and NaN compare exactly
    assert a.to_dict() == b.to_dict() or repr(a.to_dict()) == repr(b.to_dict())


@pytest.fixture
def link():
    lk = UdpLink(("127.0.0.1", 0))
    yield lk
    lk.close()


def test_fast_decode_matches_pymavlink(link):
    rng = random.Random(7)
    sender = mavlink.MAVLink(None, 3, 51)
    ref = mavlink.MAVLink(None, 0, 0)
    for _ in range(300):
        msgs = _random_hil(rng)
        rng.shuffle(msgs)
        frames = [m.pack(sender) for m in msgs]
        got = link.parse_datagram(b"".join(frames))
        assert len(got) == len(frames)
        for g, raw in zip(got, frames):
            assert g.get_msgId() in FAST_DECODE_IDS
            _same(g, ref.decode(bytearray(raw)))
    assert link.bad_datagrams == 0


def test_fast_decode_rejects_what_pymavlink_rejects(link):
    sender = mavlink.MAVLink(None, 1, 51)
    good = mavlink.MAVLink_hil_actuator_controls_message(5, [0.5] * 16, 129, 1).pack(sender)
    bad_crc = bytearray(good)
    bad_crc[12] ^= 0x40  # a payload bit flipped
    assert link.parse_datagram(bytes(bad_crc)) == []
    assert link.parse_datagram(good[:-3]) == []  # truncated
    assert link.bad_datagrams == 2
    # a good frame after a bad datagram still decodes
    assert [m.controls[0] for m in link.parse_datagram(good)] == [0.5]


def test_other_messages_still_decode(link):
    sender = mavlink.MAVLink(None, 1, 1)
    hb = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(sender)
    st = mavlink.MAVLink_statustext_message(6, b"hello", 0, 0).pack(sender)
    got = link.parse_datagram(hb + st)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "STATUSTEXT"]
    assert got[1].text == "hello"
