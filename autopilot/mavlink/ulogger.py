"""The flight log as PX4's logger writes it: a ULog file per flight under LOG_DIR/YYYY-MM-DD/HH_MM_SS.ulg.

Owned by the node. ``step(t)`` runs after every answered sample (never on
the critical path): it samples the topics that are due (:mod:`autopilot.logger.log_topics`,
at the intervals of the ``SDLOG_PROFILE`` sets; the topics of one interval
share a schedule, so a sample compares its time with the next one due and
looks only at the topics whose time has come) from the flight stack and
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

import time
from pathlib import Path
from typing import BinaryIO

from trisitl_foundation import VERSION
from trisitl_foundation import ulog

from autopilot.logger.log_topics import NESTED, SOURCE, TOPICS, selected
from autopilot.logger.samplers import Sampler, Samplers
from autopilot.system.params import INT32
from autopilot.logger.tlog import MIN_FREE_BYTES, free_bytes

MAX_BUFFER = 16 * 1024 * 1024  # bytes waiting for the file before data is dropped
MAX_PENDING = 32  # texts and commands kept between two samples while not logging
CHANGE_PERIOD = 0.1  # s: on-change topics looked at at 10 Hz
CHANGE_MIN_RATE_PERIOD = 1.0  # s: and logged at least this often


def log_name(utc_us: int) -> str:
    """PX4's name of a log started at ``utc_us``: YYYY-MM-DD/HH_MM_SS.ulg (UTC)."""
    return time.strftime("%Y-%m-%d/%H_%M_%S.ulg", time.gmtime(utc_us / 1e6))


class _Slot:
    """The topics logged on one schedule: from ``next`` every ``interval`` s, ``samplers`` in order."""

    __slots__ = ("interval", "next", "samplers")

    def __init__(self, interval: float):
        self.interval, self.next = interval, 0.0
        self.samplers: list[Sampler] = []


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
        self._samplers = {name: self.samplers.bind(name, msg_id) for msg_id, name in enumerate(self.intervals)}
        self.path: Path | None = None  # the file being written
        self.paths: list[Path] = []  # every file this logger wrote
        self.stopped: str | None = None
        self._fh: BinaryIO | None = None
        self._buf = bytearray()
        self._dropped_from: int | None = None  # log time (us) of the first data dropped since the last flush
        self._dropped_to = 0
        self._boot_done = False  # mode 1: the first disarm ended the log, no more
        self._was_armed = False
        self._every: list[Sampler] = []  # the topics of every sample
        self._every_control: list[Sampler] = []  # the topics of every control step
        self._control_seen = None  # the control step they last logged
        self._slots: list[_Slot] = []  # the topics logged at an interval, a slot per interval
        self._changes: list[list] = []  # [sampler, last message's values, last time] of the on-change topics
        self._change_next = 1e18
        self._gps = self._samplers.get("vehicle_gps_position")
        self._gps_interval = self.intervals.get("vehicle_gps_position", 0) / 1000.0
        self._gps_next, self._gps_last = 1e18, None
        self._pending: list[bytes] = []  # texts and commands since the last sample while not logging
        self._next = 1e18  # the first slot's next time

    @property
    def active(self) -> bool:
        return self._fh is not None

    # =========================================================== per sample
    def step(self, t: float) -> None:
        """After an answered sample at plant time ``t`` (s): start / stop, and the topics that are due."""
        armed = self.fc.armed
        if (armed is not self._was_armed or self._fh is None or self._pending) and not self._begin(armed, t):
            return
        us = round(t * 1e6)
        buf = self._buf
        if len(buf) > self.max_buffer:
            self._drop(us)
            return
        for sampler in self._every:
            data = sampler(us)
            if data is not None:
                buf += data
        if self._every_control:
            c = self.stack.control
            if c is not None and c is not self._control_seen:
                self._control_seen = c
                for sampler in self._every_control:
                    data = sampler(us)
                    if data is not None:
                        buf += data
        if t >= self._next:
            self._due(t, us)
        if t >= self._gps_next:
            self._gps_fix(t, us)

    def _begin(self, armed: bool, t: float) -> bool:
        """An arming or a disarm, a log to start, what was said since the last sample: is a log open?"""
        if armed is not self._was_armed:
            self._was_armed = armed
            self._transition(armed, t)
        elif self._fh is None and self.mode in (1, 2) and not self._boot_done and self.stopped is None:
            self._start(t)
        if self._pending:  # what was said since the last sample: into the log it started, else forgotten
            if self._fh is not None:
                self._buf += b"".join(self._pending)
            self._pending = []
        return self._fh is not None

    def _due(self, t: float, us: int) -> None:
        """The slots whose time has come, and the on-change topics ten times a second."""
        buf, nxt = self._buf, 1e18
        for s in self._slots:
            n = s.next
            if n <= t:
                n = s.next = n + s.interval if n + s.interval > t else t + s.interval
                for sampler in s.samplers:
                    data = sampler(us)
                    if data is not None:
                        buf += data
            if n < nxt:
                nxt = n
        if self._change_next <= t:
            self._change_next = t + CHANGE_PERIOD
            for c in self._changes:
                data = c[0](us)
                if data is not None and (data[13:] != c[1] or t - c[2] >= CHANGE_MIN_RATE_PERIOD):
                    c[1], c[2] = data[13:], t  # what follows the header and the timestamp
                    buf += data
        self._next = nxt if nxt < self._change_next else self._change_next

    def _gps_fix(self, t: float, us: int) -> None:
        """A new fix, at most every interval (the same one: looked at again next sample)."""
        g = self.stack.gps
        if g is None or g is self._gps_last or self._gps is None:
            return
        self._gps_last = g
        data = self._gps(us)
        if data is not None:
            self._buf += data
        n, iv = self._gps_next, self._gps_interval
        self._gps_next = n + iv if n + iv > t else t + iv

    def _schedule(self) -> None:
        """Every topic due at once (a log's start)."""
        for s in self._slots:
            s.next = 0.0
        self._change_next = 0.0
        self._next = 0.0
        self._gps_next = 0.0 if self._gps is not None else 1e18
        self._gps_last = None
        self._control_seen = None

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
        update = self._samplers.get("parameter_update")
        if update is not None:
            self._buf += update(round(self.fc.time * 1e6)) or b""
        self._buf += ulog.parameter(name, value, self.params.definition(name).kind == INT32)

    def command(self, msg, source=(0, 0)) -> None:
        """A COMMAND_LONG / COMMAND_INT the vehicle received."""
        sampler = self._samplers.get("vehicle_command")
        if sampler is None:
            return
        data = sampler(round(self.fc.time * 1e6), msg, source)  # type: ignore[call-arg]  # (its own arguments)
        if data is None:
            return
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
        self._change_next = self._next = 0.0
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
        """Header, flag bits, formats, info, parameters with their defaults (:func:`definitions`), subscriptions."""
        out = [definitions(us, self.intervals, self.system_id, self.airframe, self.params)]
        self._every, self._every_control, self._changes = [], [], []
        slots: dict[int, _Slot] = {}
        for msg_id, (name, ms) in enumerate(self.intervals.items()):
            out.append(ulog.add_logged(0, msg_id, name))
            source, sampler = SOURCE[name], self._samplers[name]
            if source == "change":
                self._changes.append([sampler, None, -1e9])
            elif source in ("sample", "control") and ms == 0:
                (self._every if source == "sample" else self._every_control).append(sampler)
            elif source in ("sample", "control"):
                slots.setdefault(ms, _Slot(ms / 1000.0)).samplers.append(sampler)
        self._slots = [slots[ms] for ms in sorted(slots)]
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


def definitions(us: int, intervals: dict[str, int], system_id: int, airframe: str, params) -> bytes:
    """A ULog file's definitions section as PX4's logger writes it: header, flag bits, the formats of the
    logged topics, the info messages tools read, the parameters with their defaults."""
    out = [ulog.header(us), ulog.flag_bits()]
    out += [ulog.format_message(t) for t in NESTED]
    out += [ulog.format_message(TOPICS[name]) for name in intervals]
    out += [
        ulog.info("sys_name", "PX4"),
        ulog.info("ver_sw", f"trisitl-{VERSION}"),
        ulog.info("ver_sw_release", _release(VERSION), "uint32_t"),
        ulog.info("ver_hw", "TRISITL_SITL"),
        ulog.info("sys_os_name", "Linux"),
        ulog.info("sys_uuid", f"trisitl-{system_id:04d}"),
        ulog.info("time_ref_utc", 0),
        ulog.info("sys_airframe", airframe),
        ulog.info("sys_mav_type", 15, "int32_t"),
        ulog.info("ver_data_format", 1, "uint32_t"),
    ]
    out += [ulog.multi_info("trisitl_profile_topics", " ".join(f"{n}:{ms}" for n, ms in intervals.items()))]
    out += [ulog.parameter(d.name, params[d.name], d.kind == INT32) for d in params.defs]
    out += [ulog.parameter_default(d.name, d.default, d.kind == INT32, 3) for d in params.defs]
    return b"".join(out)


def _release(version: str) -> int:
    """PX4's ver_sw_release word: major << 24 | minor << 16 | patch << 8 | type (0xFF: release)."""
    parts = [int(p) for p in version.split(".")[:3] if p.isdigit()] + [0, 0, 0]
    return (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8) | 0xFF
