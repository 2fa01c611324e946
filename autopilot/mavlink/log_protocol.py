"""The LOG_* protocol: the vehicle's flight logs listed and downloaded (QGroundControl, MAVSDK ``log_files``).

- LOG_REQUEST_LIST -> one LOG_ENTRY per log in [start, end] (ids 0..N-1,
  oldest first, as PX4's mavlink_log_handler numbers them, last_log_num N-1; ``time_utc`` the log's start, ``size``
  its size at listing time, the log being written included); no log: one
  LOG_ENTRY with id 0 and num_logs 0, as PX4. A log without a byte (a
  vehicle killed before its first flush) is not listed: there is nothing to
  download, and MAVSDK's LogFiles refuses a zero-size entry, which ended its
  download of every listed log there (LOG_ERASE removes it).
- LOG_REQUEST_DATA (id, ofs, count; count 0xFFFFFFFF: to the end) -> LOG_DATA
  chunks of 90 bytes, streamed a bounded number per node loop iteration
  (:mod:`.file_services`) so the flight loop never waits on a download. A
  request to the end of the log (count reaching past it: how a download
  starts, or restarts from the first gap) replaces what is in progress; a
  bounded range of the same log from the same client (QGroundControl's and
  MAVSDK's re-request of what they missed; MAVProxy sends up to 20 at once)
  is queued behind it, up to :data:`MAX_QUEUED`; a request at or past the end
  is answered by one LOG_DATA with count 0 (the end of the log).
- LOG_ERASE -> every finished log of this vehicle removed, never the one
  being written; refused while armed (STATUSTEXT).
- LOG_REQUEST_END -> the transfer in progress stops.

A log is read as it was listed: the one being written keeps growing, its
download ends at the listed size. What these transfers send is not written
into the flight log (a download would otherwise grow the log it reads).
"""

from __future__ import annotations

import math
import time
from typing import Callable

from trisitl_foundation.mavlink_io import mavlink

from autopilot.system.events import WARNING
from autopilot.mavlink.vehicle_files import LogFile, VehicleFiles

CHUNK = 90  # LOG_DATA.data
MAX_QUEUED = 64  # ranges waiting behind the one being sent
ALL = 0xFFFFFFFF


def send_unlogged(peer, msg) -> None:
    """Send to one peer without the link's traffic hook (the flight log): bulk file data."""
    try:
        peer.link.sock.sendto(peer.link.pack(msg), peer.addr)
    except OSError:
        pass  # UDP: the client asks again


class Chunker:
    """The 90-byte chunks of ``count`` bytes from ``ofs`` of a ``size``-byte log (pure)."""

    def __init__(self, ofs: int, count: int, size: int):
        self.pos = ofs
        self.end = min(size, ofs + count)
        self.end_marker = ofs >= size  # nothing to send but "the end of the log": one count-0 LOG_DATA

    @property
    def done(self) -> bool:
        return not self.end_marker and self.pos >= self.end

    def take(self, budget: int) -> list[tuple[int, int]]:
        """Up to ``budget`` (ofs, count) chunks, in order."""
        if self.end_marker:
            self.end_marker = False
            return [(self.pos, 0)]
        out = []
        while budget > 0 and self.pos < self.end:
            n = min(CHUNK, self.end - self.pos)
            out.append((self.pos, n))
            self.pos += n
            budget -= 1
        return out


def log_entries(logs: list[LogFile], start: int, end: int) -> list[tuple[int, int, int, int, int]]:
    """(id, num_logs, last_log_num, time_utc, size) of the LOG_ENTRY answers to a LOG_REQUEST_LIST (pure)."""
    n = len(logs)
    if n == 0:
        return [(0, 0, 0, 0, 0)]
    return [(e.id, n, n - 1, e.time_utc, e.size) for e in logs if start <= e.id <= end]


class LogProtocol:
    """``armed()``: whether the vehicle is armed (erasing is refused then)."""

    def __init__(self, files: VehicleFiles, links, armed: Callable[[], bool]):
        self.files = files
        self.links = links
        self.armed = armed
        self._listed: list[LogFile] | None = None
        self._transfer: tuple | None = None  # (peer, log id, open file, [Chunker, ranges queued behind it...])

    def register(self) -> None:
        self.links.route("LOG_REQUEST_LIST", self.on_request_list)
        self.links.route("LOG_REQUEST_DATA", self.on_request_data)
        self.links.route("LOG_ERASE", self.on_erase)
        self.links.route("LOG_REQUEST_END", self.on_request_end)

    @property
    def busy(self) -> bool:
        return self._transfer is not None

    def on_request_list(self, msg, peer) -> None:
        self._listed = self.files.logs()
        for fields in log_entries(self._listed, msg.start, msg.end):
            self.links.reply(peer, mavlink.MAVLink_log_entry_message(*fields))

    def on_request_data(self, msg, peer) -> None:
        if self._listed is None:
            self._listed = self.files.logs()
        entry = next((e for e in self._listed if e.id == msg.id), None)
        if entry is None:
            self._stop()
            self.links.say_to(peer, WARNING, f"Log {msg.id} not found")
            send_unlogged(peer, mavlink.MAVLink_log_data_message(msg.id, msg.ofs, 0, bytes(CHUNK)))
            return
        chunker = Chunker(msg.ofs, msg.count, entry.size)
        t = self._transfer
        if t is not None and t[0] == peer and t[1] == entry.id and msg.ofs + msg.count <= entry.size:
            if len(t[3]) <= MAX_QUEUED:
                t[3].append(chunker)
            return
        self._stop()
        try:
            fh = open(entry.path, "rb")
        except OSError:
            self.links.say_to(peer, WARNING, f"Log {msg.id} cannot be read")
            return
        self._transfer = (peer, entry.id, fh, [chunker])

    def on_erase(self, msg, peer) -> None:
        if self.armed():
            self.links.say_to(peer, WARNING, "Log erase refused: armed")
            return
        self._stop()
        n = self.files.erase_logs()
        self._listed = None
        self.links.say_to(peer, 6, f"Erased {n} logs")  # MAV_SEVERITY_INFO

    def on_request_end(self, msg, peer) -> None:
        self._stop()

    def _stop(self) -> None:
        if self._transfer is not None:
            self._transfer[2].close()
            self._transfer = None

    def pump(self, budget: int, deadline: float = math.inf) -> None:
        """Send the next ``budget`` chunks of the transfer in progress, until ``deadline`` (time.monotonic)."""
        if self._transfer is None:
            return
        peer, log_id, fh, ranges = self._transfer
        while budget > 0 and ranges:
            for ofs, n in ranges[0].take(1):
                data = b""
                if n:
                    fh.seek(ofs)
                    data = fh.read(n)
                send_unlogged(
                    peer, mavlink.MAVLink_log_data_message(log_id, ofs, len(data), data.ljust(CHUNK, b"\x00"))
                )
                budget -= 1
            if ranges[0].done:
                ranges.pop(0)
            if time.monotonic() > deadline:
                break
        if not ranges:
            self._stop()
