"""Fuzzing the vehicle's MAVLink inputs (docs/safety.md, "Fuzzing").

:class:`FrameFuzzer` makes, from a seeded ``numpy.random.Generator``:

- messages of every class of pymavlink's common dialect, every field filled
  with values that break careless code: NaN, +-inf, the extremes of its type,
  denormals, PX4's magic numbers, random enum values (valid ones and not),
  random bitmasks, arrays, strings of arbitrary bytes; target system the
  vehicle's, 0 (broadcast) or random; packed by pymavlink (never by hand);
- datagrams: one or several such frames, and frames truncated, bit-flipped,
  re-checksummed with a wrong payload length or header flags, and raw random
  bytes.

The messages the vehicle handles (``focus``: the message types it routes;
``commands``: the MAV_CMDs it implements; ``param_names``: its parameters)
are drawn more often than the rest, so that a run spends its frames where
the code is. This module imports only the foundations and numpy; the
in-process harness (the node's handlers around a SimulatedVehicle) is
tests/test_fuzz.py's, the over-the-wire campaign is :func:`main`
(``python3 -m trisitl.fuzz``).
"""

from __future__ import annotations

import math
import struct
import time
from dataclasses import dataclass, field

import numpy as np

from trisitl_foundation import px4_modes
from trisitl_foundation.mavlink_io import mavlink, parse_robust

FLOAT_MAX = struct.unpack("<f", struct.pack("<I", 0x7F7FFFFF))[0]
FLOAT_TINY = struct.unpack("<f", struct.pack("<I", 0x00000001))[0]  # the smallest denormal
DOUBLE_MAX = 1.7976931348623157e308
FORCE_CODE = 21196  # PX4's force arm/disarm magic (MAV_CMD_COMPONENT_ARM_DISARM param2)
SPECIAL_FLOATS = (
    math.nan,
    math.inf,
    -math.inf,
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    2.0,
    4.0,
    10.0,
    -10.0,
    1e6,
    -1e6,
    FLOAT_TINY,
    -FLOAT_TINY,
    1e-38,
    float(FORCE_CODE),
    2989.0,
    100.0,
    1e9,
    -1e9,
)
INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
    "uint8_t_mavlink_version": (0, 2**8 - 1),
}
TARGET_FIELDS = ("target_system", "target")  # MANUAL_CONTROL names its vehicle in ``target``
ALL_CLASSES = tuple(mavlink.mavlink_map[i] for i in sorted(mavlink.mavlink_map))
PLAUSIBLE = ("SET_MODE", "COMMAND_LONG", "COMMAND_INT")
PX4_MODES = tuple(px4_modes.MODES.values())
DATAGRAM_KINDS = ("frame", "frames", "truncated", "bitflip", "relength", "flags", "random")
DATAGRAM_WEIGHTS = (0.55, 0.08, 0.1, 0.1, 0.07, 0.03, 0.07)


@dataclass
class FuzzStats:
    """What a fuzzer made: messages per type, datagrams per kind."""

    messages: dict[str, int] = field(default_factory=dict)
    datagrams: dict[str, int] = field(default_factory=dict)

    def count(self, table: dict, key: str) -> None:
        table[key] = table.get(key, 0) + 1


class FrameFuzzer:
    """Random MAVLink 2 messages and datagrams for a vehicle of system id ``target_system``.

    ``focus`` (message type names), ``commands`` (MAV_CMD numbers) and ``param_names`` are
    drawn with probability ``focus_share``, ``command_share`` and ``param_share`` (else any
    message, any MAV_CMD value, any string). ``force_disarm=False`` turns PX4's force code in a
    disarm (ARM_DISARM param1 0, param2 21196) into 21195, one off it, and a flight termination
    (DO_FLIGHTTERMINATION param1 > 0.5, or NaN) into 0.5: a run that must keep the vehicle in the air
    still tries the nearest miss."""

    def __init__(
        self,
        seed: int = 0,
        target_system: int = 1,
        target_component: int = 1,
        focus=(),
        commands=(),
        param_names=(),
        focus_share: float = 0.6,
        command_share: float = 0.7,
        param_share: float = 0.5,
        force_disarm: bool = True,
        exclude=(),
        plausible_share: float = 0.5,
    ):
        self.rng = np.random.default_rng(seed)
        self.target_system = target_system
        self.target_component = target_component
        excluded = set(exclude)
        self.classes = tuple(c for c in ALL_CLASSES if c.msgname not in excluded)
        by_name = {c.msgname: c for c in self.classes}
        self.focus = tuple(by_name[n] for n in focus if n in by_name)
        self.commands = tuple(int(c) for c in commands)
        self.param_names = tuple(n.encode() if isinstance(n, str) else n for n in param_names)
        self.focus_share = focus_share if self.focus else 0.0
        self.command_share = command_share if self.commands else 0.0
        self.param_share = param_share if self.param_names else 0.0
        self.force_disarm = force_disarm
        self.plausible_share = plausible_share
        self.mav = mavlink.MAVLink(None, 255, 190)
        self.signed_mav = mavlink.MAVLink(None, 255, 190)
        self.signed_mav.signing.sign_outgoing = True
        self.stats = FuzzStats()
        self._enum_values = {
            name: np.array(sorted(v for v in entries if not _is_enum_end(name, v)), dtype=object)
            for name, entries in mavlink.enums.items()
        }
        self._layouts: dict = {}

    # ------------------------------------------------------------- values
    def _float(self, double: bool = False) -> float:
        r = self.rng.random()
        if r < 0.45:
            return SPECIAL_FLOATS[self.rng.integers(len(SPECIAL_FLOATS))]
        if r < 0.5:
            big = DOUBLE_MAX if double else FLOAT_MAX
            return big if self.rng.random() < 0.5 else -big
        return float(self.rng.normal() * 10.0 ** self.rng.integers(-3, 8))

    def _int(self, ftype: str) -> int:
        lo, hi = INT_RANGES[ftype]
        r = self.rng.random()
        if r < 0.3:
            pool = (lo, hi, 0, 1, hi - 1, lo + 1) + ((-1,) if lo < 0 else ())
            return int(pool[self.rng.integers(len(pool))])
        if r < 0.6:
            return int(min(hi, max(lo, self.rng.integers(-3, 300))))  # type: ignore[arg-type]  # (ints and a numpy int)
        return int(self.rng.integers(lo, hi, endpoint=True, dtype=np.uint64 if lo == 0 and hi > 2**63 else np.int64))

    def _enum(self, name: str, ftype: str, bitmask: bool) -> int:
        values = self._enum_values.get(name)
        if values is None or len(values) == 0 or self.rng.random() < 0.2:
            return self._int(ftype)
        lo, hi = INT_RANGES[ftype]
        if bitmask:
            v = 0
            for _ in range(int(self.rng.integers(0, 4))):
                v |= int(values[self.rng.integers(len(values))])
            return min(hi, v)
        v = int(values[self.rng.integers(len(values))])
        return v if lo <= v <= hi else self._int(ftype)

    def _string(self, length: int, param_id: bool) -> bytes:
        if param_id and self.rng.random() < self.param_share:
            name = self.param_names[self.rng.integers(len(self.param_names))]
            if self.rng.random() < 0.1:  # a near miss: one byte changed
                i = int(self.rng.integers(len(name)))
                name = name[:i] + bytes((int(self.rng.integers(256)),)) + name[i + 1 :]
            return name[:length]
        n = int(self.rng.integers(0, length + 1))
        if self.rng.random() < 0.5:
            return bytes(self.rng.integers(32, 127, n, dtype=np.uint8))
        return bytes(self.rng.integers(0, 256, n, dtype=np.uint8))

    def _target(self, ftype: str, ours: int) -> int:
        r = self.rng.random()
        if r < 0.55:
            return ours
        if r < 0.8:
            return 0
        return self._int(ftype)

    def _layout(self, cls) -> list:
        """(name, type, array length, enum, bitmask) per constructor argument, worked out once per class."""
        out = self._layouts.get(cls)
        if out is None:
            lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
            displays = getattr(cls, "fielddisplays_by_name", {})
            out = [
                (name, ftype, lengths[name], cls.fieldenums_by_name.get(name), displays.get(name) == "bitmask")
                for name, ftype in zip(cls.fieldnames, cls.fieldtypes)
            ]
            self._layouts[cls] = out
        return out

    def _value(self, name: str, ftype: str, enum, bitmask: bool):
        if name in TARGET_FIELDS:
            return self._target(ftype, self.target_system)
        if name == "target_component":
            return self._target(ftype, self.target_component)
        if ftype in ("float", "double"):
            return self._float(ftype == "double")
        if name == "command" and enum == "MAV_CMD" and self.rng.random() < self.command_share:
            return self.commands[self.rng.integers(len(self.commands))]
        if enum is not None:
            return self._enum(enum, ftype, bitmask)
        return self._int(ftype)

    # ----------------------------------------------------------- messages
    def message_class(self):
        if self.focus and self.rng.random() < self.focus_share:
            return self.focus[self.rng.integers(len(self.focus))]
        return self.classes[self.rng.integers(len(self.classes))]

    def message(self, cls=None) -> mavlink.MAVLink_message:
        """One message of ``cls`` (default: a random class), every field random."""
        cls = cls or self.message_class()
        args: list = []
        for name, ftype, n, enum, bitmask in self._layout(cls):
            if ftype == "char":
                args.append(self._string(max(1, n), name == "param_id"))
            elif n:
                args.append([self._value(name, ftype, enum, bitmask) for _ in range(n)])
            else:
                args.append(self._value(name, ftype, enum, bitmask))
        msg = cls(*args)
        if cls.msgname in PLAUSIBLE and self.rng.random() < self.plausible_share:
            self._plausible(msg)
        if cls.msgname in ("COMMAND_LONG", "COMMAND_INT") and not self.force_disarm:
            if msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and _is_force(msg.param2):
                msg.param2 = float(FORCE_CODE - 1)
            elif msg.command == mavlink.MAV_CMD_DO_FLIGHTTERMINATION and not msg.param1 <= 0.5:
                msg.param1 = 0.5  # the other way PX4 stops the motors in the air on purpose: the nearest miss
        self.stats.count(self.stats.messages, cls.msgname)
        return msg

    def _plausible(self, msg) -> None:
        """Some fields made what a ground station would send (a real PX4 mode, arm 0 or 1), the rest left
        random: random bits alone would almost never change a mode."""
        rng = self.rng
        main, sub = PX4_MODES[rng.integers(len(PX4_MODES))]
        if msg.msgname == "SET_MODE":
            msg.base_mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | int(rng.integers(0, 256)) & 0xFE
            msg.custom_mode = px4_modes.encode(main, sub)
        elif msg.command == mavlink.MAV_CMD_DO_SET_MODE:
            msg.param1, msg.param2, msg.param3 = (
                float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                float(main),
                float(sub),
            )
        elif msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            msg.param1 = float(rng.integers(0, 2))

    def pack(self, msg) -> bytes:
        """``msg`` packed by pymavlink from a random sender (system, component, sequence): a MAVLink 2 frame,
        one in ten MAVLink 1 (ids below 256), one in twenty signed with a random key."""
        rng = self.rng
        r = rng.random()
        signed = r < 0.05
        mav = self.signed_mav if signed else self.mav
        mav.srcSystem = int(rng.integers(0, 256))
        mav.srcComponent = int(rng.integers(0, 256))
        mav.seq = int(rng.integers(0, 256))
        if signed:
            mav.signing.secret_key = bytes(rng.integers(0, 256, 32, dtype=np.uint8))
            mav.signing.link_id = int(rng.integers(0, 256))
            mav.signing.timestamp = int(rng.integers(0, 2**48))
        return msg.pack(mav, force_mavlink1=r > 0.9 and msg.get_msgId() < 256)

    # ---------------------------------------------------------- datagrams
    def datagram(self) -> bytes:
        kind = DATAGRAM_KINDS[int(self.rng.choice(len(DATAGRAM_KINDS), p=DATAGRAM_WEIGHTS))]
        self.stats.count(self.stats.datagrams, kind)
        rng = self.rng
        if kind == "random":
            return bytes(rng.integers(0, 256, int(rng.integers(0, 300)), dtype=np.uint8))
        if kind == "frames":
            return b"".join(self.pack(self.message()) for _ in range(int(rng.integers(2, 6))))
        frame = bytearray(self.pack(self.message()))
        if kind == "frame":
            return bytes(frame)
        if kind == "truncated":
            return bytes(frame[: int(rng.integers(0, len(frame)))])
        if kind == "bitflip":
            for _ in range(int(rng.integers(1, 4))):
                i = int(rng.integers(len(frame)))
                frame[i] ^= 1 << int(rng.integers(8))
            return bytes(frame)
        if frame[0] != 0xFD:  # MAVLink 1: as it is
            return bytes(frame)
        if kind == "relength":  # a CRC-valid frame whose payload is longer or shorter than the message's
            payload = frame[10 : 10 + frame[1]]
            if rng.random() < 0.5 and payload:
                payload = payload[: int(rng.integers(0, len(payload)))]
            else:
                payload = payload + bytes(rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8))
            payload = payload[:255]
            return _recrc(frame[:10], payload)
        # "flags": incompatibility / compatibility flags set at random, the CRC made right again
        frame[2] = int(rng.integers(0, 256))
        frame[3] = int(rng.integers(0, 256))
        return _recrc(frame[:10], frame[10 : 10 + frame[1]])


def _recrc(header: bytearray, payload: bytes | bytearray) -> bytes:
    """A frame with ``header``'s fields, ``payload`` (its length byte set) and the CRC pymavlink computes for
    its message id (CRC extra included): a frame that passes the checksum and breaks something else."""
    header = bytearray(header)
    header[1] = len(payload)
    msgid = header[7] | header[8] << 8 | header[9] << 16
    cls = mavlink.mavlink_map.get(msgid)
    body = bytes(header[1:]) + bytes(payload)
    crc = mavlink.x25crc(body + (bytes((cls.crc_extra,)) if cls is not None else b"")).crc
    return bytes(header) + bytes(payload) + struct.pack("<H", crc)


def _is_enum_end(name: str, value: int) -> bool:
    entry = mavlink.enums[name].get(value)
    return entry is not None and entry.name.endswith("_ENUM_END")


def _is_force(v: float) -> bool:
    return math.isfinite(v) and int(round(v)) == FORCE_CODE


def possibly_valid_param_set(ranges: dict, system_id: int, msg) -> bool:
    """Whether a PARAM_SET might be accepted: addressed to ``system_id`` (or 0), a name of ``ranges``
    (name -> (minimum, maximum)) and its float, or the int32 in its bytes (PX4's encoding), within the
    range. A fuzz run that must keep the vehicle flying withholds these (a valid random gain is still a
    valid input); every other PARAM_SET must change nothing."""
    if msg.get_type() != "PARAM_SET" or msg.target_system not in (0, system_id):
        return False
    r = ranges.get(msg.param_id.split("\x00", 1)[0])
    if r is None:
        return False
    v = msg.param_value
    as_int = struct.unpack("<i", struct.pack("<f", v))[0]
    return any(r[0] <= c <= r[1] for c in ((v, as_int) if math.isfinite(v) else (as_int,)))


def withheld(ranges: dict, system_id: int, msg) -> bool:
    """What a fuzz run that must keep the vehicle as it is does not send: a PARAM_SET that might be
    valid, and a SETUP_SIGNING for this vehicle (with no key set the first one is accepted unsigned, as
    PX4 does: a random key would lock every later unsigned frame out, a valid input that ends the run)."""
    if msg.get_type() == "SETUP_SIGNING":
        return msg.target_system in (0, system_id)
    return possibly_valid_param_set(ranges, system_id, msg)


# ================================================================ over the wire
PORTS = ("gcs", "api", "plant")
COMMANDING = (
    "COMMAND_LONG",
    "COMMAND_INT",
    "SET_MODE",
    "MANUAL_CONTROL",
    "SET_POSITION_TARGET_LOCAL_NED",
    "SET_POSITION_TARGET_GLOBAL_INT",
    "SET_ATTITUDE_TARGET",
)  # what flies the vehicle


@dataclass
class CampaignReport:
    """What a campaign sent and saw. ``refused``: the refusals the fuzz senders got (COMMAND_ACK and
    MISSION_ACK results other than accepted, by name); ``said``: the STATUSTEXTs they got (refusals'
    reasons and what every peer hears), by their first two words."""

    seed: int
    sent: dict[str, int] = field(default_factory=dict)  # datagrams per port
    seconds: float = 0.0  # wall
    sim_seconds: float = 0.0  # plant time flown meanwhile
    alive: bool = True
    peak_tilt: float = 0.0  # deg, from ATTITUDE
    min_height: float = math.inf  # m above home while armed in the air (GLOBAL_POSITION_INT.relative_alt)
    disarmed_in_air: int = 0
    modes: set = field(default_factory=set)
    refused: dict[str, int] = field(default_factory=dict)
    said: dict[str, int] = field(default_factory=dict)
    replies: int = 0  # datagrams the vehicle sent the fuzz senders (answers and the telemetry every peer gets)
    handler_errors: list = field(default_factory=list)  # "error handling ..." STATUSTEXTs: a handler raised

    @property
    def frames(self) -> int:
        return sum(self.sent.values())

    @property
    def rate(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0

    def lines(self) -> list[str]:
        top = sorted(self.refused.items(), key=lambda kv: -kv[1])
        said = sorted(self.said.items(), key=lambda kv: -kv[1])[:8]
        return [
            f"seed {self.seed}: {self.frames} datagrams in {self.seconds:.1f} s ({self.rate:.0f}/s), "
            f"{self.sim_seconds:.1f} s of flight; per port {self.sent}",
            f"process alive: {self.alive}; handler errors: {len(self.handler_errors)} {self.handler_errors[:3]}",
            f"peak tilt {self.peak_tilt:.1f} deg, lowest {self.min_height:.1f} m above home in the air, "
            f"disarmed in the air {self.disarmed_in_air} times, modes {sorted(self.modes)}",
            f"{self.replies} datagrams back to the fuzz senders; refused: {top}; said: {said}",
        ]


class _Watcher:
    """Reads the monitoring ground station's messages (non-blocking) into a report."""

    def __init__(self, vehicle, report: CampaignReport, system_id: int):
        self.v = vehicle
        self.r = report
        self.system_id = system_id
        self.armed: bool | None = None
        self.in_air = False
        self.time = None
        self.hello_sent = -math.inf

    def drain(self) -> None:
        """What came; and a HEARTBEAT once a second of wall time, as every ground station sends (the
        vehicle forgets a peer silent for 10 s, docs/sitl.md)."""
        v, r = self.v, self.r
        now = time.monotonic()
        if now - self.hello_sent >= 1.0:
            self.hello_sent = now
            v.hello()
        while True:
            m = v.master.recv_match(blocking=False)
            if m is None:
                return
            if m.get_type() == "BAD_DATA" or m.get_srcSystem() != self.system_id:
                continue
            v._record(m)
            t = m.get_type()
            if t == "ATTITUDE":
                self.time = m.time_boot_ms * 1e-3
                c = math.cos(m.roll) * math.cos(m.pitch)
                r.peak_tilt = max(r.peak_tilt, math.degrees(math.acos(max(-1.0, min(1.0, c)))))
            elif t == "GLOBAL_POSITION_INT":
                h = m.relative_alt * 1e-3
                self.in_air = h > 0.5
                if self.armed and self.in_air:
                    r.min_height = min(r.min_height, h)
            elif t == "HEARTBEAT" and m.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
                armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                if self.armed and not armed and self.in_air:
                    r.disarmed_in_air += 1
                self.armed = armed
                r.modes.add(px4_modes.name(m.custom_mode))
            elif t == "STATUSTEXT" and v.statustexts and v.statustexts[-1].startswith("error handling"):
                r.handler_errors.append(v.statustexts[-1])


ANSWERS = frozenset(
    (mavlink.MAVLINK_MSG_ID_COMMAND_ACK, mavlink.MAVLINK_MSG_ID_MISSION_ACK, mavlink.MAVLINK_MSG_ID_STATUSTEXT)
)


def _note_reply(report: CampaignReport, m) -> None:
    t = m.get_type()
    if t == "COMMAND_ACK" and m.result != mavlink.MAV_RESULT_ACCEPTED:
        entry = mavlink.enums["MAV_RESULT"].get(m.result)
        key = f"COMMAND_ACK {entry.name if entry else m.result}"
    elif t == "MISSION_ACK" and m.type != mavlink.MAV_MISSION_ACCEPTED:
        entry = mavlink.enums["MAV_MISSION_RESULT"].get(m.type)
        key = f"MISSION_ACK {entry.name if entry else m.type}"
    elif t == "STATUSTEXT":
        key = " ".join(str(m.text).split()[:2])
        report.said[key] = report.said.get(key, 0) + 1
        return
    else:
        return
    report.refused[key] = report.refused.get(key, 0) + 1


def _messages(parser, data: bytes) -> list:
    """The messages pymavlink's robust parser finds in one datagram."""
    return [m for m in parse_robust(parser, data) if m.get_type() != "BAD_DATA"]


def run_campaign(
    sitl,
    frames: int,
    seed: int = 0,
    ports=PORTS,
    fuzzer: FrameFuzzer | None = None,
    burst: int = 100,
    progress=None,
    accept=None,
    max_seconds: float = math.inf,
) -> CampaignReport:
    """Send ``frames`` fuzzed datagrams, round-robin over ``ports`` (the vehicle's GCS and API sockets,
    the plant's port), in bursts of ``burst`` per port with the monitoring ground station (``sitl.vehicle``)
    read between them; the fuzz senders' replies are read and counted. ``accept(msg)``: a message the
    fuzzer made is sent only if it says so (e.g. no possibly valid PARAM_SET); ``progress(report)`` after
    every burst. Stops early when the vehicle's process exits, or after ``max_seconds`` of wall time."""
    import socket

    p = sitl.ports
    addrs = {"gcs": ("127.0.0.1", p.gcs_local), "api": ("127.0.0.1", p.api_local), "plant": ("127.0.0.1", p.plant)}
    fz = fuzzer or FrameFuzzer(seed, sitl.system_id, 1)
    report = CampaignReport(seed, {name: 0 for name in ports})
    socks = {}
    for name in ports:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        socks[name] = s
    parser = mavlink.MAVLink(None, 0, 0)
    parser.robust_parsing = True
    watcher = _Watcher(sitl.vehicle, report, sitl.system_id)
    watcher.drain()
    t_sim0 = watcher.time
    t0 = time.monotonic()
    try:
        left = frames
        while left > 0 and report.alive and time.monotonic() - t0 < max_seconds:
            for name in ports:
                s, addr = socks[name], addrs[name]
                for _ in range(min(burst, left)):
                    data = fz.datagram()
                    if accept is not None:
                        while not all(accept(m) for m in _messages(parser, data)):
                            data = fz.datagram()
                    try:
                        s.sendto(data, addr)
                    except OSError:
                        pass  # a full buffer: UDP
                    report.sent[name] += 1
                    left -= 1
                while True:
                    try:
                        data, _ = s.recvfrom(65535)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        continue
                    report.replies += 1
                    if len(data) > 10 and data[0] == 0xFD and data[7] in ANSWERS and not data[8] and not data[9]:
                        for m in _messages(parser, data):  # only the answers are decoded (telemetry comes too)
                            _note_reply(report, m)
                watcher.drain()
            report.alive = sitl.alive()
            if progress is not None:
                progress(report)
    finally:
        for s in socks.values():
            s.close()
        report.seconds = time.monotonic() - t0
    end = time.monotonic() + 0.5
    while time.monotonic() < end:  # what the vehicle said last
        watcher.drain()
        time.sleep(0.01)
    if t_sim0 is not None and watcher.time is not None:
        report.sim_seconds = watcher.time - t_sim0
    report.alive = sitl.alive()
    return report


def health_check(sitl, name: str = "MPC_XY_VEL_MAX", timeout: float = 10.0) -> float:
    """The vehicle still answers after a campaign: a HEARTBEAT, then a PARAM_REQUEST_READ; the value."""
    v = sitl.vehicle
    if v.recv("HEARTBEAT", timeout, lambda m: m.get_srcSystem() == sitl.system_id) is None:
        raise RuntimeError("no HEARTBEAT after the campaign")
    return v.param_get(name, timeout / 3)


def tracebacks(text: str) -> list[str]:
    """The lines of a process's output that start a Python traceback."""
    return [line for line in text.splitlines() if line.startswith("Traceback") or "Error:" in line[:40]]


def _stop(signum, _frame):
    raise SystemExit(128 + signum)


def main(argv=None) -> int:
    """``python3 -m trisitl.fuzz``: a campaign against a SITL pair hovering at 10 m (docs/safety.md)."""
    import argparse
    import json
    import signal
    import tempfile
    from pathlib import Path

    from trisitl.testing import Sitl

    ap = argparse.ArgumentParser(prog="python3 -m trisitl.fuzz", description=main.__doc__)
    ap.add_argument("--frames", type=int, default=1_000_000, help="datagrams in all (default 1000000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ports", default="gcs,api,plant", help="comma-separated: gcs, api, plant (default all)")
    ap.add_argument(
        "--no-commands", action="store_true", help=f"leave out what flies the vehicle ({', '.join(COMMANDING)})"
    )
    ap.add_argument("--altitude", type=float, default=10.0, help="hover height above home, m (default 10)")
    ap.add_argument(
        "--max-seconds",
        type=float,
        default=math.inf,
        metavar="S",
        help="stop sending after S s of wall time (the report says how many went)",
    )
    ap.add_argument("--report-every", type=int, default=50_000, metavar="N", help="a progress line every N datagrams")
    ap.add_argument("--json", metavar="FILE", help="write the report as JSON here")
    ap.add_argument("--workdir", metavar="DIR", help="where the pair's logs and state go (default: a temporary one)")
    args = ap.parse_args(argv)
    ports = tuple(p.strip() for p in args.ports.split(",") if p.strip())
    bad = [p for p in ports if p not in PORTS]
    if bad:
        ap.error(f"unknown port {bad[0]!r} (gcs, api, plant)")

    from autopilot.mavlink.commands import COMMANDS
    from autopilot.system.params import ParamStore

    params = ParamStore(1.0)
    ranges = {d.name: (d.minimum, d.maximum) for d in params.defs}
    workdir = Path(args.workdir or tempfile.mkdtemp(prefix="trisitl-fuzz-"))
    for sig in (signal.SIGTERM, signal.SIGINT):  # stop the pair on the way out, also in the background
        signal.signal(sig, _stop)
    sitl = Sitl(workdir, startup_timeout=90).start()
    try:
        sitl.gcs.takeoff_to(args.altitude, timeout=120)  # type: ignore[union-attr]  # (started)
        fz = FrameFuzzer(
            args.seed,
            sitl.system_id,
            1,
            focus=FOCUS,
            commands=tuple(COMMANDS),
            param_names=params.names(),
            force_disarm=False,
            exclude=COMMANDING if args.no_commands else (),
        )
        marks = [0]
        t0 = time.monotonic()

        def progress(r):
            if r.frames - marks[0] >= args.report_every:
                marks[0] = r.frames
                print(
                    f"{r.frames} datagrams, {r.frames / max(1e-9, time.monotonic() - t0):.0f}/s, peak tilt "
                    f"{r.peak_tilt:.1f} deg, disarmed in the air {r.disarmed_in_air}, alive {r.alive}",
                    flush=True,
                )

        report = run_campaign(
            sitl,
            args.frames,
            args.seed,
            ports,
            fz,
            progress=progress,
            accept=lambda m: not withheld(ranges, sitl.system_id, m),
            max_seconds=args.max_seconds,
        )
        answered = None
        try:
            answered = health_check(sitl)
        except Exception as exc:  # the report says it
            print(f"health check failed: {exc}")
    finally:
        out = sitl.stop()
    errors = tracebacks(out)
    for line in report.lines():
        print(line)
    print(f"answers afterwards: {answered is not None}; tracebacks in the pair's output: {len(errors)}")
    for line in errors[:5]:
        print("  " + line)
    if args.json:
        data = {k: (sorted(v) if isinstance(v, set) else v) for k, v in report.__dict__.items()}
        data.update(frames=report.frames, rate=report.rate, answered=answered is not None, tracebacks=errors)
        Path(args.json).write_text(json.dumps(data, indent=1, default=str))
    ok = report.alive and answered is not None and not errors and not report.handler_errors
    return 0 if ok else 1


# the message types the autopilot routes (autopilot/mavlink/node.py and its handlers), drawn more often
FOCUS = (
    "HEARTBEAT",
    "TIMESYNC",
    "COMMAND_LONG",
    "COMMAND_INT",
    "SET_MODE",
    "PARAM_REQUEST_LIST",
    "PARAM_REQUEST_READ",
    "PARAM_SET",
    "SET_POSITION_TARGET_LOCAL_NED",
    "SET_POSITION_TARGET_GLOBAL_INT",
    "SET_ATTITUDE_TARGET",
    "MANUAL_CONTROL",
    "MISSION_COUNT",
    "MISSION_ITEM_INT",
    "MISSION_ITEM",
    "MISSION_REQUEST_LIST",
    "MISSION_REQUEST_INT",
    "MISSION_REQUEST",
    "MISSION_CLEAR_ALL",
    "MISSION_SET_CURRENT",
    "LOG_REQUEST_LIST",
    "LOG_REQUEST_DATA",
    "LOG_REQUEST_END",
    "LOG_ERASE",
    "FILE_TRANSFER_PROTOCOL",
    "HIL_SENSOR",
    "HIL_GPS",
    "HIL_STATE_QUATERNION",
    "HIL_ACTUATOR_CONTROLS",
)


if __name__ == "__main__":
    raise SystemExit(main())
