"""The ULog file format (version 1, as PX4 documents it): pure encoding to bytes, and a small reader.

A file is a 16-byte header (the magic ``ULog\\x01\\x12\\x35``, the version
byte 1, the uint64 start time in microseconds) then messages, each a uint16
size (of what follows the 3-byte message header), a uint8 type and the body,
all little-endian and packed:

- ``B`` flag bits (first after the header): 8 compat bytes, 8 incompat bytes, 3 uint64 appended offsets;
- ``F`` a format: ``name:type field;type field;...`` (a field of another format's type nests it);
- ``I`` info, ``M`` multi-info (``is_continued`` byte first), ``P`` a parameter, ``Q`` a parameter default
  (``default_types`` byte first: bit 0 the system's default, bit 1 this setup's): a uint8 key length, the
  key ``type name`` and the value's bytes;
- ``A`` add-logged: uint8 multi_id, uint16 msg_id, the format's name; ``D`` data: uint16 msg_id then the
  fields of the format (the first a uint64 ``timestamp``);
- ``L`` a logged string: uint8 level (``'0'`` + the syslog / MAV_SEVERITY level), uint64 timestamp, text;
- ``S`` sync (8 magic bytes), ``O`` dropout (uint16 ms).

The encoder is what the autopilot's logger writes with; the reader is what
``gcs_scripts`` plots with (pyulog, PX4's own reader, is what the tests check
the files with). No files, no clocks: bytes in, bytes out.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
SYNC_MAGIC = bytes((0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12))
HEADER_SIZE = 16
CODES = {
    "int8_t": "b",
    "uint8_t": "B",
    "int16_t": "h",
    "uint16_t": "H",
    "int32_t": "i",
    "uint32_t": "I",
    "int64_t": "q",
    "uint64_t": "Q",
    "float": "f",
    "double": "d",
    "bool": "?",
    "char": "c",
}
_HEAD = struct.Struct("<HB")
_U64 = struct.Struct("<Q")


class Topic:
    """A ULog format: ``fields`` as (type, name) pairs, a type being a C type (``float``), an array of
    one (``float[3]``) or another Topic (nested, its fields inline). ``pack(msg_id, *values)`` makes a
    whole ``D`` message in one struct call, arrays given element by element."""

    def __init__(self, name: str, fields: list[tuple[object, str]]):
        self.name = name
        self.fields = fields
        self.nested = [t for t, _ in fields if isinstance(t, Topic)]
        self.codes = "".join(_codes(t) for t, _ in fields)
        self.size = struct.calcsize("<" + self.codes)
        self._data = struct.Struct(f"<HBH{self.codes}")
        self.pack_data = self._data.pack  # (size + 2, 68, msg_id, *values): what pack does, without its frame
        self.length = self.size + 2

    def format_text(self) -> str:
        return self.name + ":" + "".join(f"{t.name if isinstance(t, Topic) else t} {n};" for t, n in self.fields)

    def pack(self, msg_id: int, *values) -> bytes:
        return self._data.pack(self.size + 2, 68, msg_id, *values)  # 68: 'D'


def _codes(t) -> str:
    if isinstance(t, Topic):
        return t.codes
    base, _, count = t.partition("[")
    if base == "char" and count:
        return f"{count[:-1]}s"
    code = CODES[base]
    return code * int(count[:-1]) if count else code


def message(kind: str, body: bytes) -> bytes:
    return _HEAD.pack(len(body), ord(kind)) + body


def header(timestamp_us: int) -> bytes:
    return MAGIC + bytes((VERSION,)) + _U64.pack(timestamp_us)


def flag_bits() -> bytes:
    """No compat or incompat flags, no appended data: the message every file starts with."""
    return message("B", bytes(16) + bytes(24))


def format_message(topic: Topic) -> bytes:
    return message("F", topic.format_text().encode())


def _typed(value) -> tuple[str, bytes]:
    if isinstance(value, bool):
        return "bool", struct.pack("<?", value)
    if isinstance(value, int):
        return "int32_t", struct.pack("<i", value)
    if isinstance(value, float):
        return "float", struct.pack("<f", value)
    raw = value.encode() if isinstance(value, str) else bytes(value)
    return f"char[{len(raw)}]", raw


def _keyed(name: str, value, kind: str | None = None) -> bytes:
    t, raw = _typed(value)
    if kind is not None:  # a fixed type: "uint32_t", "uint64_t", ...
        t, raw = kind, struct.pack("<" + CODES[kind], value)
    key = f"{t} {name}".encode()
    return bytes((len(key),)) + key + raw


def info(name: str, value, kind: str | None = None) -> bytes:
    """``I``: a str as char[n], an int as int32_t, a float as float (or ``kind``, a C type)."""
    return message("I", _keyed(name, value, kind))


def multi_info(name: str, value, continued: bool = False) -> bytes:
    return message("M", bytes((int(continued),)) + _keyed(name, value))


def parameter(name: str, value, is_int: bool) -> bytes:
    """``P``: an INT32 parameter as int32_t, a FLOAT one as float (PX4's two kinds)."""
    return message("P", _keyed(name, int(value) if is_int else float(value)))


def parameter_default(name: str, value, is_int: bool, default_types: int) -> bytes:
    """``Q``: bit 0 of ``default_types``: the system's default; bit 1: this setup's (the airframe's)."""
    return message("Q", bytes((default_types,)) + _keyed(name, int(value) if is_int else float(value)))


def add_logged(multi_id: int, msg_id: int, name: str) -> bytes:
    return message("A", struct.pack("<BH", multi_id, msg_id) + name.encode())


def logged_string(level: int, timestamp_us: int, text: str) -> bytes:
    """``L``: ``level`` the syslog / MAV_SEVERITY level 0 (emergency) .. 7 (debug)."""
    return message("L", struct.pack("<BQ", 48 + level, timestamp_us) + text.encode("utf-8", "replace"))


def sync() -> bytes:
    return message("S", SYNC_MAGIC)


def dropout(duration_ms: int) -> bytes:
    return message("O", struct.pack("<H", min(0xFFFF, max(0, duration_ms))))


# ==================================================================== reader
class ULogFile(NamedTuple):
    start_us: int
    info: dict  # name -> value
    params: dict  # name -> value at the start
    data: dict  # topic name (multi id 0; others as name/N) -> {field: [values]} (arrays as name[i], nested a.b)
    messages: list  # (timestamp us, level, text)
    changed_params: list  # (timestamp us of the last data before it, name, value)
    dropouts: list  # ms


def _value(key: bytes, raw: bytes):
    t, _, name = key.decode().partition(" ")
    base, _, count = t.partition("[")
    if base == "char":
        return name, raw.decode("utf-8", "replace")
    code = CODES[base]
    n = int(count[:-1]) if count else 1
    vals = struct.unpack("<" + code * n, raw[: struct.calcsize(code) * n])
    return name, vals[0] if n == 1 else list(vals)


def _columns(formats: dict, name: str, prefix: str = "") -> list[tuple[str, str, int]]:
    """(column, struct code, count) of a format's fields, nested ones flattened, padding kept (skipped later)."""
    out = []
    for field in formats[name]:
        t, _, fname = field.partition(" ")
        base, _, count = t.partition("[")
        n = int(count[:-1]) if count else 1
        if base in CODES:
            if n == 1 or base == "char":
                out.append((prefix + fname, CODES[base] * n if base != "char" else f"{n}s", 1))
            else:
                out += [(f"{prefix}{fname}[{i}]", CODES[base], 1) for i in range(n)]
        else:
            for i in range(n):
                sub = f"{prefix}{fname}[{i}]." if n > 1 else f"{prefix}{fname}."
                out += _columns(formats, base, sub)
    return out


def read(blob: bytes) -> ULogFile:
    """The contents of a ULog file; a message cut short at the end (a crash mid-write) is ignored."""
    if blob[:7] != MAGIC:
        raise ValueError("not a ULog file")
    start = _U64.unpack_from(blob, 8)[0]
    formats: dict[str, list[str]] = {}
    subs: dict[int, tuple[str, struct.Struct, list[str]]] = {}
    info_: dict
    data: dict
    info_, params, data, messages, changed, dropouts = {}, {}, {}, [], [], []
    pos, n, last_t, in_data = HEADER_SIZE, len(blob), 0, False
    while pos + 3 <= n:
        size, kind = _HEAD.unpack_from(blob, pos)
        body = blob[pos + 3 : pos + 3 + size]
        if len(body) < size:
            break
        pos += 3 + size
        k = chr(kind)
        if k == "F":
            name, _, fields = body.decode().partition(":")
            formats[name] = [f for f in fields.split(";") if f]
        elif k in "IPM":
            off = 1 if k == "M" else 0
            klen = body[off]
            name, value = _value(body[off + 1 : off + 1 + klen], body[off + 1 + klen :])
            if k == "I" or k == "M":
                info_[name] = info_.get(name, "") + value if k == "M" and body[0] else value
            elif in_data:
                changed.append((last_t, name, value))
            else:
                params[name] = value
        elif k == "A":
            multi, msg_id = struct.unpack_from("<BH", body)
            name = body[3:].decode()
            cols = _columns(formats, name)
            key = name if multi == 0 else f"{name}/{multi}"
            subs[msg_id] = (key, struct.Struct("<" + "".join(c for _, c, _ in cols)), [c for c, _, _ in cols])
            data.setdefault(key, {c: [] for c, _, _ in cols if "_padding" not in c})
        elif k == "D":
            in_data = True
            msg_id = struct.unpack_from("<H", body)[0]
            sub = subs.get(msg_id)
            if sub is None:
                continue
            key, st, cols = sub  # type: ignore[assignment]  # (here the names of the columns)
            vals = st.unpack_from(body, 2)
            table = data[key]
            for c, v in zip(cols, vals):
                if c in table:
                    table[c].append(v)
            last_t = vals[0]
        elif k == "L":
            level, t = struct.unpack_from("<BQ", body)
            messages.append((t, level - 48, body[9:].decode("utf-8", "replace")))
        elif k == "O":
            dropouts.append(struct.unpack_from("<H", body)[0])
    return ULogFile(start, info_, params, data, messages, changed, dropouts)
