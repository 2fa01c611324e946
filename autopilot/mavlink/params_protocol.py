"""The MAVLink parameter protocol: PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET -> PARAM_VALUE.

INT32 parameters travel in PX4's bytewise encoding (the int's four bytes in
the float field, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); a PARAM_SET
from a client that C-casts instead is recognised when the bytewise reading is
out of range and the float is a whole number.
"""

from __future__ import annotations

import math
import struct

from trisitl_foundation.mavlink_io import mavlink

from autopilot.system.events import WARNING
from autopilot.mavlink.ftp import crc32_px4
from autopilot.mavlink.gcs_links import GcsLinks, Peer
from autopilot.system.params import INT32, ParamError, ParamStore

INT_TYPES = (
    mavlink.MAV_PARAM_TYPE_INT32,
    mavlink.MAV_PARAM_TYPE_UINT32,
    mavlink.MAV_PARAM_TYPE_INT16,
    mavlink.MAV_PARAM_TYPE_UINT16,
    mavlink.MAV_PARAM_TYPE_INT8,
    mavlink.MAV_PARAM_TYPE_UINT8,
)


def int32_to_float_bytes(value: int) -> float:
    """PX4's bytewise parameter encoding: an int32 sent in a float's bytes."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def float_bytes_to_int32(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


def param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]


def decode_param(d, value: float, ptype: int) -> float:
    """A PARAM_SET's value for definition ``d``; ParamError when the type does not match."""
    if d.kind == INT32:
        if ptype not in INT_TYPES:
            raise ParamError(f"{d.name} is INT32, got type {ptype}")
        as_bytes = float_bytes_to_int32(value)  # PX4 bytewise encoding
        if d.minimum <= as_bytes <= d.maximum:
            return float(as_bytes)
        if math.isfinite(value) and value == int(value):  # a client that C-casts
            return float(value)
        return float(as_bytes)
    if ptype != mavlink.MAV_PARAM_TYPE_REAL32:
        raise ParamError(f"{d.name} is REAL32, got type {ptype}")
    return value


HASH_CHECK = "_HASH_CHECK"  # PX4's pseudo-parameter: a hash of every value, for a ground station's cache
NO_INDEX = 65535  # param_index -1 on the wire (uint16)


def param_hash(params: ParamStore) -> int:
    """PX4's ``param_hash_check()``, which QGroundControl compares with its cache's: CRC-32 (PX4's: reflected
    0xEDB88320, from 0, no final inversion) over every parameter in name order, its name's bytes then its
    value's four (int32 or float32, little-endian)."""

    def chunks():
        for name in sorted(params.names()):
            v = params[name]
            yield name.encode()
            yield struct.pack("<i", int(v)) if params.definition(name).kind == INT32 else struct.pack("<f", v)

    return crc32_px4(chunks())


_RAW_PARAM_VALUE = struct.Struct("<IHH16sB")  # PARAM_VALUE's wire layout with the value as its four raw bytes


class HashValue(mavlink.MAVLink_param_value_message):
    """PARAM_VALUE ``_HASH_CHECK`` packed from the hash's bits: a float round trip would turn a hash whose
    bits read as a signalling NaN (1 in 512) into a quiet one, and QGroundControl's compare would miss."""

    def __init__(self, hash_bits: int, count: int):
        super().__init__(
            HASH_CHECK.encode(),
            struct.unpack("<f", struct.pack("<I", hash_bits))[0],
            mavlink.MAV_PARAM_TYPE_UINT32,
            count,
            NO_INDEX,
        )
        self.hash_bits = hash_bits

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(
            mav,
            self.crc_extra,
            _RAW_PARAM_VALUE.pack(
                self.hash_bits, self.param_count, self.param_index, self._param_id_raw, self.param_type
            ),
            force_mavlink1=force_mavlink1,
        )


class ParamsProtocol:
    def __init__(self, params: ParamStore, links: GcsLinks, log):
        self.params = params
        self.links = links
        self.log = log
        self._setting = False  # a PARAM_SET is being handled: its change is announced after the reply
        self._set_changed = False  # the PARAM_SET being handled changed the value

    def register(self) -> None:
        self.links.route("PARAM_REQUEST_LIST", self.on_request_list)
        self.links.route("PARAM_REQUEST_READ", self.on_request_read)
        self.links.route("PARAM_SET", self.on_set)

    def param_value(self, name: str):
        params = self.params
        d = params.definition(name)
        v = params[name]
        if d.kind == INT32:
            return mavlink.MAVLink_param_value_message(
                name.encode(),
                int32_to_float_bytes(int(v)),
                mavlink.MAV_PARAM_TYPE_INT32,
                len(params),
                params.index[name],
            )
        return mavlink.MAVLink_param_value_message(
            name.encode(), v, mavlink.MAV_PARAM_TYPE_REAL32, len(params), params.index[name]
        )

    def hash_value(self):
        return HashValue(param_hash(self.params), len(self.params))

    def on_request_list(self, msg, peer: Peer) -> None:
        """As PX4: _HASH_CHECK first (index -1: MAVSDK and MAVProxy skip it; QGroundControl loads its cache when
        the hash matches), then every parameter."""
        self.links.reply(peer, self.hash_value())
        for name in self.params.names():
            self.links.reply(peer, self.param_value(name))

    def on_request_read(self, msg, peer: Peer) -> None:
        if msg.param_index >= 0:
            names = self.params.names()
            if msg.param_index >= len(names):
                self.links.say_to(peer, WARNING, f"Param index {msg.param_index} out of range")
                return
            name = names[msg.param_index]
        else:
            name = param_name(msg.param_id)
            if name == HASH_CHECK:
                self.links.reply(peer, self.hash_value())
                return
            if name not in self.params.index:
                self.links.say_to(peer, WARNING, f"Unknown parameter {name}")
                return
        self.links.reply(peer, self.param_value(name))

    def on_set(self, msg, peer: Peer) -> None:
        name = param_name(msg.param_id)
        if name == HASH_CHECK:  # QGroundControl's "my cache matched": PX4 stops the list stream; ours is sent
            return
        if name not in self.params.index:
            self.links.say_to(peer, WARNING, f"Param set: unknown parameter {name}")
            return
        self._setting, self._set_changed = True, False
        try:
            self.params.set(name, decode_param(self.params.definition(name), msg.param_value, msg.param_type))
        except ParamError as exc:
            self.links.say_to(peer, WARNING, f"Param refused: {exc}")
            self.log(f"refused PARAM_SET: {exc}")
        finally:
            self._setting = False
        self.links.reply(peer, self.param_value(name))  # new value, or the old one when refused
        if self._set_changed:  # then announced as any change, the sender's link among them (two to the sender)
            self.links.broadcast(self.param_value(name))

    def changed(self, name: str) -> None:
        """A parameter changed, whoever changed it (a ground station's PARAM_SET, the vehicle itself as
        CAL_BARO0_OFF by the baro calibration): its PARAM_VALUE to every link, as PX4's parameter manager sends
        the values that changed on each link, so a ground station's copy (QGroundControl's cache) and a plugin
        that watches the parameter (MAVSDK's Failure plugin, SYS_FAILURE_EN) follow. A PARAM_SET's change goes
        out after on_set's reply, as PX4 announces it after the reply."""
        if self._setting:
            self._set_changed = True
        else:
            self.links.broadcast(self.param_value(name))
