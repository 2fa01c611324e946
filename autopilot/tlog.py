"""Flight log in pymavlink's .tlog format: for each message, a big-endian
uint64 timestamp (microseconds since the Unix epoch) then the raw MAVLink
bytes. ``mavlogdump.py`` and ``mavutil.mavlink_connection(path)`` read it.

Timestamps are the wall-clock time at the start of the run plus the
simulated time elapsed, so a lockstep log is reproducible and stays
monotonic whatever the speed-up.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path

_TS = struct.Struct(">Q")


class TlogWriter:
    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = self.path.open("wb", buffering=1 << 16)
        self._epoch_us = int(time.time() * 1e6)
        self._sim_us = 0

    def set_time(self, sim_time_us: int) -> None:
        self._sim_us = sim_time_us

    def write(self, raw: bytes) -> None:
        self._fh.write(_TS.pack(self._epoch_us + self._sim_us))
        self._fh.write(raw)

    def flush(self) -> None:
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()
