"""Fuzzing the vehicle's MAVLink inputs (issue #14; docs/safety.md, "Fuzzing").

Frames of every message of the common dialect with random fields (NaN, infinities, extremes, random
enums, the vehicle's and the broadcast target), and truncated, bit-flipped, re-checksummed and random
datagrams (:class:`trisitl.fuzz.FrameFuzzer`):

1. in-process (tests/fuzz_harness.py: the node's handlers, no sockets): on the ground, and during a
   hover with commands in the mix (mode changes and takeoffs may happen): no exception, tilt below
   the envelope's limit, never disarmed in the air, parameters and missions unchanged unless the
   input was valid;
2. over the wire, at the GCS and API ports during a hover: the process lives, still answers
   (HEARTBEAT, PARAM_REQUEST_READ), keeps its altitude, prints no traceback, parameters unchanged;
   with commands: no flip, no disarm in the air; at the plant port (the HIL pairing's).

The million-frame campaign is ``python3 -m trisitl.fuzz`` (its numbers: docs/safety.md).
"""

from __future__ import annotations

import math
import struct

import pytest

from fuzz_harness import FuzzedVehicle, RecordingLink
from trisitl_foundation.mavlink_io import mavlink
from trisitl.fuzz import (
    ALL_CLASSES,
    COMMANDING,
    FOCUS,
    FrameFuzzer,
    _recrc,
    possibly_valid_param_set,
    withheld,
    run_campaign,
    tracebacks,
)


def _link() -> RecordingLink:
    return RecordingLink(("127.0.0.1", 0))


# ================================================================= the generator
def test_every_message_of_the_dialect_packs_and_parses_back():
    """Every class of the common dialect, random fields, packed by pymavlink, read back by the node's
    own parser (UdpLink.parse_datagram) as the same message type with the same target."""
    fz, link = FrameFuzzer(1), _link()
    assert len(ALL_CLASSES) == len(mavlink.mavlink_map) > 200
    for cls in ALL_CLASSES:
        for _ in range(3):
            msg = fz.message(cls)
            back = link.parse_datagram(fz.pack(msg))
            assert [m.get_type() for m in back] == [cls.msgname], cls.msgname
            if "target_system" in cls.fieldnames:
                assert back[0].target_system == msg.target_system


def test_the_fuzzer_is_deterministic_and_makes_every_kind():
    a, b = FrameFuzzer(7), FrameFuzzer(7)
    frames = [a.datagram() for _ in range(400)]
    assert frames == [b.datagram() for _ in range(400)]
    assert set(a.stats.datagrams) == {"frame", "frames", "truncated", "bitflip", "relength", "flags", "random"}
    values = [m.param1 for m in (a.message(mavlink.MAVLink_command_long_message) for _ in range(300))]
    assert any(math.isnan(v) for v in values) and math.inf in values and -math.inf in values
    targets = {a.message(mavlink.MAVLink_param_set_message).target_system for _ in range(100)}
    assert {0, 1} <= targets and len(targets) > 2


def test_no_force_code_in_a_disarm_unless_asked():
    fz = FrameFuzzer(3, commands=(mavlink.MAV_CMD_COMPONENT_ARM_DISARM,), command_share=1.0, force_disarm=False)
    for _ in range(3000):
        m = fz.message(mavlink.MAVLink_command_long_message)
        assert not (
            m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and math.isfinite(m.param2) and round(m.param2) == 21196
        )


def test_possibly_valid_param_set():
    ranges = {"MPC_XY_VEL_MAX": (0.5, 20.0)}
    ps = mavlink.MAVLink_param_set_message
    assert possibly_valid_param_set(ranges, 1, ps(1, 1, b"MPC_XY_VEL_MAX", 5.0, 9))
    assert not possibly_valid_param_set(ranges, 1, ps(1, 1, b"MPC_XY_VEL_MAX", math.nan, 9))
    assert not possibly_valid_param_set(ranges, 1, ps(1, 1, b"MPC_XY_VEL_MAX", 50.0, 9))
    assert not possibly_valid_param_set(ranges, 1, ps(2, 1, b"MPC_XY_VEL_MAX", 5.0, 9))  # another vehicle
    assert not possibly_valid_param_set(ranges, 1, ps(1, 1, b"MPC_XY_VEL_MAZ", 5.0, 9))


# ================================================================= in-process
@pytest.mark.timeout(60)  # a hang is a failure
def test_fuzz_on_the_ground_in_process(airframe, tmp_path):
    """1,000 datagrams of the messages the node routes, on the ground: no handler raises, parameters
    and missions unchanged unless the input was valid (tests/fuzz_harness.py)."""
    fv = FuzzedVehicle(airframe, tmp_path, seed=5, focus_share=0.9)
    fv.v.run(0.2)
    fv.fly(0.04, 100)
    fv.assert_safe()
    assert fv.datagrams == 1000
    assert sum(fv.delivered.values()) > 500, fv.summary()


@pytest.mark.sitl  # a flight of 40 s (about 15 s of wall time): kept out of the quick suite
@pytest.mark.timeout(300)
def test_fuzz_during_a_hover_in_process(airframe, tmp_path):
    """20,000 datagrams (GCS and API alternately, two per control step) over 40 s of a hover, commands in
    the mix: mode changes and takeoffs happen; no flip, no disarm in the air, nothing invalid kept."""
    fv = FuzzedVehicle(airframe, tmp_path, seed=14)
    fv.take_off()
    fv.fly(40.0, 2)
    fv.assert_safe()
    assert fv.datagrams == 20000
    assert len(fv.modes) >= 4, fv.summary()  # the commands did change modes


# ================================================================= over the wire
def _params(sitl) -> dict:
    """Every parameter's PARAM_VALUE as its four bytes: INT32 values travel bytewise (PX4's
    encoding), so an int -1 (PWM_MAIN_FAILn's default) reads as a float NaN, never equal to itself."""
    return {name: struct.pack("<f", m.param_value) for name, m in sitl.vehicle.param_list(30.0).items()}


def _accept(sitl, names_ranges):
    return lambda m: not withheld(names_ranges, sitl.system_id, m)


def _ranges():
    from autopilot.system.params import ParamStore

    return {d.name: (d.minimum, d.maximum) for d in ParamStore(1.0).defs}


def _fuzzer(sitl, seed: int, commands: bool):
    from autopilot.mavlink.commands import COMMANDS

    return FrameFuzzer(
        seed,
        sitl.system_id,
        1,
        focus=FOCUS,
        commands=tuple(COMMANDS),
        param_names=tuple(_ranges()),
        force_disarm=False,
        exclude=() if commands else COMMANDING,
    )


@pytest.mark.sitl
@pytest.mark.timeout(300)
def test_fuzz_over_the_wire_during_a_hover(sitl):
    """20,000 datagrams at the GCS and API ports, nothing that flies the vehicle among them: it keeps its
    hover, lives, answers, prints no traceback, and no parameter changed."""
    sitl.gcs.takeoff_to(8.0)
    before = _params(sitl)
    r = run_campaign(
        sitl, 20000, 14, ("gcs", "api"), _fuzzer(sitl, 14, commands=False), accept=_accept(sitl, _ranges())
    )
    assert r.alive and not r.handler_errors, r.lines()
    assert r.frames == 20000 and r.replies > 1000, r.lines()
    assert sitl.vehicle.recv("HEARTBEAT", 10.0) is not None
    assert struct.pack("<f", sitl.vehicle.param_get("MPC_XY_VEL_MAX")) == before["MPC_XY_VEL_MAX"]
    assert _params(sitl) == before
    assert r.modes == {"AUTO_LOITER"} and r.disarmed_in_air == 0, r.lines()
    assert abs(-sitl.vehicle.position()[2] - 8.0) < 1.0 and r.min_height > 7.0, r.lines()
    assert r.peak_tilt < 10.0, r.lines()
    assert not tracebacks(sitl.stop())


@pytest.mark.sitl
@pytest.mark.timeout(300)
def test_fuzz_commands_over_the_wire_do_not_flip(sitl):
    """10,000 datagrams at the GCS and API ports with commands: modes change, the vehicle may land or
    take off again; it never flips, is never disarmed in the air, and still answers."""
    sitl.gcs.takeoff_to(8.0)
    r = run_campaign(sitl, 10000, 15, ("gcs", "api"), _fuzzer(sitl, 15, commands=True), accept=_accept(sitl, _ranges()))
    assert r.alive and not r.handler_errors, r.lines()
    assert r.peak_tilt < 50.0 and r.disarmed_in_air == 0, r.lines()
    assert len(r.modes) >= 2, r.lines()
    assert sitl.vehicle.recv("HEARTBEAT", 10.0) is not None
    assert sitl.vehicle.param_value("MPC_XY_VEL_MAX") is not None
    assert not tracebacks(sitl.stop())


@pytest.mark.sitl
@pytest.mark.timeout(300)
def test_fuzz_at_the_plant_port_leaves_the_flight_alone(sitl):
    """5,000 datagrams at the plant's port during a hover: the simulation goes on (plant time advances
    afterwards) and the vehicle holds its altitude."""
    sitl.gcs.takeoff_to(8.0)
    r = run_campaign(sitl, 5000, 16, ("plant",), _fuzzer(sitl, 16, commands=True))
    assert r.alive and not r.handler_errors, r.lines()
    t0 = sitl.vehicle.wait("ATTITUDE", timeout=10.0).time_boot_ms
    sitl.vehicle.pump(2.0)
    assert sitl.vehicle.wait("ATTITUDE", timeout=10.0).time_boot_ms > t0 + 1000, "the simulation stopped"
    assert abs(-sitl.vehicle.position()[2] - 8.0) < 1.0 and r.peak_tilt < 10.0, r.lines()
    assert not tracebacks(sitl.stop())


# ============================================================ regressions found
def test_a_frame_with_an_unknown_incompat_flag_is_dropped():
    """Found by fuzzing over the wire: the node's parser (UdpLink.parse_datagram's split of a datagram at
    its frames) decoded MAVLink 2 frames whose incompat_flags had bits it does not understand, which the
    spec says to drop (pymavlink's own parser does); a re-checksummed PARAM_SET with such flags changed
    CAL_MAG0_ID. Only MAVLINK_IFLAG_SIGNED is known."""
    mav, link = mavlink.MAVLink(None, 255, 190), _link()
    frame = bytearray(mavlink.MAVLink_param_set_message(1, 1, b"CAL_MAG0_ID", 21196.0, 6).pack(mav))
    assert [m.get_type() for m in link.parse_datagram(bytes(frame))] == ["PARAM_SET"]
    for flags in (0x02, 0x80, 0xFE, 0x03):
        odd = bytearray(frame)
        odd[2] = flags
        assert link.parse_datagram(_recrc(odd[:10], odd[10 : 10 + odd[1]])) == [], flags
    frame[2] = mavlink.MAVLINK_IFLAG_SIGNED  # a flag it knows (the signature's 13 bytes follow)
    assert [m.get_type() for m in link.parse_datagram(_recrc(frame[:10], frame[10 : 10 + frame[1]]) + bytes(13))] == [
        "PARAM_SET"
    ]
