"""Standard modes beside PX4's custom modes (autopilot/mavlink/standard_modes.py): AVAILABLE_MODES on
MAV_CMD_REQUEST_MESSAGE (param2 the index, 0 all), CURRENT_MODE, AVAILABLE_MODES_MONITOR and
MAV_CMD_DO_SET_STANDARD_MODE, in-process through the node's command function and packed and parsed
by pymavlink's development dialect; then over the wire from a pymavlink ground station (sitl)."""

from __future__ import annotations

import math
import socket
import time

import pytest
from pymavlink.dialects.v20 import development as dev

from autopilot.system.command_result import Result
from autopilot.mavlink import standard_modes
from autopilot.mavlink.commands import CommandContext, NodeServices, run_command
from autopilot.mavlink.telemetry import DEFAULT_RATES, Streams, Telemetry
from autopilot.system.modes import Mode, custom_mode
from trisitl_foundation import px4_modes
from trisitl.headless import SimulatedVehicle

N_MODES = 10
EXPECTED = {  # PX4's multicopter mapping (its standard_modes.hpp)
    "POSCTL": dev.MAV_STANDARD_MODE_POSITION_HOLD,
    "ALTCTL": dev.MAV_STANDARD_MODE_ALTITUDE_HOLD,
    "POSCTL_ORBIT": dev.MAV_STANDARD_MODE_ORBIT,
    "AUTO_RTL": dev.MAV_STANDARD_MODE_SAFE_RECOVERY,
    "AUTO_MISSION": dev.MAV_STANDARD_MODE_MISSION,
    "AUTO_LAND": dev.MAV_STANDARD_MODE_LAND,
    "AUTO_TAKEOFF": dev.MAV_STANDARD_MODE_TAKEOFF,
    "AUTO_LOITER": 0,
    "OFFBOARD": 0,
    "AUTO_FOLLOW_TARGET": 0,
}


def _roundtrip(msg):
    """``msg`` packed as the node packs it and parsed back by pymavlink's development dialect."""
    mav = dev.MAVLink(None, srcSystem=1, srcComponent=1)
    return mav.parse_char(msg.pack(mav))


def _services(v: SimulatedVehicle) -> NodeServices:
    streams = {name: Streams(rates) for name, rates in DEFAULT_RATES.items()}
    return NodeServices(v.stack, v.params, Telemetry(v.stack, 1), streams, lambda: None)


def _command(services, command, *p):
    p = tuple(p) + (0.0,) * (7 - len(p))
    return run_command(command, CommandContext(None, p, None, "gcs", services))


def test_available_modes_list_every_mode_with_its_standard_mode(airframe):
    v = SimulatedVehicle(airframe)
    s = _services(v)
    out = _command(s, dev.MAV_CMD_REQUEST_MESSAGE, dev.MAVLINK_MSG_ID_AVAILABLE_MODES, 0)
    assert out.result.ok and len(out.reply) == N_MODES
    modes = [_roundtrip(m) for m in out.reply]
    assert [m.mode_index for m in modes] == list(range(1, N_MODES + 1))
    assert all(m.number_modes == N_MODES for m in modes)
    got = {px4_modes.name(m.custom_mode): m.standard_mode for m in modes}
    assert got == EXPECTED
    names = {px4_modes.name(m.custom_mode): m.mode_name for m in modes}
    assert names["AUTO_LOITER"] == "Hold" and names["AUTO_FOLLOW_TARGET"] == "Follow Target"
    assert names["AUTO_MISSION"] == ""  # a standard mode carries no name (PX4)
    orbit = next(m for m in modes if m.standard_mode == dev.MAV_STANDARD_MODE_ORBIT)
    assert orbit.properties & dev.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE  # needs DO_ORBIT
    one = _command(s, dev.MAV_CMD_REQUEST_MESSAGE, dev.MAVLINK_MSG_ID_AVAILABLE_MODES, 3)
    assert len(one.reply) == 1 and _roundtrip(one.reply[0]).mode_index == 3
    past = _command(s, dev.MAV_CMD_REQUEST_MESSAGE, dev.MAVLINK_MSG_ID_AVAILABLE_MODES, N_MODES + 1)
    assert past.result.result is Result.DENIED and past.reply is None
    monitor = _command(s, dev.MAV_CMD_REQUEST_MESSAGE, dev.MAVLINK_MSG_ID_AVAILABLE_MODES_MONITOR)
    assert monitor.result.ok and _roundtrip(monitor.reply).seq == standard_modes.MODES_SEQ


def test_set_standard_mode_and_current_mode(airframe):
    v = SimulatedVehicle(airframe)
    v.run(0.2)
    s = _services(v)
    c = v.commander
    cm = _roundtrip(s.telemetry.builders["CURRENT_MODE"]())
    assert (cm.standard_mode, cm.custom_mode, cm.intended_custom_mode) == (
        0,
        custom_mode(Mode.HOLD),
        custom_mode(Mode.HOLD),
    )
    for std, mode in (
        (dev.MAV_STANDARD_MODE_ALTITUDE_HOLD, Mode.ALTCTL),
        (dev.MAV_STANDARD_MODE_POSITION_HOLD, Mode.POSCTL),
        (dev.MAV_STANDARD_MODE_TAKEOFF, Mode.TAKEOFF),
    ):
        assert _command(s, dev.MAV_CMD_DO_SET_STANDARD_MODE, std).result.ok
        assert c.mode is mode
        cm = _roundtrip(s.telemetry.builders["CURRENT_MODE"]())
        assert cm.standard_mode == std and cm.custom_mode == custom_mode(mode)
    for std in (dev.MAV_STANDARD_MODE_CRUISE, dev.MAV_STANDARD_MODE_NON_STANDARD, 99, math.nan):
        assert _command(s, dev.MAV_CMD_DO_SET_STANDARD_MODE, std).result.result is Result.UNSUPPORTED
    # the mode's own refusal still holds: Orbit without DO_ORBIT
    r = _command(s, dev.MAV_CMD_DO_SET_STANDARD_MODE, dev.MAV_STANDARD_MODE_ORBIT).result
    assert not r.ok and "DO_ORBIT" in r.reason and c.mode is Mode.TAKEOFF


class _Gcs:
    """A pymavlink ground station on a raw socket with the development dialect's parser (mavutil's
    dialect is process-wide; this leaves it alone)."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.5)
        self.mav = dev.MAVLink(None, srcSystem=255, srcComponent=190)
        self.peer = None

    def recv(self, kind: str, timeout: float = 20.0, cond=lambda m: True):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                data, self.peer = self.sock.recvfrom(65535)
            except socket.timeout:
                continue
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() == kind and cond(m):
                    return m
        raise AssertionError(f"no {kind} within {timeout} s")

    def command(self, cmd: int, *p):
        p = tuple(p) + (0.0,) * (7 - len(p))
        self.sock.sendto(self.mav.command_long_encode(0, 1, cmd, 0, *p).pack(self.mav), self.peer)
        return self.recv("COMMAND_ACK", cond=lambda m: m.command == cmd)

    def close(self):
        self.sock.close()


@pytest.mark.sitl
def test_standard_modes_over_the_wire(tmp_path):
    from sitl_helpers import SitlPair
    from trisitl_foundation.hil import ports_for

    pair = SitlPair(tmp_path)
    gcs = _Gcs(ports_for(pair.instance).gcs_own)
    pair.launch()
    try:
        gcs.recv("HEARTBEAT", timeout=30)
        cm = gcs.recv("CURRENT_MODE", timeout=30)  # streamed at 0.5 Hz
        assert cm.custom_mode == custom_mode(Mode.HOLD) and cm.standard_mode == 0
        ack = gcs.command(dev.MAV_CMD_REQUEST_MESSAGE, dev.MAVLINK_MSG_ID_AVAILABLE_MODES, 0)
        assert ack.result == dev.MAV_RESULT_ACCEPTED and ack.target_system == 255
        seen = {gcs.recv("AVAILABLE_MODES").mode_index for _ in range(N_MODES)}
        assert seen == set(range(1, N_MODES + 1))
        ack = gcs.command(dev.MAV_CMD_DO_SET_STANDARD_MODE, dev.MAV_STANDARD_MODE_ALTITUDE_HOLD)
        assert ack.result == dev.MAV_RESULT_ACCEPTED
        cm = gcs.recv("CURRENT_MODE", cond=lambda m: m.standard_mode == dev.MAV_STANDARD_MODE_ALTITUDE_HOLD)
        assert cm.custom_mode == custom_mode(Mode.ALTCTL)
        hb = gcs.recv("HEARTBEAT", cond=lambda m: m.custom_mode == custom_mode(Mode.ALTCTL))
        assert hb.custom_mode == px4_modes.custom_mode("ALTCTL")  # the PX4 custom mode, as before
        ack = gcs.command(dev.MAV_CMD_DO_SET_STANDARD_MODE, dev.MAV_STANDARD_MODE_CRUISE)
        assert ack.result == dev.MAV_RESULT_UNSUPPORTED
        # PLAY_TUNE (QGroundControl's, MAVSDK's tune plugin): taken without an answer, nothing broken
        gcs.sock.sendto(gcs.mav.play_tune_encode(0, 0, b"MFT240L8 O4aO5dc O4aO5dc", b"").pack(gcs.mav), gcs.peer)
        ack = gcs.command(dev.MAV_CMD_DO_SET_STANDARD_MODE, dev.MAV_STANDARD_MODE_POSITION_HOLD)
        assert ack.result == dev.MAV_RESULT_ACCEPTED
        texts = []
        gcs.recv("HEARTBEAT", cond=lambda m: m.custom_mode == custom_mode(Mode.POSCTL))
        try:
            gcs.recv("STATUSTEXT", timeout=2.0, cond=lambda m: texts.append(m.text) or "error" in m.text)
            raise AssertionError(f"the vehicle complained: {texts}")
        except AssertionError as exc:
            assert "no STATUSTEXT" in str(exc), exc
    finally:
        gcs.close()
        pair.stop()


def test_play_tune_is_taken_without_an_answer():
    """PLAY_TUNE has no answer: the handler keeps the tune and sends nothing (the links here have no
    way to send)."""
    from autopilot.mavlink.tunes import TuneInput

    class Links:
        def __init__(self):
            self.routes = {}

        def route(self, kind, handler, addressed=True):
            self.routes[kind] = handler

    links = Links()
    tunes = TuneInput(links)
    tunes.register()
    msg = _roundtrip(dev.MAVLink_play_tune_message(1, 1, b"MFT240L8 O4aO5dc", b"O4aO5dc"))
    links.routes["PLAY_TUNE"](msg, None)
    assert tunes.last == "MFT240L8 O4aO5dcO4aO5dc"
