"""Assertions over a recorded flight: what a mission test checks.

A :class:`Flight` is what one mission flight left behind, read after the
flight from the autopilot's ``.tlog`` (:func:`read_tlog`):

- ``track``: the plant's **ground truth**, HIL_STATE_QUATERNION (about 250
  samples per simulated second), as ``(t, n, e, d)``: simulated seconds and
  metres NED about ``home``. The plant sends it to the autopilot only, so it
  is in the autopilot's ``.tlog`` and not on the ground-station link; its
  latitude / longitude are degE7 (about 1 cm) and its altitude mm, converted
  with :func:`trisitl_foundation.geodesy.geodetic_to_ned` about the home.
- ``home``: the vehicle's home (HOME_POSITION, where it armed), the origin of
  the NED frame; ``home_local`` is the same point in the autopilot's local
  frame (LOCAL_POSITION_NED's).
- ``reached``: MISSION_ITEM_REACHED ``(t, seq)``; ``texts``: STATUSTEXT
  ``(t, severity, text)``; ``heartbeats``: ``(t, armed, custom_mode,
  system_status)`` whenever one of them changed; ``landed_states``:
  EXTENDED_SYS_STATE ``(t, landed_state)`` on change. Times are simulated
  seconds (the .tlog's clock is the plant's).
- ``path``: the :class:`PlannedPath` of the mission that was flown.

The planned path (:func:`planned_path`) is the polyline the vehicle is meant
to fly, built the way the autopilot flies the items (``docs/missions.md``):
the start point (home, on the ground), the vertical climb of NAV_TAKEOFF (or
of the takeoff to MIS_TAKEOFF_ALT the ground station commands when the
mission has none), a straight line to each NAV_WAYPOINT / NAV_LOITER_* point,
for NAV_LAND a level line to the landing point then the vertical descent to
the ground, for NAV_RETURN_TO_LAUNCH the climb to the return altitude (when
lower: RTL_RETURN_ALT, or within RTL_MIN_DIST of home RTL_CONE_ANG's cone, as
the autopilot computes it), the level return and the descent at home, and the descent in place
when the mission ends without landing (the ground station then sends
NAV_LAND). DO_JUMP is unrolled (its repeat count), DO_CHANGE_SPEED does not
move the path. Because the climb and the descent are segments of the
polyline, nothing is ignored: the **path deviation** is, for every
ground-truth sample from arming to disarming, the 3-D distance to the nearest
point of the polyline, and its maximum is reported (with where and when).

Every ``assert_*`` helper returns the number it measured and raises
:class:`FlightCheckError` (an ``AssertionError``, so pytest shows it as a
failed assertion) with a sentence saying what was wrong. :func:`evaluate`
runs a set of expectations at once and returns :class:`CheckResult` rows
(what ``trisitl check`` reports).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

from gcs_scripts.mission_files import (
    CMD_DO_JUMP,
    CMD_NAV_LAND,
    CMD_NAV_LOITER_TIME,
    CMD_NAV_LOITER_TURNS,
    CMD_NAV_LOITER_UNLIM,
    CMD_NAV_RETURN_TO_LAUNCH,
    CMD_NAV_TAKEOFF,
    CMD_NAV_WAYPOINT,
    FRAME_GLOBAL,
    FRAME_GLOBAL_INT,
    FRAME_LOCAL_NED,
    RELATIVE_ALT_FRAMES,
    MissionItem,
    command_name,
    is_nav_command,
)

Vec3 = tuple[float, float, float]
Sample = tuple[float, float, float, float]  # (t, n, e, d)

MAV_STATE_CRITICAL = 5
MAV_STATE_EMERGENCY = 6
LANDED_ON_GROUND = 1
LANDED_IN_AIR = 2
SEVERITY_WARNING = 4
_POINT_COMMANDS = (CMD_NAV_WAYPOINT, CMD_NAV_LOITER_TIME, CMD_NAV_LOITER_UNLIM, CMD_NAV_LOITER_TURNS)
_MAX_UNROLLED = 10000


class FlightCheckError(AssertionError):
    """An expectation on a flight did not hold; ``str()`` says which and by how much."""


class MissionFlightError(FlightCheckError):
    """The mission flight itself did not complete (timeout, refusal, left the mission); ``.flight`` has
    what was recorded."""

    def __init__(self, text: str, flight: "Flight | None" = None):
        super().__init__(text)
        self.flight = flight


# ===================================================================== the plan
@dataclass
class PathPoint:
    ned: Vec3  # metres about home
    label: str  # "start", "item 2 NAV_WAYPOINT", "item 6 NAV_RETURN_TO_LAUNCH (return)", ...
    seq: int | None = None


@dataclass
class PlannedPath:
    points: list[PathPoint]
    expected: list[int]  # the MISSION_ITEM_REACHED seqs the mission should produce, in order
    landing: Vec3 | None  # the planned touchdown point (NED about home), None when the mission never lands
    complete: bool = True  # False when the mission cannot end (NAV_LOITER_UNLIM, DO_JUMP forever)
    notes: list[str] = field(default_factory=list)

    def segments(self) -> list[tuple[Vec3, Vec3, str]]:
        pts = self.points
        if len(pts) == 1:
            return [(pts[0].ned, pts[0].ned, pts[0].label)]
        return [(a.ned, b.ned, f"{a.label} -> {b.label}") for a, b in zip(pts, pts[1:])]


def item_ned(item: MissionItem, home: Vec3, home_local: Vec3 = (0.0, 0.0, 0.0)) -> Vec3 | None:
    """An item's position in metres NED about ``home`` (lat, lon, alt AMSL); None when it has none.

    Global frames: latitude / longitude about home, altitude above home
    (relative frames) or AMSL; LOCAL_NED: the autopilot's local frame, moved
    to home with ``home_local`` (HOME_POSITION x, y, z). A NAV_TAKEOFF /
    NAV_LAND with latitude and longitude 0 has no horizontal position (NaN).
    """
    from trisitl_foundation.geodesy import geodetic_to_ned

    if item.is_global:
        ll = item.lat_lon_deg()
        if item.command in (CMD_NAV_TAKEOFF, CMD_NAV_LAND) and item.x == 0 and item.y == 0:
            ll = None
        if ll is None:
            n = e = math.nan
        else:
            n, e, _ = geodetic_to_ned(home, ll[0], ll[1], home[2])
        if item.frame in RELATIVE_ALT_FRAMES:
            d = -item.z
        elif item.frame in (FRAME_GLOBAL, FRAME_GLOBAL_INT):
            d = home[2] - item.z
        else:  # terrain frames: flat ground at home's altitude
            d = -item.z
        return (n, e, d)
    if item.frame == FRAME_LOCAL_NED:
        return (item.x - home_local[0], item.y - home_local[1], item.z - home_local[2])
    return None


def expected_sequence(items: list[MissionItem]) -> tuple[list[int], bool]:
    """The seqs the vehicle reports reached, in order (DO items included, DO_JUMP unrolled), and whether
    the mission ends (False: NAV_LOITER_UNLIM or a DO_JUMP repeating forever). Stops after a landing item."""
    out: list[int] = []
    jumps: dict[int, int] = {}
    seq = 0
    while 0 <= seq < len(items) and len(out) < _MAX_UNROLLED:
        it = items[seq]
        if it.command == CMD_NAV_LOITER_UNLIM:
            return out, False
        out.append(seq)
        if it.command == CMD_DO_JUMP:
            if it.param2 < 0:
                return out, False
            done = jumps.get(seq, 0)
            if done < int(it.param2):
                jumps[seq] = done + 1
                seq = int(it.param1)
                continue
        if it.command in (CMD_NAV_LAND, CMD_NAV_RETURN_TO_LAUNCH):
            break
        seq += 1
    return out, len(out) < _MAX_UNROLLED


def planned_path(
    items: list[MissionItem],
    home: Vec3,
    home_local: Vec3 = (0.0, 0.0, 0.0),
    rtl_return_alt: float = 30.0,
    takeoff_alt: float = 2.5,
    start: Vec3 = (0.0, 0.0, 0.0),
    rtl_cone: tuple[float, float, float] = (45.0, 10.0, 1.0),
) -> PlannedPath:
    """The polyline a mission is meant to fly (see the module docstring), NED about ``home``.

    ``rtl_return_alt`` and ``takeoff_alt`` are the vehicle's RTL_RETURN_ALT and
    MIS_TAKEOFF_ALT (metres above home); ``start`` is where the vehicle stands
    when it arms (home: the origin); ``rtl_cone`` its RTL_CONE_ANG, RTL_MIN_DIST and
    NAV_ACC_RAD (the return altitude near home)."""
    from autopilot.navigator.return_types import return_altitude

    cone = {
        "RTL_RETURN_ALT": rtl_return_alt,
        "RTL_CONE_ANG": rtl_cone[0],
        "RTL_MIN_DIST": rtl_cone[1],
        "NAV_ACC_RAD": rtl_cone[2],
    }
    seqs, complete = expected_sequence(items)
    pts = [PathPoint(cast(Vec3, tuple(start)), "start")]
    notes: list[str] = []
    landing: Vec3 | None = None

    def here() -> Vec3:
        return pts[-1].ned

    def add(p: Vec3, label: str, seq: int | None) -> None:
        if math.dist(p, here()) > 1e-6:
            pts.append(PathPoint(p, label, seq))

    nav = [items[s] for s in seqs if is_nav_command(items[s].command)]
    first_nav = next((it for it in items if is_nav_command(it.command)), None)
    if first_nav is None or first_nav.command != CMD_NAV_TAKEOFF:
        p = here()
        add((p[0], p[1], min(p[2], -takeoff_alt)), "takeoff (MIS_TAKEOFF_ALT)", None)
    for it in nav:
        name = f"item {it.seq} {command_name(it.command)}"
        pos = item_ned(it, home, home_local)
        p = here()
        if it.command == CMD_NAV_RETURN_TO_LAUNCH:
            climb = (p[0], p[1], return_altitude(p, (0.0, 0.0, 0.0), cone))
            add(climb, f"{name} (climb)", it.seq)
            add((0.0, 0.0, climb[2]), f"{name} (return)", it.seq)
            add((0.0, 0.0, 0.0), f"{name} (touchdown)", it.seq)
            landing = (0.0, 0.0, 0.0)
            break
        if pos is None:
            notes.append(f"{name}: frame {it.frame} has no position here; left out of the path")
            continue
        if it.command == CMD_NAV_TAKEOFF:
            add((p[0], p[1], min(p[2], pos[2])), name, it.seq)
        elif it.command == CMD_NAV_LAND:
            n, e = (p[0], p[1]) if math.isnan(pos[0]) or math.isnan(pos[1]) else (pos[0], pos[1])
            add((n, e, p[2]), f"{name} (approach)", it.seq)
            add((n, e, 0.0), f"{name} (touchdown)", it.seq)
            landing = (n, e, 0.0)
            break
        elif it.command in _POINT_COMMANDS:
            if math.isnan(pos[0]) or math.isnan(pos[1]):
                pos = (p[0], p[1], pos[2])
            add(pos, name, it.seq)
        else:
            notes.append(f"{name}: not a command the path knows; left out")
    if landing is None and complete:
        p = here()
        add((p[0], p[1], 0.0), "landing in place (NAV_LAND sent after the mission)", None)
        landing = (p[0], p[1], 0.0)
    if not complete:
        notes.append("the mission never ends (NAV_LOITER_UNLIM or a DO_JUMP repeating forever)")
    return PlannedPath(pts, seqs, landing, complete, notes)


# =================================================================== the flight
@dataclass
class Flight:
    """One recorded flight (see the module docstring for the fields)."""

    home: Vec3
    home_local: Vec3 = (0.0, 0.0, 0.0)
    track: list[Sample] = field(default_factory=list)
    reached: list[tuple[float, int]] = field(default_factory=list)
    texts: list[tuple[float, int, str]] = field(default_factory=list)
    heartbeats: list[tuple[float, bool, int, int]] = field(default_factory=list)
    landed_states: list[tuple[float, int]] = field(default_factory=list)
    items: list[MissionItem] | None = None
    path: PlannedPath | None = None
    log_path: str | None = None
    wall_s: float | None = None  # wall-clock seconds of the flight, when the recorder knew them
    result: object = None  # gcs_scripts.mission.FlyResult of the flight, when flown with it
    progress: list[str] = field(default_factory=list)  # what the ground station said while flying

    # --------------------------------------------------------------- events
    @property
    def armed_at(self) -> float | None:
        return next((t for t, armed, *_ in self.heartbeats if armed), None)

    @property
    def disarmed_at(self) -> float | None:
        t_arm = self.armed_at
        if t_arm is None:
            return None
        return next((t for t, armed, *_ in self.heartbeats if not armed and t > t_arm), None)

    def window(self) -> list[Sample]:
        """The ground-truth samples from arming to disarming (all of them when there was no arming)."""
        t0, t1 = self.armed_at, self.disarmed_at
        if t0 is None:
            return list(self.track)
        t1 = math.inf if t1 is None else t1
        return [s for s in self.track if t0 <= s[0] <= t1]

    def with_path(
        self,
        items: list[MissionItem],
        rtl_return_alt: float = 30.0,
        takeoff_alt: float = 2.5,
        rtl_cone: tuple[float, float, float] = (45.0, 10.0, 1.0),
    ) -> "Flight":
        self.items = list(items)
        start = self.position_at(self.armed_at) if self.armed_at is not None else (0.0, 0.0, 0.0)
        start = (start[0], start[1], 0.0) if start is not None else (0.0, 0.0, 0.0)
        self.path = planned_path(self.items, self.home, self.home_local, rtl_return_alt, takeoff_alt, start, rtl_cone)
        return self

    def position_at(self, t: float) -> Vec3 | None:
        """The ground-truth position at the last sample at or before ``t`` (the first sample if none)."""
        if not self.track:
            return None
        best = self.track[0]
        for s in self.track:
            if s[0] > t:
                break
            best = s
        return best[1:]

    # ------------------------------------------------- assertions, as methods
    def assert_items_reached(self, expected: list[int] | None = None):
        return assert_items_reached(self, expected)

    def assert_max_path_deviation(self, metres: float):
        return assert_max_path_deviation(self, metres)

    def assert_max_altitude(self, metres: float):
        return assert_max_altitude(self, metres)

    def assert_landed_within(
        self, metres: float, ned: tuple[float, float] | None = None, latlon: tuple[float, float] | None = None
    ):
        return assert_landed_within(self, metres, ned=ned, latlon=latlon)

    def assert_duration(self, max_s: float | None = None, min_s: float | None = None):
        return assert_duration(self, max_s=max_s, min_s=min_s)

    def assert_no_failsafe(self):
        return assert_no_failsafe(self)

    def summary(self) -> dict:
        return summarise(self)


# ============================================================ measurements
@dataclass
class Deviation:
    max_m: float
    t: float | None = None  # simulated s
    position: Vec3 | None = None  # ground truth there (NED about home)
    segment: str = ""  # the nearest leg of the planned path
    samples: int = 0


def _segment_distance(p: Vec3, a: Vec3, b: Vec3) -> float:
    ax, ay, az = a
    dx, dy, dz = b[0] - ax, b[1] - ay, b[2] - az
    px, py, pz = p[0] - ax, p[1] - ay, p[2] - az
    ll = dx * dx + dy * dy + dz * dz
    if ll > 0.0:
        u = (px * dx + py * dy + pz * dz) / ll
        u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
        px -= u * dx
        py -= u * dy
        pz -= u * dz
    return math.sqrt(px * px + py * py + pz * pz)


def distance_to_path(p: Vec3, path: PlannedPath) -> tuple[float, str]:
    best, label = math.inf, ""
    for a, b, lab in path.segments():
        d = _segment_distance(p, a, b)
        if d < best:
            best, label = d, lab
    return best, label


def path_deviation(flight: Flight, path: PlannedPath | None = None) -> Deviation:
    """The worst distance from the ground truth (arming to disarming) to the planned path."""
    path = path or flight.path
    if path is None:
        raise FlightCheckError("path deviation: the flight has no planned path (fly it with a mission)")
    samples = flight.window()
    if not samples:
        raise FlightCheckError("path deviation: the flight has no ground-truth samples")
    segs = path.segments()
    worst = Deviation(-1.0, samples=len(samples))
    worst_seg = None
    for s in samples:
        p = (s[1], s[2], s[3])
        best = math.inf
        best_seg = None
        for seg in segs:
            d = _segment_distance(p, seg[0], seg[1])
            if d < best:
                best, best_seg = d, seg
        if best > worst.max_m:
            worst.max_m, worst.t, worst.position, worst_seg = best, s[0], p, best_seg
    worst.segment = worst_seg[2] if worst_seg else ""
    return worst


def max_altitude(flight: Flight) -> tuple[float, float | None]:
    """(highest altitude above home in metres, when) over the ground truth from arming to disarming."""
    samples = flight.window()
    if not samples:
        raise FlightCheckError("max altitude: the flight has no ground-truth samples")
    s = min(samples, key=lambda s: s[3])
    return -s[3], s[0]


def landing_point(flight: Flight) -> Vec3:
    """Where the vehicle came to rest: the ground truth at the disarm after the flight
    (the last sample when it never disarmed)."""
    if not flight.track:
        raise FlightCheckError("landing point: the flight has no ground-truth samples")
    t = flight.disarmed_at
    return cast(Vec3, flight.position_at(t)) if t is not None else flight.track[-1][1:]  # (disarmed within the track)


def landing_latlon(flight: Flight) -> tuple[float, float, float]:
    from trisitl_foundation.geodesy import ned_to_geodetic

    return ned_to_geodetic(flight.home, *landing_point(flight))


def duration(flight: Flight) -> float:
    """Simulated seconds from arming to disarming."""
    t0, t1 = flight.armed_at, flight.disarmed_at
    if t0 is None:
        raise FlightCheckError("duration: the vehicle never armed")
    if t1 is None:
        raise FlightCheckError("duration: the vehicle armed and never disarmed")
    return t1 - t0


def airborne(flight: Flight) -> float | None:
    """Simulated seconds from the first IN_AIR landed state to the next ON_GROUND, when both were seen."""
    t_air = next((t for t, s in flight.landed_states if s == LANDED_IN_AIR), None)
    if t_air is None:
        return None
    t_gnd = next((t for t, s in flight.landed_states if s == LANDED_ON_GROUND and t > t_air), None)
    return None if t_gnd is None else t_gnd - t_air


def failsafes(flight: Flight) -> list[tuple[float, str]]:
    """Failsafes seen: STATUSTEXT saying "failsafe", and HEARTBEAT system_status CRITICAL or EMERGENCY
    while armed (one entry per stretch)."""
    out = [(t, text) for t, _sev, text in flight.texts if "failsafe" in text.lower()]
    bad = False
    for t, armed, _mode, status in flight.heartbeats:
        now = armed and status in (MAV_STATE_CRITICAL, MAV_STATE_EMERGENCY)
        if now and not bad:
            out.append((t, "HEARTBEAT system_status " + ("CRITICAL" if status == MAV_STATE_CRITICAL else "EMERGENCY")))
        bad = now
    return sorted(out)


def reached_sequence(flight: Flight) -> list[tuple[float, int]]:
    """MISSION_ITEM_REACHED in arrival order, a repeated datagram dropped."""
    out: list[tuple[float, int]] = []
    for t, seq in flight.reached:
        if not out or out[-1][1] != seq:
            out.append((t, seq))
    return out


# ============================================================== assertions
def assert_items_reached(flight: Flight, expected: list[int] | None = None) -> list[tuple[float, int]]:
    """Every mission item reached, in order (DO_JUMP unrolled). Returns ``[(t, seq), ...]``."""
    got = reached_sequence(flight)
    if expected is None:
        if flight.path is not None:
            expected = flight.path.expected
        elif flight.items is not None:
            expected = expected_sequence(flight.items)[0]
        else:
            raise FlightCheckError("items reached: the flight has no mission to compare with")
    seqs = [s for _, s in got]
    if seqs != list(expected):
        missing = [s for s in expected if s not in seqs]
        if missing:
            last = f"the last reached was item {seqs[-1]}" if seqs else "no item was reached"
            raise FlightCheckError(
                f"items reached: item {missing[0]} "
                f"({_item_name(flight, missing[0])}) never reached"
                f"{f' (and {len(missing) - 1} more)' if len(missing) > 1 else ''}; {last}; "
                f"reached {seqs}, expected {list(expected)}"
            )
        raise FlightCheckError(f"items reached out of order: reached {seqs}, expected {list(expected)}")
    return got


def _at(flight: Flight, t: float) -> str:
    """A simulated time as the reports give it: seconds after arming."""
    t0 = flight.armed_at
    return f"{t - t0:.1f} s after arming" if t0 is not None else f"t={t:.1f} s"


def _item_name(flight: Flight, seq: int) -> str:
    if flight.items is not None and 0 <= seq < len(flight.items):
        return flight.items[seq].name
    return "?"


def assert_max_path_deviation(flight: Flight, metres: float) -> Deviation:
    """The ground truth never farther than ``metres`` from the planned path (3-D)."""
    dev = path_deviation(flight)
    if dev.max_m > metres:
        p = cast(Vec3, dev.position)  # (a deviation: where and when it was)
        raise FlightCheckError(
            f"path deviation {dev.max_m:.2f} m > {metres:g} m at {_at(flight, cast(float, dev.t))} "
            f"(N {p[0]:.2f} E {p[1]:.2f} alt {-p[2]:.2f} m, nearest leg {dev.segment})"
        )
    return dev


def assert_max_altitude(flight: Flight, metres: float) -> float:
    """Never higher than ``metres`` above home. Returns the highest altitude."""
    alt, t = max_altitude(flight)
    if alt > metres:
        raise FlightCheckError(f"max altitude {alt:.2f} m above home > {metres:g} m (at {_at(flight, cast(float, t))})")
    return alt


def assert_landed_within(
    flight: Flight, metres: float, ned: tuple[float, float] | None = None, latlon: tuple[float, float] | None = None
) -> float:
    """Came to rest within ``metres`` (horizontally) of a point: ``ned`` (north, east metres about home),
    ``latlon`` (degrees), or by default the planned landing point. Returns the distance."""
    from trisitl_foundation.geodesy import geodetic_to_ned

    if latlon is not None:
        n, e, _ = geodetic_to_ned(flight.home, latlon[0], latlon[1], flight.home[2])
        target, what = (n, e), f"lat {latlon[0]:.7f} lon {latlon[1]:.7f}"
    elif ned is not None:
        target, what = (float(ned[0]), float(ned[1])), f"N {ned[0]:.2f} E {ned[1]:.2f}"
    else:
        if flight.path is None or flight.path.landing is None:
            raise FlightCheckError("landing: no point given and the flight has no planned landing point")
        target = flight.path.landing[:2]
        what = f"the planned landing point (N {target[0]:.2f} E {target[1]:.2f})"
    if flight.armed_at is None:
        raise FlightCheckError("landing: the vehicle never armed")
    if flight.disarmed_at is None:
        raise FlightCheckError("landing: the vehicle never disarmed after the flight (did it land?)")
    p = landing_point(flight)
    dist = math.hypot(p[0] - target[0], p[1] - target[1])
    if dist > metres:
        raise FlightCheckError(
            f"landed {dist:.2f} m from {what} > {metres:g} m (at N {p[0]:.2f} E {p[1]:.2f} alt {-p[2]:.2f} m)"
        )
    return dist


def assert_duration(flight: Flight, max_s: float | None = None, min_s: float | None = None) -> float:
    """Arming to disarming took at most ``max_s`` (and at least ``min_s``) simulated seconds."""
    d = duration(flight)
    if max_s is not None and d > max_s:
        raise FlightCheckError(f"flight took {d:.1f} s (simulated, arm to disarm) > {max_s:g} s")
    if min_s is not None and d < min_s:
        raise FlightCheckError(f"flight took {d:.1f} s (simulated, arm to disarm) < {min_s:g} s")
    return d


def assert_no_failsafe(flight: Flight) -> None:
    fs = failsafes(flight)
    if fs:
        t, what = fs[0]
        raise FlightCheckError(
            f"failsafe at {_at(flight, t)}: {what}" + (f" (and {len(fs) - 1} more)" if len(fs) > 1 else "")
        )


# ================================================================ evaluate
@dataclass
class CheckResult:
    name: str  # "items reached", "path deviation", ...
    ok: bool
    message: str
    measured: float | None = None
    limit: float | None = None


def evaluate(
    flight: Flight,
    max_path_deviation: float | None = None,
    land_within: float | None = None,
    max_altitude_m: float | None = None,
    max_duration_s: float | None = None,
    items: bool = True,
    no_failsafe: bool = True,
) -> list[CheckResult]:
    """Run the expectations given; one row each, never raising."""
    rows: list[CheckResult] = []

    def run(name, fn, limit=None, fmt=None):
        try:
            value = fn()
            rows.append(CheckResult(name, True, fmt(value) if fmt else "ok", _num(value), limit))
        except FlightCheckError as exc:
            text = str(exc)
            if text.startswith(name + " "):  # "path deviation 3.1 m > ..." reads as is; drop "landing: "
                pass
            elif text.lower().startswith(name + ": "):
                text = text[len(name) + 2 :]
            rows.append(CheckResult(name, False, text, None, limit))

    if items:
        run(
            "items reached",
            lambda: assert_items_reached(flight),
            fmt=lambda v: f"{len(v)} of {len(flight.path.expected if flight.path else v)} in order",
        )
    if max_path_deviation is not None:
        run(
            "path deviation",
            lambda: assert_max_path_deviation(flight, max_path_deviation),
            max_path_deviation,
            lambda v: f"{v.max_m:.2f} m <= {max_path_deviation:g} m",
        )
    if land_within is not None:
        run(
            "landing",
            lambda: assert_landed_within(flight, land_within),
            land_within,
            lambda v: f"{v:.2f} m from the planned landing point <= {land_within:g} m",
        )
    if max_altitude_m is not None:
        run(
            "max altitude",
            lambda: assert_max_altitude(flight, max_altitude_m),
            max_altitude_m,
            lambda v: f"{v:.2f} m <= {max_altitude_m:g} m",
        )
    if max_duration_s is not None:
        run(
            "duration",
            lambda: assert_duration(flight, max_s=max_duration_s),
            max_duration_s,
            lambda v: f"{v:.1f} s <= {max_duration_s:g} s",
        )
    if no_failsafe:
        run("no failsafe", lambda: assert_no_failsafe(flight), fmt=lambda v: "none")
    for r in rows:  # the measured number even when the check failed
        if r.measured is None:
            r.measured = _measure(flight, r.name)
    return rows


def _num(v) -> float | None:
    if isinstance(v, Deviation):
        return v.max_m
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return float(v)
    if isinstance(v, list):
        return float(len(v))
    return None


def _measure(flight: Flight, name: str) -> float | None:
    try:
        if name == "path deviation":
            return path_deviation(flight).max_m
        if name == "landing":
            if flight.path is None or flight.path.landing is None:
                return None
            p, q = landing_point(flight), flight.path.landing
            return math.hypot(p[0] - q[0], p[1] - q[1])
        if name == "max altitude":
            return max_altitude(flight)[0]
        if name == "duration":
            return duration(flight)
        if name == "items reached":
            return float(len(reached_sequence(flight)))
        if name == "no failsafe":
            return float(len(failsafes(flight)))
    except FlightCheckError:
        return None
    return None


def summarise(flight: Flight) -> dict:
    """The numbers of a flight as plain JSON-able data (what ``trisitl check --json`` writes)."""

    def safe(fn):
        try:
            return fn()
        except FlightCheckError:
            return None

    dev = safe(lambda: path_deviation(flight)) if flight.path is not None else None
    alt = safe(lambda: max_altitude(flight))
    land = safe(lambda: landing_point(flight)) if flight.track else None
    land_geo = safe(lambda: landing_latlon(flight)) if land is not None else None
    target = flight.path.landing if flight.path is not None else None
    t0 = flight.armed_at
    items = []
    for t, seq in reached_sequence(flight):
        items.append({"seq": seq, "command": _item_name(flight, seq), "reached_at_s": _r(t - t0 if t0 else t, 3)})
    return {
        "home": {"lat": flight.home[0], "lon": flight.home[1], "alt_m": flight.home[2]},
        "items": items,
        "expected_items": list(flight.path.expected) if flight.path is not None else None,
        "path_deviation": None
        if dev is None
        else {
            "max_m": _r(dev.max_m, 3),
            "at_s": _r(dev.t - t0 if t0 else dev.t, 3),
            "position_ned_m": [_r(c, 3) for c in dev.position],
            "nearest_leg": dev.segment,
            "samples": dev.samples,
        },
        "max_altitude_m": None if alt is None else _r(alt[0], 3),
        "landing": None
        if land is None
        else {
            "position_ned_m": [_r(c, 3) for c in land],
            "lat": land_geo[0] if land_geo else None,
            "lon": land_geo[1] if land_geo else None,
            "planned_ned_m": None if target is None else [_r(c, 3) for c in target],
            "distance_m": None if target is None else _r(math.hypot(land[0] - target[0], land[1] - target[1]), 3),
        },
        "duration": {
            "simulated_s": _r(safe(lambda: duration(flight)), 3),
            "airborne_s": _r(airborne(flight), 3),
            "wall_s": _r(flight.wall_s, 3),
        },
        "failsafes": [{"at_s": _r(t - t0 if t0 else t, 3), "what": w} for t, w in failsafes(flight)],
        "planned_path": None
        if flight.path is None
        else [{"label": p.label, "ned_m": [_r(c, 3) for c in p.ned]} for p in flight.path.points],
        "notes": list(flight.path.notes) if flight.path is not None else [],
        "log": flight.log_path,
    }


def _r(v, nd):
    return None if v is None else round(float(v), nd) + 0.0  # + 0.0: no "-0.0"


# ============================================================ the .tlog reader
def read_tlog(path, system_id: int | None = None, t_from: float | None = None, t_to: float | None = None) -> Flight:
    """A :class:`Flight` from an autopilot ``.tlog``: ground truth and the vehicle's own messages.

    ``system_id``: the vehicle's (default: the first PX4 HEARTBEAT's sender).
    ``t_from`` / ``t_to``: the stretch of simulated time to read (default: all).
    A record cut short at the end of the file (a log still being written) is ignored.
    """
    from gcs_scripts.tlog import Tlog
    from trisitl_foundation.geodesy import local_frame

    path = Path(path)
    types = [
        "HIL_STATE_QUATERNION",
        "HEARTBEAT",
        "STATUSTEXT",
        "MISSION_ITEM_REACHED",
        "HOME_POSITION",
        "EXTENDED_SYS_STATE",
    ]
    epoch = None  # tlog time - simulated time
    raw_truth: list[tuple[float, int, int, int]] = []
    homes: list[tuple[float, tuple, tuple]] = []
    f = Flight(home=(0.0, 0.0, 0.0), log_path=str(path))
    chunks: dict[int, str] = {}
    last_hb = None
    last_landed = None
    pending: list[tuple] = []  # vehicle messages before the epoch is known
    for m in Tlog(path, types, indexed=True):  # the autopilot's own log: whole records
        t_rec = getattr(m, "_timestamp", 0.0)
        kind = m.get_type()
        if kind == "HIL_STATE_QUATERNION":
            t = m.time_usec * 1e-6
            off = t_rec - t
            epoch = off if epoch is None else max(epoch, off)
            if (t_from is None or t >= t_from) and (t_to is None or t <= t_to):
                raw_truth.append((t, m.lat, m.lon, m.alt))
            continue
        src = m.get_srcSystem()
        if kind == "HEARTBEAT":
            if m.get_srcComponent() != 1 or m.autopilot == 8:  # MAV_AUTOPILOT_INVALID: a ground station
                continue
            if system_id is None:
                system_id = src
        pending.append((t_rec, kind, m, src))
    epoch = epoch or 0.0
    for t_rec, kind, m, src in pending:
        if src != system_id:
            continue
        t = t_rec - epoch
        if (t_from is not None and t < t_from) or (t_to is not None and t > t_to):
            continue
        if kind == "HEARTBEAT":
            armed = bool(m.base_mode & 128)  # MAV_MODE_FLAG_SAFETY_ARMED
            key = (armed, m.custom_mode, m.system_status)
            if key != last_hb:
                last_hb = key
                f.heartbeats.append((t, *key))
        elif kind == "STATUSTEXT":
            text, sid = m.text, getattr(m, "id", 0)
            if sid:
                chunks[sid] = chunks.get(sid, "") + text
                if len(text) >= 50:
                    continue
                text = chunks.pop(sid)
            f.texts.append((t, m.severity, text))
        elif kind == "MISSION_ITEM_REACHED":
            f.reached.append((t, m.seq))
        elif kind == "HOME_POSITION":
            homes.append((t, (m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3), (m.x, m.y, m.z)))
        elif kind == "EXTENDED_SYS_STATE":
            if m.landed_state != last_landed:
                last_landed = m.landed_state
                f.landed_states.append((t, m.landed_state))
    t_arm = f.armed_at
    if homes:
        after = [h for h in homes if t_arm is not None and h[0] >= t_arm]
        _, f.home, f.home_local = after[0] if after else homes[-1]
    elif raw_truth:
        t, lat, lon, alt = raw_truth[0]
        f.home = (lat * 1e-7, lon * 1e-7, alt * 1e-3)
    frame = local_frame(tuple(f.home))
    to_ned = frame.to_ned
    f.track = [(t, *to_ned(lat * 1e-7, lon * 1e-7, alt * 1e-3)) for t, lat, lon, alt in raw_truth]
    return f
