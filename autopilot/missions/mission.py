"""Missions, pure: items, validation, storage, leg references and execution.

No sockets and no MAVLink library: command and frame numbers are the
MAVLink enum values (MAV_CMD, MAV_FRAME), kept as data. The shell
(``autopilot/mavlink/mission_protocol.py``) moves items over the wire.

Progress (:class:`MissionProgress`) walks the items from the current one; the
navigator's mission mode (``autopilot/navigator/mission.py``) flies a leg to
each, with one of two references:

- ``linear`` (``TRI_MIS_REF = 1``): the paper's reference (section 4.2):
  constant speed along the leg from its first instant, the velocity jumping
  at the corners, the acceleration fed forward as the backward difference of
  the velocity over one control step, saturated at ``accel_limit``; exactly
  :class:`autopilot.motion_planning.reference.PiecewiseLinearReference` over a leg.
- PX4's (``TRI_MIS_REF = 0``, the default for real flights): a waypoint
  with no hold time before another waypoint or loiter item flown through at
  PX4's corner speed (``autopilot/motion_planning/auto_trajectory.py``, reached once the
  vehicle is within the acceptance radius); a stop as a jerk-limited
  rest-to-rest profile (:class:`SmoothLeg`), or braked to from speed.

A waypoint where the vehicle stops is reached when the reference has arrived
and the vehicle is within the acceptance radius; then it holds ``param1``
seconds.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

from trisitl_foundation.geodesy import geodetic_to_ned
from trisitl_foundation.rotations import Vec3

from autopilot.system.events import EventQueue, MissionItemReached
from autopilot.system.storage import write_json_atomic

# MAV_CMD values
NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
DO_JUMP = 177
DO_CHANGE_SPEED = 178
COMPONENT_ARM_DISARM = 400  # as a mission item (PX4): param1 1 arm, 0 disarm; param2 21196 force
DO_SET_ACTUATOR = 187  # param1..6 the values of Actuator Set 1..6, param7 (z) the set's index (PX4: 0 only)
DO_ITEMS = (DO_JUMP, DO_CHANGE_SPEED, COMPONENT_ARM_DISARM, DO_SET_ACTUATOR)  # carried out on the way, no flight time
COMMAND_NAMES = {
    NAV_WAYPOINT: "NAV_WAYPOINT",
    NAV_LOITER_UNLIM: "NAV_LOITER_UNLIM",
    NAV_LOITER_TIME: "NAV_LOITER_TIME",
    NAV_RETURN_TO_LAUNCH: "NAV_RETURN_TO_LAUNCH",
    NAV_LAND: "NAV_LAND",
    NAV_TAKEOFF: "NAV_TAKEOFF",
    DO_JUMP: "DO_JUMP",
    DO_CHANGE_SPEED: "DO_CHANGE_SPEED",
    COMPONENT_ARM_DISARM: "COMPONENT_ARM_DISARM",
    DO_SET_ACTUATOR: "DO_SET_ACTUATOR",
}
NAV_COMMANDS = {NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF}
PROGRESS_COMMANDS = NAV_COMMANDS - {NAV_TAKEOFF}  # items that take flight time even when flown in the air
PROGRESS_WRITE_PERIOD = 1.0  # s of plant time between writes of the current item (a loop must not wear the disk)

# MAV_FRAME values
FRAME_GLOBAL = 0
FRAME_LOCAL_NED = 1
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
GLOBAL_FRAMES = {FRAME_GLOBAL, FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT}
RELATIVE_FRAMES = {FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT}
SUPPORTED_FRAMES = GLOBAL_FRAMES | {FRAME_LOCAL_NED, FRAME_MISSION}

# MAV_MISSION_RESULT values (tests/test_mission_protocol.py checks all these numbers against pymavlink)
MISSION_ERROR = 1
MISSION_UNSUPPORTED_FRAME = 2
MISSION_UNSUPPORTED = 3
MISSION_INVALID_PARAM1 = 6
MISSION_INVALID_PARAM2 = 7
MISSION_INVALID_PARAM5_X = 10
MISSION_INVALID_PARAM6_Y = 11
MISSION_INVALID_PARAM7 = 12

MAX_ITEMS = 1000


@dataclass(frozen=True)
class MissionItem:
    """One item as MISSION_ITEM_INT carries it: global x/y in degE7, LOCAL_NED x/y in metres."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: float
    y: float
    z: float

    @property
    def name(self) -> str:
        return COMMAND_NAMES.get(self.command, f"command {self.command}")


def validate_item(item: MissionItem) -> tuple[int, str] | None:
    """None when the vehicle can fly the item, else (MAV_MISSION_RESULT, reason)."""
    cmd = item.command
    if cmd not in COMMAND_NAMES:
        return MISSION_UNSUPPORTED, f"item {item.seq}: command {cmd} not supported"
    if cmd in NAV_COMMANDS and cmd != NAV_RETURN_TO_LAUNCH:
        if item.frame not in SUPPORTED_FRAMES - {FRAME_MISSION}:
            return MISSION_UNSUPPORTED_FRAME, f"item {item.seq} {item.name}: frame {item.frame} not supported"
        if not math.isfinite(item.z) and cmd not in (NAV_LAND,):
            return MISSION_INVALID_PARAM7, f"item {item.seq} {item.name}: altitude not finite"
        if item.frame in GLOBAL_FRAMES:
            lat, lon = item.x * 1e-7, item.y * 1e-7
            land_here = cmd in (NAV_LAND, NAV_TAKEOFF) and item.x == 0 and item.y == 0
            if not land_here:
                if not (math.isfinite(lat) and -90.0 <= lat <= 90.0):
                    return MISSION_INVALID_PARAM5_X, f"item {item.seq} {item.name}: latitude out of range"
                if not (math.isfinite(lon) and -180.0 <= lon <= 180.0):
                    return MISSION_INVALID_PARAM6_Y, f"item {item.seq} {item.name}: longitude out of range"
        elif not (math.isfinite(item.x) and math.isfinite(item.y)):
            return MISSION_INVALID_PARAM5_X, f"item {item.seq} {item.name}: position not finite"
    if cmd in (NAV_WAYPOINT, NAV_LOITER_TIME) and not (math.isfinite(item.param1) and item.param1 >= 0.0):
        return MISSION_INVALID_PARAM1, f"item {item.seq} {item.name}: hold time must be >= 0"
    if cmd == NAV_WAYPOINT and not (math.isfinite(item.param2) and item.param2 >= 0.0):
        return MISSION_INVALID_PARAM2, f"item {item.seq} {item.name}: acceptance radius must be >= 0"
    if cmd == DO_CHANGE_SPEED and not (math.isfinite(item.param2) and -2.0 <= item.param2 <= 20.0):
        return MISSION_INVALID_PARAM2, f"item {item.seq} DO_CHANGE_SPEED: speed {item.param2} out of range"
    if cmd == COMPONENT_ARM_DISARM and item.param1 not in (0.0, 1.0):
        return MISSION_INVALID_PARAM1, f"item {item.seq} COMPONENT_ARM_DISARM: param1 must be 0 or 1"
    if cmd == DO_JUMP and not (math.isfinite(item.param1) and item.param1 >= 0 and math.isfinite(item.param2)):
        return MISSION_INVALID_PARAM1, f"item {item.seq} DO_JUMP: target and repeat count must be numbers"
    return None


def validate_mission(items: list[MissionItem]) -> tuple[int, str] | None:
    for it in items:
        bad = validate_item(it)
        if bad is not None:
            return bad
    for it in items:
        if it.command == DO_JUMP and int(it.param1) >= len(items):
            return MISSION_INVALID_PARAM1, f"item {it.seq} DO_JUMP: target {int(it.param1)} beyond the mission"
        if it.command == DO_JUMP and int(it.param1) <= it.seq and it.param2 != 0:
            # a jump back must fly something on the way: a waypoint, loiter or landing (a takeoff
            # done in the air takes no time), else the loop spins once per control step
            loop = items[int(it.param1) : it.seq]
            if not any(i.command in PROGRESS_COMMANDS for i in loop):
                return MISSION_INVALID_PARAM1, (
                    f"item {it.seq} DO_JUMP: the loop back to item {int(it.param1)} flies no waypoint"
                )
    return None


class MissionStore:
    """The accepted mission (or fence, or rally points) and its current item, persisted atomically as JSON."""

    def __init__(self, path: Path | None = None, validate=validate_mission):
        """``validate``: the check of a whole item list (the mission's; the fence's and rally
        points' for those stores, ``autopilot/missions/fence_rally.py``), applied to what is loaded."""
        self.path = Path(path) if path is not None else None
        self.validate = validate
        self.items: list[MissionItem] = []
        self.current = 0
        self.load_warning = ""
        if self.path is not None and self.path.exists():
            try:
                data = json.loads(self.path.read_text())
                items = [MissionItem(**d) for d in data["items"]]
                if self.validate(items) is None and [i.seq for i in items] == list(range(len(items))):
                    self.items = items
                    self.current = min(int(data.get("current", 0)), max(0, len(items) - 1))
                else:
                    self.load_warning = f"{self.path}: stored items invalid; ignored"
            except (OSError, ValueError, KeyError, TypeError) as exc:
                self.load_warning = f"{self.path}: unreadable mission ({exc}); ignored"

    def replace(self, items: list[MissionItem]) -> None:
        self.items = list(items)
        flagged = [i.seq for i in items if i.current]
        self.current = flagged[0] if flagged else 0
        self.save()

    def save(self) -> None:
        if self.path is not None:
            write_json_atomic(self.path, {"current": self.current, "items": [asdict(i) for i in self.items]})


# ----------------------------------------------------------------- legs
class LinearLeg:
    """Constant speed from ``start`` to ``end`` (the paper's interpolation)."""

    def __init__(self, start: Vec3, end: Vec3, speed: float):
        self.start, self.end = start, end
        d = [e - s for s, e in zip(start, end)]
        self.length = math.sqrt(sum(c * c for c in d))
        self.speed = max(speed, 1e-3)
        self.u = tuple(c / self.length for c in d) if self.length > 1e-9 else (0.0, 0.0, 0.0)
        self.duration = self.length / self.speed

    def sample(self, t: float) -> tuple[Vec3, Vec3]:
        if t >= self.duration:
            return self.end, (0.0, 0.0, 0.0)
        s = self.speed * max(t, 0.0)
        u = self.u
        return (self.start[0] + u[0] * s, self.start[1] + u[1] * s, self.start[2] + u[2] * s), (
            u[0] * self.speed,
            u[1] * self.speed,
            u[2] * self.speed,
        )


class SmoothLeg:
    """Jerk-limited rest-to-rest motion along a straight leg.

    Seven-segment profile (jerk +j, 0, -j; cruise; -j, 0, +j), time-optimal
    for the speed, acceleration and jerk limits; when the leg is too short
    to reach them, the peak speed (and acceleration) drop accordingly.
    """

    def __init__(self, start: Vec3, end: Vec3, v_max: float, a_max: float, j_max: float):
        self.start, self.end = start, end
        d = [e - s for s, e in zip(start, end)]
        L = math.sqrt(sum(c * c for c in d))
        self.length = L
        self.u = tuple(c / L for c in d) if L > 1e-9 else (0.0, 0.0, 0.0)
        v, a, j = max(v_max, 1e-3), max(a_max, 1e-3), max(j_max, 1e-3)
        tj, ta = self._accel_times(v, a, j)
        if L < v * ta:  # the cruise speed is not reached: find the peak speed
            v_a = 0.5 * a * (-(a / j) + math.sqrt((a / j) ** 2 + 4.0 * L / a))  # with a_max reached
            if v_a * j >= a * a:
                v = v_a
            else:
                v = (L * math.sqrt(j) / 2.0) ** (2.0 / 3.0)
            tj, ta = self._accel_times(v, a, j)
        self.v, self.j, self.tj, self.ta = v, j, tj, ta
        self.a = j * tj
        self.tv = max(0.0, L / v - ta) if L > 1e-9 else 0.0
        self.duration = 2.0 * ta + self.tv if L > 1e-9 else 0.0
        self.s_acc = self._accel_phase(ta)[0]

    @staticmethod
    def _accel_times(v: float, a: float, j: float) -> tuple[float, float]:
        if v * j >= a * a:
            tj = a / j
            return tj, tj + v / a
        tj = math.sqrt(v / j)
        return tj, 2.0 * tj

    def _accel_phase(self, t: float) -> tuple[float, float, float]:
        """(s, v, a) at ``t`` in [0, ta] of the acceleration phase from rest."""
        j, tj, ta = self.j, self.tj, self.ta
        a_p = j * tj
        if t <= tj:
            return j * t**3 / 6.0, 0.5 * j * t * t, j * t
        s1, v1 = j * tj**3 / 6.0, 0.5 * j * tj * tj
        tc = ta - 2.0 * tj  # constant acceleration
        if t <= tj + tc:
            tau = t - tj
            return s1 + v1 * tau + 0.5 * a_p * tau * tau, v1 + a_p * tau, a_p
        s2, v2 = s1 + v1 * tc + 0.5 * a_p * tc * tc, v1 + a_p * tc
        tau = min(t - tj - tc, tj)
        return (
            s2 + v2 * tau + 0.5 * a_p * tau * tau - j * tau**3 / 6.0,
            v2 + a_p * tau - 0.5 * j * tau * tau,
            a_p - j * tau,
        )

    def sample_full(self, t: float) -> tuple[Vec3, Vec3, Vec3]:
        if t >= self.duration or self.length <= 1e-9:
            return self.end, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        t = max(t, 0.0)
        if t <= self.ta:
            s, v, a = self._accel_phase(t)
        elif t <= self.ta + self.tv:
            s, v, a = self.s_acc + self.v * (t - self.ta), self.v, 0.0
        else:
            s_r, v, a = self._accel_phase(self.duration - t)
            s, a = self.length - s_r, -a
        u = self.u
        return (
            (self.start[0] + u[0] * s, self.start[1] + u[1] * s, self.start[2] + u[2] * s),
            (u[0] * v, u[1] * v, u[2] * v),
            (u[0] * a, u[1] * a, u[2] * a),
        )


# --------------------------------------------------------------- progress
class MissionProgress:
    """Where the vehicle is in the stored mission: the current item, DO_JUMP counts, the
    speed set by DO_CHANGE_SPEED, finished or not. Pure (geodetic origin and home come in as
    arguments); items reached go out as MissionItemReached events. Only its own methods
    change it; the navigator's mission mode flies the legs."""

    def __init__(self, store: MissionStore, events: EventQueue):
        self.store = store
        self.events = events
        self.finished = False
        self.jumps: dict[int, int] = {}
        self.jumps_done = 0  # DO_JUMPs carried out, all told (the mission mode watches for loops)
        self.speed: float | None = None
        self.arm_request: tuple[float, float] | None = None  # a COMPONENT_ARM_DISARM item's (param1, param2)
        self.actuator_requests: list[tuple] = []  # DO_SET_ACTUATOR items' param1..7: the flight stack sets them
        self.unsaved = False  # the current item moved since the last write
        self._saved_t = -math.inf

    def flush(self, t: float, force: bool = False) -> None:
        """Write the current item if it moved, at most once per PROGRESS_WRITE_PERIOD of plant
        time (``force``: now, e.g. disarmed). The shell calls it (the node's housekeeping): the
        per-sample path never writes a file."""
        if self.unsaved and (force or t - self._saved_t >= PROGRESS_WRITE_PERIOD):
            self._save(t)

    def _save(self, t: float | None = None) -> None:
        self.store.save()
        self.unsaved = False
        if t is not None:
            self._saved_t = t

    def restart(self) -> None:
        self.finished = False
        self.jumps = {}

    def set_current(self, seq: int) -> bool:
        if not (0 <= seq < len(self.store.items)):
            return False
        self.store.current = seq
        self.unsaved = True  # the user's choice: written at the shell's next flush, not held back by the period
        self._saved_t = -math.inf
        self.finished = False
        return True

    @property
    def item(self) -> MissionItem | None:
        items = self.store.items
        c = self.store.current
        return items[c] if 0 <= c < len(items) else None

    @property
    def started(self) -> bool:
        return self.store.current > 0

    def target_ned(self, item: MissionItem, origin, home: Vec3, here: Vec3) -> Vec3:
        """Item position in local NED; (0, 0) lat/lon on takeoff/land means here."""
        if item.frame in GLOBAL_FRAMES:
            if item.x == 0 and item.y == 0 and item.command in (NAV_TAKEOFF, NAV_LAND):
                n, e = here[0], here[1]
            else:
                n, e, _ = geodetic_to_ned(origin, item.x * 1e-7, item.y * 1e-7, origin[2])
            if item.command == NAV_LAND:
                d = here[2]
            elif item.frame in RELATIVE_FRAMES:
                d = home[2] - item.z
            else:
                d = origin[2] - item.z
            return (n, e, d)
        return (item.x, item.y, item.z if item.command != NAV_LAND else here[2])

    def next_position_item(self) -> MissionItem | None:
        """The item flown after the current one, looked at without carrying anything out: DO_CHANGE_SPEED
        and DO_SET_ACTUATOR passed over, a DO_JUMP followed as :meth:`goto` would (PX4's next position
        item of the setpoint triplet); None after the last item or before a COMPONENT_ARM_DISARM (the
        vehicle stops for it)."""
        items = self.store.items
        jumps = dict(self.jumps)
        seq = self.store.current + 1
        for _ in range(10 * len(items)):
            if not 0 <= seq < len(items):
                return None
            it = items[seq]
            if it.command not in DO_ITEMS:
                return it
            if it.command in (DO_CHANGE_SPEED, DO_SET_ACTUATOR):
                seq += 1
            elif it.command == DO_JUMP:
                done = jumps.get(seq, 0)
                if it.param2 < 0 or done < int(it.param2):
                    jumps[seq] = done + 1
                    seq = int(it.param1)
                else:
                    seq += 1
            else:
                return None
        return None

    def stop(self) -> None:
        """End the mission where it is (a loop that flies nothing): finished, the current item kept."""
        self.finished = True
        self.unsaved = True

    def advance(self) -> None:
        """The current item is done: report it and move on."""
        self.events.put(MissionItemReached(self.store.current))
        self.goto(self.store.current + 1)

    def goto(self, seq: int) -> None:
        """Make ``seq`` current, first carrying out the DO items from there on."""
        items = self.store.items
        guard = 0
        while seq < len(items) and items[seq].command in DO_ITEMS and guard < 10 * len(items):
            guard += 1
            it = items[seq]
            self.events.put(MissionItemReached(seq))
            if it.command == DO_CHANGE_SPEED:
                self.speed = it.param2 if it.param2 > 0 else None
                seq += 1
                continue
            if it.command == COMPONENT_ARM_DISARM:  # the commander carries it out (Commander.step)
                self.arm_request = (it.param1, it.param2)
                seq += 1
                continue
            if it.command == DO_SET_ACTUATOR:  # the flight stack's actuator set takes it (FlightStack.control_step)
                self.actuator_requests.append((it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z))
                seq += 1
                continue
            done = self.jumps.get(seq, 0)  # DO_JUMP: param1 target, param2 repeats (-1: forever)
            if it.param2 < 0 or done < int(it.param2):
                self.jumps[seq] = done + 1
                self.jumps_done += 1
                seq = int(it.param1)
            else:
                seq += 1
        if seq >= len(items) or guard >= 10 * len(items):
            self.finished = True
            seq = len(items) - 1
        self.store.current = seq
        self.unsaved = True  # written by flush, at most once per PROGRESS_WRITE_PERIOD
