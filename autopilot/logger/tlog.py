"""Flight log in pymavlink's .tlog format: for each message, a big-endian
uint64 timestamp (microseconds since the Unix epoch) then the raw MAVLink
bytes. ``mavlogdump.py`` and ``mavutil.mavlink_connection(path)`` read it.

Timestamps are the wall-clock time at the start of the run plus the
simulated time elapsed, so a lockstep log is reproducible and stays
monotonic whatever the speed-up.

A full disk never takes the vehicle down: as PX4's logger, the writer does
not start, and stops, when less than MIN_FREE_BYTES (PX4's 50 MiB) are free
where it writes (looked at on every flush, once a second of wall time), and a
write that fails stops the log instead of raising. ``stopped`` then says why
(the node says it once, as PX4's "[logger] Not logging; SD almost full");
what was written before is flushed and stays readable. At ``--speed max`` a
vehicle logs about 0.6 MB a second of wall time.
"""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path

_TS = struct.Struct(">Q")
MIN_FREE_BYTES = 50 * 1024 * 1024  # PX4's logger: below this it does not start logging, and stops


def free_bytes(path: Path) -> int:
    """Bytes free to an unprivileged writer on the filesystem of ``path``."""
    st = os.statvfs(path)
    return st.f_bavail * st.f_frsize


class TlogWriter:
    def __init__(self, path: Path, min_free_bytes: int = MIN_FREE_BYTES, free=None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.min_free_bytes = min_free_bytes
        self._free = free  # free(path) -> bytes; None: free_bytes
        self.stopped: str | None = None  # why the log stopped (None while it records)
        self._epoch_us = int(time.time() * 1e6)
        self._sim_us = 0
        self._fh = None
        if not self._room():
            return
        self._fh = self.path.open("wb", buffering=1 << 16)

    def _room(self) -> bool:
        try:
            left = (self._free or free_bytes)(self.path.parent)
        except OSError:
            return True  # no answer from the filesystem: keep writing, a failed write stops it
        if left < self.min_free_bytes:
            self._stop(f"Not logging; storage almost full: {left // (1024 * 1024)} MiB")
            return False
        return True

    def _stop(self, reason: str) -> None:
        if self.stopped is None:
            self.stopped = reason
        self.close()

    def set_time(self, sim_time_us: int) -> None:
        self._sim_us = sim_time_us

    def write(self, raw: bytes) -> None:
        fh = self._fh
        if fh is None:
            return
        try:
            fh.write(_TS.pack(self._epoch_us + self._sim_us))
            fh.write(raw)
        except OSError as exc:
            self._stop(f"Not logging; write failed: {exc.strerror or exc}")

    def flush(self) -> None:
        if self._fh is None:
            return
        try:
            self._fh.flush()
        except OSError as exc:
            self._stop(f"Not logging; write failed: {exc.strerror or exc}")
            return
        self._room()

    def close(self) -> None:
        fh, self._fh = self._fh, None
        if fh is not None:
            try:
                fh.close()  # what is buffered, if it fits
            except OSError:
                pass
