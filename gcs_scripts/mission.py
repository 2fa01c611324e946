"""The MAVLink mission protocol, ground-station side, on :class:`gcs_scripts.vehicle.Vehicle`.

Works against any PX4-style vehicle (MAVLink mission microservice, MAVLink 2):

- upload: MISSION_COUNT -> the vehicle asks MISSION_REQUEST_INT n -> MISSION_ITEM_INT n
  ... -> MISSION_ACK. A legacy MISSION_REQUEST is answered with MISSION_ITEM_INT
  too. When the vehicle goes quiet for ``item_timeout`` the last message is sent
  again (MISSION_COUNT before the first request, else the last item), up to
  ``retries`` times. A MISSION_ACK with an error raises :class:`MissionError`
  with the MAV_MISSION_RESULT name (and the vehicle's last STATUSTEXT).
- download: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT n ->
  MISSION_ITEM_INT n (a legacy MISSION_ITEM is accepted) ... -> MISSION_ACK sent.
- clear: MISSION_CLEAR_ALL -> MISSION_ACK.
- set current: MISSION_SET_CURRENT -> MISSION_CURRENT with that seq.
- start: mode AUTO_MISSION (MAV_CMD_DO_SET_MODE 1, 4, 4) or MAV_CMD_MISSION_START.
  On the ground, a mission whose current item is NAV_TAKEOFF is started by
  arming and switching to AUTO_MISSION (PX4 takes off from the mission);
  otherwise the vehicle is armed and takes off with MAV_CMD_NAV_TAKEOFF first.
- fly: upload, start, follow MISSION_CURRENT / MISSION_ITEM_REACHED /
  GLOBAL_POSITION_INT, done when the last item is reached and the vehicle has
  landed and disarmed.

Replies are matched to us: mission messages must be addressed to our system
(and component, or 0) and come from the vehicle we connected to. UDP may
duplicate: a stale MISSION_ACK ACCEPTED before the last item was asked for is
ignored, a repeated request is answered again.

Command line (wired as ``trisitl gcs mission ...``; also ``python -m gcs_scripts.mission ...``)::

    upload FILE | download [--out FILE] | clear | set-current SEQ | start | fly FILE
      [--url udpin:127.0.0.1:14550] [--timeout S]

FILE is a QGroundControl ``.plan`` or a ``QGC WPL 110`` file
(:mod:`gcs_scripts.mission_files`). Exit 0 on success, 1 with a one-line reason
on a failure, 2 on bad arguments or a malformed file.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any
from dataclasses import dataclass, field

from gcs_scripts.mission_files import (
    CMD_DO_JUMP,
    CMD_NAV_LAND,
    CMD_NAV_RETURN_TO_LAUNCH,
    CMD_NAV_TAKEOFF,
    FRAME_GLOBAL,
    FRAME_GLOBAL_INT,
    RELATIVE_ALT_FRAMES,
    Mission,
    MissionFileError,
    MissionItem,
    is_nav_command,
    normalise,
    read_mission,
    write_mission,
)
from gcs_scripts.vehicle import (
    Deadline,
    GcsError,
    Vehicle,
    add_signing_argument,
    mavlink,
    mode_name,
    px4_custom_mode,
    signing_key_of,
)

DEFAULT_URL = "udpin:127.0.0.1:14550"
MISSION_TYPE_MISSION = 0  # MAV_MISSION_TYPE_MISSION
ITEM_TIMEOUT_S = 1.5  # MAVLink's default mission-protocol timeout
RETRIES = 5
AUTO_MISSION = px4_custom_mode("AUTO_MISSION")


def result_name(code: int) -> str:
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(code)
    return entry.name if entry is not None and entry.name else f"MAV_MISSION_RESULT {code}"


class MissionError(GcsError):
    """A failed mission operation; ``result`` is the vehicle's MAV_MISSION_RESULT when it sent one."""

    def __init__(self, text: str, result: int | None = None):
        super().__init__(text)
        self.result = result


# ====================================================================== protocol
class MissionClient:
    """Mission transfers with one vehicle (``vehicle.connect()`` done)."""

    def __init__(
        self,
        vehicle: Vehicle,
        item_timeout: float = ITEM_TIMEOUT_S,
        retries: int = RETRIES,
        mission_type: int = MISSION_TYPE_MISSION,
    ):
        self.v = vehicle
        self.item_timeout = item_timeout
        self.retries = retries
        self.mission_type = mission_type
        self.saw_request_int = False  # the vehicle asked with MISSION_REQUEST_INT at least once
        self.saw_legacy_request = False
        self.log: list[str] = []  # what happened, one line per event (for failures and tests)

    # ---------------------------------------------------------------- plumbing
    @property
    def mav(self):
        return self.v.master.mav

    def _ts(self) -> tuple[int, int]:
        return self.v.target_system, self.v.target_component

    def _for_us(self, m) -> bool:
        mav = self.mav
        ts = getattr(m, "target_system", 0)
        tc = getattr(m, "target_component", 0)
        if ts not in (0, mav.srcSystem) or tc not in (0, mav.srcComponent):
            return False
        mt = getattr(m, "mission_type", MISSION_TYPE_MISSION)
        return mt == self.mission_type

    def _recv(self, types, timeout: float, condition=None):
        def ok(m):
            if m.get_type() in ("MISSION_CURRENT", "MISSION_ITEM_REACHED"):  # broadcast, no target fields
                return condition is None or condition(m)
            return self._for_us(m) and (condition is None or condition(m))

        return self.v.recv(types, timeout, ok)

    def _reason(self) -> str:
        t = self.v.statustexts[-1] if self.v.statustexts else ""
        return f" (vehicle says: {t!r})" if t else ""

    def _ask(self, send, types: list[str], refused: str, condition=None):
        """``send()``, then wait for one of ``types``, up to ``retries + 1`` times. A MISSION_ACK
        ACCEPTED is a stale answer (ask again); any other MISSION_ACK raises ``refused``. Returns the
        message, or None when none came."""
        for _ in range(self.retries + 1):
            send()
            m = self._recv([*types, "MISSION_ACK"], self.item_timeout, condition)
            if m is None:
                continue
            if m.get_type() == "MISSION_ACK":
                if m.type == mavlink.MAV_MISSION_ACCEPTED:
                    continue
                raise self._nack(refused, m)
            return m
        return None

    def _nack(self, what: str, ack) -> MissionError:
        return MissionError(f"{what}: vehicle answered MISSION_ACK {result_name(ack.type)}{self._reason()}", ack.type)

    def send_item(self, item: MissionItem) -> None:
        """One MISSION_ITEM_INT for ``item`` (its own seq)."""
        ts, tc = self._ts()
        x, y = item.wire_x_y()
        self.mav.mission_item_int_send(
            ts,
            tc,
            item.seq,
            item.frame,
            item.command,
            item.current,
            item.autocontinue,
            item.param1,
            item.param2,
            item.param3,
            item.param4,
            x,
            y,
            item.z,
            self.mission_type,
        )

    def send_count(self, count: int) -> None:
        self.mav.mission_count_send(*self._ts(), count, self.mission_type)

    # ------------------------------------------------------------------ upload
    def upload(self, items: list[MissionItem], progress=None) -> None:
        """Replace the vehicle's mission by ``items`` (renumbered 0..n-1, one current). Raises MissionError."""
        items = normalise(items)
        n = len(items)
        self.send_count(n)
        last: tuple[str, Any] = ("count", None)  # what was sent last: ("count", None) or ("item", seq)
        quiet = 0
        asked: set[int] = set()
        self.log.append(f"upload: MISSION_COUNT {n}")
        while True:
            m = self._recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], self.item_timeout)
            if m is None:
                quiet += 1
                if quiet > self.retries:
                    waiting = (
                        f"a request for item {max(asked) + 1 if asked else 0}" if len(asked) < n else "MISSION_ACK"
                    )
                    raise MissionError(
                        f"upload: no answer from the vehicle after {self.retries} resends of "
                        f"{'MISSION_COUNT' if last[0] == 'count' else f'item {last[1]}'} "
                        f"(waiting for {waiting}, {len(asked)} of {n} items asked for)" + self._reason()
                    )
                if last[0] == "count":
                    self.send_count(n)
                else:
                    self.send_item(items[last[1]])
                self.log.append(f"upload: timeout, resent {last[0]} {last[1] if last[1] is not None else n}")
                continue
            t = m.get_type()
            if t == "MISSION_ACK":
                if m.type == mavlink.MAV_MISSION_ACCEPTED:
                    if len(asked) >= n:
                        self.log.append("upload: MISSION_ACK ACCEPTED")
                        return
                    self.log.append(f"upload: ignored a stale MISSION_ACK ACCEPTED ({len(asked)} of {n} asked)")
                    continue
                raise self._nack(f"upload of {n} items refused" + (f" after {len(asked)} items" if asked else ""), m)
            seq = m.seq
            if t == "MISSION_REQUEST_INT":
                self.saw_request_int = True
            else:
                self.saw_legacy_request = True
            if not 0 <= seq < n:
                raise MissionError(f"upload: the vehicle asked for item {seq} of a {n}-item mission")
            self.send_item(items[seq])
            asked.add(seq)
            last = ("item", seq)
            quiet = 0
            self.log.append(f"upload: {t} {seq} -> MISSION_ITEM_INT {seq}")
            if progress is not None:
                progress(seq, n)

    # ---------------------------------------------------------------- download
    def download(self) -> list[MissionItem]:
        ts, tc = self._ts()
        mav = self.mav
        m = self._ask(
            lambda: mav.mission_request_list_send(ts, tc, self.mission_type), ["MISSION_COUNT"], "download refused"
        )
        if m is None:
            raise MissionError(
                f"download: no MISSION_COUNT after {self.retries + 1} MISSION_REQUEST_LIST" + self._reason()
            )
        count = m.count
        self.log.append(f"download: MISSION_COUNT {count}")
        items: list[MissionItem] = []
        for seq in range(count):
            m = self._ask(
                lambda seq=seq: mav.mission_request_int_send(ts, tc, seq, self.mission_type),
                ["MISSION_ITEM_INT", "MISSION_ITEM"],
                f"download of item {seq} of {count} refused",
                lambda m, seq=seq: m.get_type() == "MISSION_ACK" or m.seq == seq,
            )
            if m is None:
                raise MissionError(
                    f"download: no item {seq} of {count} after {self.retries + 1} requests" + self._reason()
                )
            items.append(MissionItem.from_wire(m))
        mav.mission_ack_send(ts, tc, mavlink.MAV_MISSION_ACCEPTED, self.mission_type)
        self.log.append(f"download: {count} items, MISSION_ACK ACCEPTED sent")
        return items

    # ------------------------------------------------------------ clear, current
    def clear(self) -> None:
        ts, tc = self._ts()
        for _ in range(self.retries + 1):
            self.mav.mission_clear_all_send(ts, tc, self.mission_type)
            m = self._recv("MISSION_ACK", self.item_timeout)
            if m is None:
                continue
            if m.type != mavlink.MAV_MISSION_ACCEPTED:
                raise self._nack("clear refused", m)
            return
        raise MissionError(f"clear: no MISSION_ACK after {self.retries + 1} MISSION_CLEAR_ALL" + self._reason())

    def set_current(self, seq: int) -> None:
        """MISSION_SET_CURRENT; done when MISSION_CURRENT reports ``seq``."""
        ts, tc = self._ts()
        cur = self.v.last.get("MISSION_CURRENT") or self._recv("MISSION_CURRENT", self.item_timeout)
        total = getattr(cur, "total", 0) if cur is not None else 0  # MAVLink 2 extension: the item count
        if cur is not None and 0 < total <= seq and total != 0xFFFF:
            raise MissionError(f"set current: item {seq} does not exist (the mission has {total} items)")
        if self._ask(
            lambda: self.mav.mission_set_current_send(ts, tc, seq),
            ["MISSION_CURRENT"],
            f"set current {seq} refused",
            lambda m, seq=seq: m.get_type() == "MISSION_ACK" or m.seq == seq,
        ):
            return
        raise MissionError(f"set current: MISSION_CURRENT never reported item {seq}" + self._reason())

    def current(self, timeout: float = 5.0):
        """The next MISSION_CURRENT (raises on a timeout)."""
        m = self._recv("MISSION_CURRENT", timeout)
        if m is None:
            raise MissionError(f"no MISSION_CURRENT in {timeout:g} s")
        return m


# ======================================================================= flying
def first_nav_item(items: list[MissionItem], start: int = 0) -> MissionItem | None:
    for it in items[start:]:
        if is_nav_command(it.command):
            return it
    return None


def start_mission(
    client: MissionClient,
    items: list[MissionItem] | None = None,
    timeout: float = 60.0,
    use_mission_start: bool = False,
    say=print,
) -> None:
    """Fly the vehicle's mission from its current item; arms and takes off as needed (see the module docstring)."""
    v = client.v
    deadline = Deadline(timeout)
    if items is None:
        items = client.download()
    if not items:
        raise MissionError("the vehicle has no mission")
    cur = v.last.get("MISSION_CURRENT")
    start = cur.seq if cur is not None and 0 <= cur.seq < len(items) else 0
    v.pump(0.3)  # fresh HEARTBEAT / EXTENDED_SYS_STATE
    armed = v.armed
    in_air = armed and v.in_air
    nav = first_nav_item(items, start)

    def enter_mission():
        if use_mission_start:
            v.command(mavlink.MAV_CMD_MISSION_START, start, len(items) - 1, timeout=min(5.0, deadline.left()))
        else:
            v.set_mode("AUTO_MISSION")

    def arm():
        if not armed:
            v.wait_healthy(deadline)
            v.arm()
            say("armed")

    if in_air:
        say(f"in the air: starting the mission at item {start}")
        enter_mission()
    elif nav is not None and nav.command == CMD_NAV_TAKEOFF:
        arm()
        try:  # at once: an armed vehicle that does not take off disarms (COM_DISARM_PRFLT)
            enter_mission()
        except GcsError:
            if not armed:
                try:
                    v.disarm()
                except GcsError:
                    pass
            raise
        say(f"mission started from the ground (item {nav.seq} is NAV_TAKEOFF)")
    else:
        arm()
        v.takeoff()
        say("the mission does not begin with NAV_TAKEOFF: taking off first")
        v.wait_takeoff(deadline)
        enter_mission()
        say(f"airborne: mission started at item {start}")
    v.wait_mode("AUTO_MISSION", deadline)


@dataclass
class FlyResult:
    ok: bool
    reason: str
    reached: list[int] = field(default_factory=list)  # MISSION_ITEM_REACHED seqs, in arrival order (no repeats)
    in_order: bool = True
    currents: list[int] = field(default_factory=list)  # MISSION_CURRENT seqs as they changed
    final_local: tuple[float, float, float] | None = None  # LOCAL_POSITION_NED after landing
    home_local: tuple[float, float, float] | None = None  # HOME_POSITION x, y, z
    texts: list[str] = field(default_factory=list)  # STATUSTEXTs during the flight

    @property
    def distance_from_home_m(self) -> float | None:
        if self.final_local is None or self.home_local is None:
            return None
        return math.hypot(self.final_local[0] - self.home_local[0], self.final_local[1] - self.home_local[1])


def _distance_to(item: MissionItem, v: Vehicle) -> float | None:
    """Straight-line distance from the vehicle to ``item``'s position (None when it has none we can tell)."""
    from trisitl_foundation.geodesy import geodetic_to_ned

    if item.command == CMD_NAV_RETURN_TO_LAUNCH:
        home, pos = v.last.get("HOME_POSITION"), v.last.get("LOCAL_POSITION_NED")
        if home is None or pos is None:
            return None
        return math.dist((home.x, home.y), (pos.x, pos.y))
    if item.is_local:
        pos = v.last.get("LOCAL_POSITION_NED")
        return None if pos is None else math.dist((pos.x, pos.y, pos.z), (item.x, item.y, item.z))
    ll = item.lat_lon_deg()
    gp = v.last.get("GLOBAL_POSITION_INT")
    if ll is None or gp is None or (item.x == 0 and item.y == 0):
        return None
    if item.frame in (FRAME_GLOBAL, FRAME_GLOBAL_INT):
        alt_item, alt_now = item.z, gp.alt * 1e-3
    elif item.frame in RELATIVE_ALT_FRAMES:
        alt_item, alt_now = item.z, gp.relative_alt * 1e-3
    else:
        alt_item = alt_now = 0.0  # terrain frames: horizontal only
    if item.command == CMD_NAV_LAND:
        alt_item = alt_now
    n, e, d = geodetic_to_ned((ll[0], ll[1], alt_item), gp.lat * 1e-7, gp.lon * 1e-7, alt_now)
    return math.sqrt(n * n + e * e + d * d)


def fly(
    client: MissionClient,
    items: list[MissionItem],
    timeout: float = 300.0,
    say=print,
    use_mission_start: bool = False,
    upload: bool = True,
    progress_period: float = 1.0,
    on_message=None,
) -> FlyResult:
    """Upload ``items``, start, follow to the end. Never raises for a failed flight: the result says why.

    ``on_message(msg)`` (optional) sees every message from the vehicle while the mission flies.
    """
    v = client.v
    items = normalise(items)
    n = len(items)
    res = FlyResult(False, "")
    deadline = Deadline(timeout)
    mark = len(v.statustexts)
    if not items:
        res.reason = "the mission is empty"
        return res
    try:
        if upload:
            client.upload(items)
            say(f"uploaded {n} items")
        start_mission(client, items, timeout=deadline.left("the start"), use_mission_start=use_mission_start, say=say)
    except GcsError as exc:
        res.reason = str(exc)
        res.texts = v.statustexts[mark:]
        _abort(v, say)
        return res

    last_item = items[-1]
    lands = any(it.command in (CMD_NAV_LAND, CMD_NAV_RETURN_TO_LAUNCH) for it in items)
    state: dict[str, Any] = {
        "current": None,
        "armed": True,
        "mode": AUTO_MISSION,
        "completed": False,
        "land_sent": False,
        "last_print": -math.inf,
        "texts": len(v.statustexts),
        "disarmed_at": None,
    }

    def complete() -> bool:
        return (n - 1) in res.reached

    def watch(m):
        t = m.get_type()
        for text in v.statustexts[state["texts"] :]:
            say(f"vehicle: {text}")
        state["texts"] = len(v.statustexts)
        if t == "MISSION_CURRENT":
            if m.seq != state["current"]:
                state["current"] = m.seq
                res.currents.append(m.seq)
                if 0 <= m.seq < n:
                    say(f"current item {m.seq}/{n - 1}: {items[m.seq].name}")
        elif t == "MISSION_ITEM_REACHED":
            if not res.reached or res.reached[-1] != m.seq:  # UDP may duplicate
                if res.reached and m.seq <= res.reached[-1] and not _jumps(items):
                    res.in_order = False
                res.reached.append(m.seq)
                name = items[m.seq].name if 0 <= m.seq < n else "?"
                say(f"reached item {m.seq}/{n - 1}: {name}")
        elif t == "HEARTBEAT":
            state["armed"] = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if m.custom_mode != state["mode"]:
                state["mode"] = m.custom_mode
                say(f"mode {mode_name(m.custom_mode)}")
            if not state["armed"] and state["disarmed_at"] is None:
                state["disarmed_at"] = time.monotonic()
        now = time.monotonic()
        if t == "GLOBAL_POSITION_INT" and now - state["last_print"] >= progress_period:
            state["last_print"] = now
            cur = state["current"]
            if cur is not None and 0 <= cur < n:
                d = _distance_to(items[cur], v)
                dist = f", {d:.2f} m to go" if d is not None else ""
                say(f"item {cur}/{n - 1} {items[cur].name}{dist}, altitude {m.relative_alt * 1e-3:.2f} m")

    try:
        while True:
            m = v.recv(None, min(deadline.left(), 0.2))
            if m is not None:
                watch(m)
                if on_message is not None:
                    on_message(m)
            if complete() and not state["completed"]:
                state["completed"] = True
                say("mission complete" + ("" if not state["armed"] else ", waiting for the landing"))
            if state["disarmed_at"] is not None:
                if complete():
                    break
                if time.monotonic() - state["disarmed_at"] > 1.0:  # late MISSION_ITEM_REACHED had its chance
                    res.reason = (
                        f"the vehicle disarmed before the mission completed (reached "
                        f"{res.reached[-1] if res.reached else 'no item'} of 0..{n - 1})"
                    )
                    break
            mode = state["mode"]
            if not state["completed"] and state["armed"] and mode != AUTO_MISSION:
                cur = state["current"]
                ending = (
                    cur is not None and 0 <= cur < n and items[cur].command in (CMD_NAV_LAND, CMD_NAV_RETURN_TO_LAUNCH)
                )
                if not (ending and mode in (px4_custom_mode("AUTO_RTL"), px4_custom_mode("AUTO_LAND"))):
                    res.reason = (
                        f"the vehicle left the mission at item {cur} (now {mode_name(mode)})" + client._reason()
                    )
                    break
            if state["completed"] and state["armed"] and not lands and not state["land_sent"] and v.in_air:
                say(f"the mission ends at item {last_item.seq} without landing: sending NAV_LAND")
                state["land_sent"] = True
                try:
                    v.land()
                except GcsError as exc:
                    res.reason = f"mission complete, but the land command failed: {exc}"
                    break
    except GcsError as exc:
        res.reason = (
            f"{exc} (at item {state['current']}, reached {res.reached[-3:] or 'none'}"
            f"{', mission complete' if complete() else ''}, {'armed' if state['armed'] else 'disarmed'})"
        )
    v.pump(0.3)
    pos, home = v.last.get("LOCAL_POSITION_NED"), v.last.get("HOME_POSITION")
    res.final_local = (pos.x, pos.y, pos.z) if pos is not None else None
    res.home_local = (home.x, home.y, home.z) if home is not None else None
    res.texts = v.statustexts[mark:]
    if not res.reason and complete() and not state["armed"]:
        res.ok = True
        d = res.distance_from_home_m
        res.reason = "mission complete, landed and disarmed" + (f" {d:.2f} m from home" if d is not None else "")
    elif not res.reason:
        res.reason = "the flight ended without completing the mission"
    if not res.ok:
        _abort(v, say)
    return res


def _jumps(items: list[MissionItem]) -> bool:
    return any(it.command == CMD_DO_JUMP for it in items)


def _abort(v: Vehicle, say) -> None:
    """After a failure in flight, do not leave the vehicle flying: one NAV_LAND, no waiting."""
    if v.armed and v.in_air and v.send_land():
        say("sent NAV_LAND")


# ==================================================================== the CLI
class _Usage(Exception):
    """Bad arguments or a malformed file: exit 2."""


def _common(p: argparse.ArgumentParser, timeout: float = 30.0) -> None:
    p.add_argument("--url", default=DEFAULT_URL, help=f"MAVLink connection (default {DEFAULT_URL})")
    p.add_argument(
        "--timeout",
        type=float,
        default=timeout,
        metavar="S",
        help=f"wall-clock seconds for the whole operation (default {timeout:g})",
    )
    add_signing_argument(p)


def _say(text: str) -> None:
    print(f"mission: {text}", flush=True)


def _read(path: str) -> Mission:
    try:
        return read_mission(path)
    except MissionFileError as exc:
        raise _Usage(str(exc)) from None


def _main(args, body) -> int:
    """Connect, run ``body(vehicle, client, deadline)``; map errors to the exit codes."""
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        print("mission: error: --timeout must be > 0", file=sys.stderr)
        return 2
    v = None
    try:
        pre = getattr(args, "_pre", None)
        loaded = pre() if pre is not None else None
        try:
            v = Vehicle(args.url, timeout=args.timeout, signing_key=signing_key_of(args))
        except GcsError:
            raise
        except Exception as exc:  # noqa: BLE001 - pymavlink: OSError, serial errors, ...
            raise GcsError(f"cannot open {args.url}: {exc}") from None
        deadline = Deadline(args.timeout)
        try:
            v.connect(deadline)
        except GcsError:
            raise GcsError(f"no vehicle heartbeat on {args.url} in {args.timeout:g} s") from None
        client = MissionClient(v)
        return body(v, client, deadline, loaded)
    except _Usage as exc:
        print(f"mission: error: {exc}", file=sys.stderr, flush=True)
        return 2
    except GcsError as exc:
        print(f"mission: failed: {exc}", file=sys.stderr, flush=True)
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        if v is not None:
            v.close()


# upload
def add_upload_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="QGroundControl .plan or QGC WPL 110 file")
    _common(p)


def run_upload(args) -> int:
    args._pre = lambda: _read(args.file)

    def body(v, client, deadline, mission):
        client.upload(mission.items)
        _say(f"uploaded {len(mission.items)} items from {args.file}")
        return 0

    return _main(args, body)


# download
def add_download_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", metavar="FILE", help="write the mission here (.plan, else QGC WPL 110)")
    _common(p)


def run_download(args) -> int:
    def body(v, client, deadline, _):
        items = client.download()
        for it in items:
            print(it.describe())
        _say(f"downloaded {len(items)} items")
        if args.out:
            home = v.last.get("HOME_POSITION")
            if home is None:  # plannedHomePosition / the WPL home line; written without one if none comes
                try:
                    v.command(
                        mavlink.MAV_CMD_REQUEST_MESSAGE,
                        mavlink.MAVLINK_MSG_ID_HOME_POSITION,
                        check=False,
                        timeout=1.0,
                        retries=1,
                    )
                except GcsError:
                    pass
                home = v.recv("HOME_POSITION", min(2.0, deadline.left()))
            h = (home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3) if home is not None else None
            try:
                write_mission(args.out, Mission(items, h))
            except OSError as exc:
                raise GcsError(f"cannot write {args.out}: {exc}") from None
            _say(f"wrote {args.out}")
        return 0

    return _main(args, body)


# clear
def add_clear_arguments(p: argparse.ArgumentParser) -> None:
    _common(p)


def run_clear(args) -> int:
    def body(v, client, deadline, _):
        client.clear()
        _say("mission cleared")
        return 0

    return _main(args, body)


# set-current
def add_set_current_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("seq", type=int, metavar="SEQ", help="the item to fly next")
    _common(p)


def run_set_current(args) -> int:
    def body(v, client, deadline, _):
        if args.seq < 0:
            raise _Usage("SEQ must be >= 0")
        client.set_current(args.seq)
        _say(f"current item is {args.seq}")
        return 0

    return _main(args, body)


# start
def add_start_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--mission-start", action="store_true", help="start with MAV_CMD_MISSION_START instead of mode AUTO_MISSION"
    )
    _common(p, timeout=60.0)


def run_start(args) -> int:
    def body(v, client, deadline, _):
        start_mission(client, None, timeout=deadline.left(), use_mission_start=args.mission_start, say=_say)
        _say("in AUTO_MISSION")
        return 0

    return _main(args, body)


# fly
def add_fly_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="QGroundControl .plan or QGC WPL 110 file")
    p.add_argument(
        "--mission-start", action="store_true", help="start with MAV_CMD_MISSION_START instead of mode AUTO_MISSION"
    )
    _common(p, timeout=600.0)


def run_fly(args) -> int:
    args._pre = lambda: _read(args.file)

    def body(v, client, deadline, mission):
        res = fly(client, mission.items, timeout=deadline.left(), say=_say, use_mission_start=args.mission_start)
        if not res.ok:
            raise GcsError(res.reason)
        _say(res.reason)
        return 0

    return _main(args, body)


SUBCOMMANDS = {  # name -> (add_arguments, run, help)
    "upload": (add_upload_arguments, run_upload, "upload a .plan / QGC WPL 110 mission to the vehicle"),
    "download": (add_download_arguments, run_download, "download the vehicle's mission (print it, or --out FILE)"),
    "clear": (add_clear_arguments, run_clear, "clear the vehicle's mission"),
    "set-current": (add_set_current_arguments, run_set_current, "make item SEQ the current one"),
    "start": (add_start_arguments, run_start, "start the vehicle's mission (arms and takes off if needed)"),
    "fly": (add_fly_arguments, run_fly, "upload FILE, fly it to the end: landed and disarmed"),
}


def add_subcommands(parser: argparse.ArgumentParser) -> None:
    """``parser`` gets the mission subcommands (each sets ``func``)."""
    sub = parser.add_subparsers(dest="mission_command", required=True)
    for name, (add, run, help_) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        add(p)
        p.set_defaults(func=run)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="mission", description=__doc__.split("\n\n")[0])
    add_subcommands(p)
    args = p.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
