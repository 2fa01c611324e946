"""The flight log as PX4's logger writes it: a ULog file per flight under LOG_DIR/YYYY-MM-DD/HH_MM_SS.ulg.

Owned by the node. ``step(t)`` runs after every answered sample (never on
the critical path): it samples the topics that are due (:mod:`autopilot.logger.log_topics`,
at the intervals of the ``SDLOG_PROFILE`` sets) from the flight stack and
appends their ``D`` messages to a buffer in memory; ``flush()`` (the node's
once-a-second housekeeping, and at disarm) writes the buffer to the file
with one ``write`` and a sync marker, so a killed process leaves a file that
ends on a whole message: what was flushed is readable. ``text`` (every
STATUSTEXT, as ``L``), ``param_changed`` (a ``P`` after a ``parameter_update``
sample, so readers give it its time) and ``command`` (``vehicle_command``)
add what the shell hears.

When (``SDLOG_MODE``, read at start as PX4 does): -1 never; 0 from arming to
disarming (a file per flight, the default); 1 from boot until the first
disarm; 2 from boot until shutdown; 3 while the AUX1 input is above 30 %
(this vehicle's manual input has no AUX1: never); 4 from the first arming
until shutdown. A full disk stops the log as the .tlog's
(:mod:`autopilot.logger.tlog`: less than 50 MiB free, or a failed write: ``stopped``
says why, the vehicle flies on). When the file cannot keep up (the buffer
past :data:`MAX_BUFFER`: a stalled disk) data is dropped until the next
flush, which writes a dropout ``O`` with the log time lost.
"""

from __future__ import annotations

import heapq
import time
from pathlib import Path
from typing import BinaryIO

from trisitl_foundation import VERSION
from trisitl_foundation import ulog

from autopilot.logger.log_topics import NESTED, SOURCE, TOPICS, Samplers, selected
from autopilot.system.params import INT32
from autopilot.logger.tlog import MIN_FREE_BYTES, free_bytes

MAX_BUFFER = 16 * 1024 * 1024  # bytes waiting for the file before data is dropped
MAX_PENDING = 32  # texts and commands kept between two samples while not logging
CHANGE_PERIOD = 0.1  # s: on-change topics looked at at 10 Hz
CHANGE_MIN_RATE_PERIOD = 1.0  # s: and logged at least this often


def log_name(utc_us: int) -> str:
    """PX4's name of a log started at ``utc_us``: YYYY-MM-DD/HH_MM_SS.ulg (UTC)."""
    return time.strftime("%Y-%m-%d/%H_%M_%S.ulg", time.gmtime(utc_us / 1e6))


class _Entry:
    __slots__ = ("name", "topic", "msg_id", "interval", "next", "sampler", "source", "last", "last_t", "pack", "length")

    def __init__(self, name, msg_id, interval, sampler, source):
        self.name, self.topic, self.msg_id = name, TOPICS[name], msg_id
        self.interval, self.next, self.sampler, self.source = interval, 0.0, sampler, source
        self.last = None  # the control output, fix or values last logged (what "changed" compares)
        self.last_t = -1e9
        self.pack, self.length = self.topic.pack_data, self.topic.length  # pack(length, 68, msg_id, *values)


class FlightLogger:
    """``root``: LOG_DIR; ``epoch_us``: the UTC time (us) of the plant clock's 0 (names, GPS UTC time)."""

    def __init__(
        self,
        root: Path,
        stack,
        params,
        system_id: int,
        airframe: str,
        epoch_us: int,
        min_free_bytes: int = MIN_FREE_BYTES,
        free=None,
        max_buffer: int = MAX_BUFFER,
    ):
        self.root = Path(root)
        self.stack, self.fc, self.params = stack, stack.commander, params
        self.system_id, self.airframe, self.epoch_us = system_id, airframe, epoch_us
        self.min_free_bytes, self._free, self.max_buffer = min_free_bytes, free, max_buffer
        self.mode = params.get_int("SDLOG_MODE")
        self.profile = params.get_int("SDLOG_PROFILE")
        self.samplers = Samplers(stack, system_id, epoch_us)
        self.intervals = selected(self.profile)
        self.path: Path | None = None  # the file being written
        self.paths: list[Path] = []  # every file this logger wrote
        self.stopped: str | None = None
        self._fh: BinaryIO | None = None
        self._buf = bytearray()
        self._dropped_from: int | None = None  # log time (us) of the first data dropped since the last flush
        self._dropped_to = 0
        self._boot_done = False  # mode 1: the first disarm ended the log, no more
        self._was_armed = False
        self._entries: list[_Entry] = []
        self._per_sample: list[_Entry] = []
        self._ids: dict = {}
        self._pending: list[bytes] = []  # texts and commands since the last sample while not logging
        self._heap: list[tuple[float, int]] = []  # (next time, index in _entries) of the sampled topics
        self._next = 0.0
        self._us = 0

    @property
    def active(self) -> bool:
        return self._fh is not None

    # =========================================================== per sample
    def step(self, t: float) -> None:
        """After an answered sample at plant time ``t`` (s): start / stop, and the topics that are due."""
        armed = self.fc.armed
        if armed is not self._was_armed:
            self._was_armed = armed
            self._transition(armed, t)
        elif self._fh is None and self.mode in (1, 2) and not self._boot_done and self.stopped is None:
            self._start(t)
        if self._pending:  # what was said since the last sample: into the log it started, else forgotten
            if self._fh is not None:
                self._buf += b"".join(self._pending)
            self._pending = []
        if self._fh is None:
            return
        us = self._us = round(t * 1e6)
        buf = self._buf
        if len(buf) > self.max_buffer:
            self._drop(us)
            return
        for e in self._per_sample:
            if e.source == "control":
                c = self.stack.control
                if c is None or c is e.last:
                    continue
                e.last = c
            v = e.sampler(us)
            if v is not None:
                buf += e.pack(e.length, 68, e.msg_id, *v)
        if t >= self._next:
            self._due(t, us)

    def _due(self, t: float, us: int) -> None:
        """The topics whose time has come (a heap of (next, index): only those are looked at)."""
        buf = self._buf
        heap, entries = self._heap, self._entries
        retry = []
        while heap and heap[0][0] <= t:
            i = heapq.heappop(heap)[1]
            e = entries[i]
            if e.source == "gps":
                g = self.stack.gps
                if g is None or g is e.last:
                    retry.append((e.next, i))  # looked at again next sample
                    continue
                e.last = g
            v = e.sampler(us)
            if e.source == "change":
                e.next = t + CHANGE_PERIOD
                if v is not None and (v[1:] != e.last or t - e.last_t >= CHANGE_MIN_RATE_PERIOD):
                    e.last, e.last_t = v[1:], t
                    buf += e.pack(e.length, 68, e.msg_id, *v)
            else:
                e.next = e.next + e.interval if e.next + e.interval > t else t + e.interval
                if v is not None:
                    buf += e.pack(e.length, 68, e.msg_id, *v)
            heapq.heappush(heap, (e.next, i))
        for item in retry:
            heapq.heappush(heap, item)
        self._next = heap[0][0] if heap else 1e18

    def _schedule(self) -> None:
        self._heap = [(e.next, i) for i, e in enumerate(self._entries)]
        heapq.heapify(self._heap)
        self._next = self._heap[0][0] if self._heap else 1e18

    def _drop(self, us: int) -> None:
        if self._dropped_from is None:
            self._dropped_from = us
        self._dropped_to = us

    # ================================================================ events
    def text(self, severity: int, text: str) -> None:
        """A STATUSTEXT the vehicle sends, as PX4 logs its mavlink_log messages."""
        msg = ulog.logged_string(severity, round(self.fc.time * 1e6), text)
        if self._fh is not None:
            self._buf += msg
        elif len(self._pending) < MAX_PENDING:  # the arming's "Armed": in the log the next sample starts
            self._pending.append(msg)

    def param_changed(self, name: str, value: float) -> None:
        if self._fh is None:
            return
        us = round(self.fc.time * 1e6)
        e = self._ids.get("parameter_update")
        if e is not None:
            self._buf += e.topic.pack(e.msg_id, us, 0)
        self._buf += ulog.parameter(name, value, self.params.definition(name).kind == INT32)

    def command(self, msg, source=(0, 0)) -> None:
        """A COMMAND_LONG / COMMAND_INT the vehicle received."""
        if "vehicle_command" not in self.intervals:
            return
        msg_id = list(self.intervals).index("vehicle_command")  # as _preamble numbers them
        v = self.samplers.vehicle_command(round(self.fc.time * 1e6), msg, source)
        data = TOPICS["vehicle_command"].pack(msg_id, *v)
        if self._fh is not None:
            self._buf += data
        elif len(self._pending) < MAX_PENDING:  # the arm command: in the log the arming starts
            self._pending.append(data)

    # ======================================================== start and stop
    def _transition(self, armed: bool, t: float) -> None:
        if armed:
            if self._fh is None and self.mode in (0, 1, 2, 4) and self.stopped is None and not self._boot_done:
                self._start(t)
        elif self._fh is not None and self.mode in (0, 1):
            self.step_data(t)
            self._finish()
            if self.mode == 1:
                self._boot_done = True
        elif self._fh is not None:
            self.flush()  # modes 2 and 4: a flight is over, let readers of the log see all of it

    def step_data(self, t: float) -> None:
        """The on-change topics once more (the disarm itself), before a log ends."""
        for e in self._entries:
            if e.source == "change":
                e.next = 0.0
        self._schedule()
        self._due(t, round(t * 1e6))

    def _room(self, folder: Path) -> bool:
        try:
            left = (self._free or free_bytes)(folder)
        except OSError:
            return True
        if left < self.min_free_bytes:
            self._stop(f"Not logging; storage almost full: {left // (1024 * 1024)} MiB")
            return False
        return True

    def _start(self, t: float) -> None:
        us = round(t * 1e6)
        name = log_name(self.epoch_us + us)
        path, n = self.root / name, 1
        while path.exists():  # two flights in one second: PX4's name, numbered
            path, n = self.root / f"{name[:-4]}_{n}.ulg", n + 1
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            self._stop(f"Not logging; cannot create the folder: {exc.strerror or exc}")
            return
        if not self._room(path.parent):
            return
        try:
            self._fh = open(path, "wb")
        except OSError as exc:
            self._stop(f"Not logging; cannot open the file: {exc.strerror or exc}")
            return
        self.path = path
        self.paths.append(path)
        self._buf = bytearray(self._preamble(us))
        self._dropped_from = None
        self.flush()

    def _preamble(self, us: int) -> bytes:
        """Header, flag bits, formats, info, parameters with their defaults, subscriptions."""
        out = [ulog.header(us), ulog.flag_bits()]
        out += [ulog.format_message(t) for t in NESTED]
        out += [ulog.format_message(TOPICS[name]) for name in self.intervals]
        out += [
            ulog.info("sys_name", "PX4"),
            ulog.info("ver_sw", f"trisitl-{VERSION}"),
            ulog.info("ver_sw_release", _release(VERSION), "uint32_t"),
            ulog.info("ver_hw", "TRISITL_SITL"),
            ulog.info("sys_os_name", "Linux"),
            ulog.info("sys_uuid", f"trisitl-{self.system_id:04d}"),
            ulog.info("time_ref_utc", 0),
            ulog.info("sys_airframe", self.airframe),
            ulog.info("sys_mav_type", 15, "int32_t"),
            ulog.info("ver_data_format", 1, "uint32_t"),
        ]
        out += [ulog.multi_info("trisitl_profile_topics", " ".join(f"{n}:{ms}" for n, ms in self.intervals.items()))]
        p = self.params
        for d in p.defs:
            is_int = d.kind == INT32
            out.append(ulog.parameter(d.name, p[d.name], is_int))
        for d in p.defs:
            out.append(ulog.parameter_default(d.name, d.default, d.kind == INT32, 3))
        self._entries, self._per_sample, self._ids = [], [], {}
        for msg_id, (name, ms) in enumerate(self.intervals.items()):
            out.append(ulog.add_logged(0, msg_id, name))
            e = _Entry(name, msg_id, ms / 1000.0, self.samplers.by_name[name], SOURCE[name])
            self._ids[name] = e
            if e.source == "event":
                continue
            if ms == 0 and e.source in ("sample", "control"):
                self._per_sample.append(e)
            else:
                self._entries.append(e)
        self._schedule()
        return b"".join(out)

    def flush(self) -> None:
        """The buffer to the file (one write, a sync marker after it), then the free space looked at."""
        fh = self._fh
        if fh is None:
            return
        buf = self._buf
        if self._dropped_from is not None:
            buf += ulog.dropout((self._dropped_to - self._dropped_from) // 1000 + 1)
            self._dropped_from = None
        if len(buf) > 16:
            buf += ulog.sync()
        self._buf = bytearray()
        try:
            fh.write(buf)
            fh.flush()
        except OSError as exc:
            self._stop(f"Not logging; write failed: {exc.strerror or exc}")
            return
        if self.path is not None:
            self._room(self.path.parent)

    def _finish(self) -> None:
        self.flush()
        fh, self._fh = self._fh, None
        if fh is not None:
            try:
                fh.close()
            except OSError:
                pass

    def _stop(self, reason: str) -> None:
        if self.stopped is None:
            self.stopped = reason
        fh, self._fh = self._fh, None
        self._buf = bytearray()
        if fh is not None:
            try:
                fh.close()
            except OSError:
                pass

    def close(self) -> None:
        """Shutdown: what is buffered to the file, the file closed."""
        if self._fh is not None:
            self._finish()


def _release(version: str) -> int:
    """PX4's ver_sw_release word: major << 24 | minor << 16 | patch << 8 | type (0xFF: release)."""
    parts = [int(p) for p in version.split(".")[:3] if p.isdigit()] + [0, 0, 0]
    return (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8) | 0xFF
