"""Parameters packed as ``@PARAM/param.pck`` (pure): ArduPilot's packed format, which PX4 serves too.

Layout (little-endian): a header ``uint16 magic, uint16 count, uint16 total``
(magic 0x671B, or 0x671C when defaults are included), then one entry per
parameter: a byte ``type | flags << 4`` (type 3 INT32, 4 REAL32; flag 1: a
default follows the value), a byte ``common | (len - 1) << 4`` (``common``
leading characters shared with the previous name, ``len`` the characters
that follow them), those characters, the value, and the default when
flagged. Zero bytes before an entry are padding: an entry never straddles a
239-byte block (one FTP read), so a reader can decode each block as it comes.

Query options (``param.pck?withdefaults=1&start=N&count=M``): ``withdefaults``
adds the default to every parameter whose value differs from it,
``start``/``count`` serve a slice of the list (``total`` stays the whole
list's length). Parsed by MAVProxy's and pymavlink's decoders.
"""

from __future__ import annotations

import struct
from typing import Iterable

MAGIC = 0x671B
MAGIC_WITH_DEFAULTS = 0x671C
TYPE_INT32, TYPE_REAL32 = 3, 4
FLAG_DEFAULT = 1
BLOCK = 239  # bytes of one FTP read


def parse_query(query: str) -> dict[str, int]:
    out = {"withdefaults": 0, "start": 0, "count": 0}
    for item in query.split("&"):
        key, sep, value = item.partition("=")
        if sep and key in out:
            try:
                out[key] = max(0, int(value))
            except ValueError:
                pass
    return out


def _common_prefix(a: bytes, b: bytes) -> int:
    n = 0
    for x, y in zip(a, b):
        if x != y:
            break
        n += 1
    return n


def pack_params(params: Iterable[tuple[str, bool, float, float]], query: str = "") -> bytes:
    """``params``: (name, is_int, value, default) in the list's order."""
    items = list(params)
    q = parse_query(query)
    chosen = items[q["start"] : q["start"] + q["count"]] if q["count"] else items[q["start"] :]
    with_defaults = bool(q["withdefaults"])
    out = bytearray(struct.pack("<HHH", MAGIC_WITH_DEFAULTS if with_defaults else MAGIC, len(chosen), len(items)))
    last = b""
    for name, is_int, value, default in chosen:
        raw = name.encode("ascii")
        common = min(_common_prefix(last, raw), 15, len(raw) - 1)
        rest = raw[common:]
        fmt = "<i" if is_int else "<f"
        cast = int if is_int else float
        flags = FLAG_DEFAULT if with_defaults and value != default else 0
        data = struct.pack(fmt, cast(value)) + (struct.pack(fmt, cast(default)) if flags else b"")
        entry = (
            bytes(((TYPE_INT32 if is_int else TYPE_REAL32) | flags << 4, common | (len(rest) - 1) << 4)) + rest + data
        )
        used = len(out) % BLOCK
        if used + len(entry) > BLOCK:
            out += bytes(BLOCK - used)
        out += entry
        last = raw
    return bytes(out)


def pack_store(store, query: str = "") -> bytes:
    """A :class:`autopilot.system.params.ParamStore`'s parameters, in its PARAM_VALUE order."""
    from autopilot.system.params import INT32

    return pack_params(((d.name, d.kind == INT32, store[d.name], float(d.default)) for d in store.defs), query)
