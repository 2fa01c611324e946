"""Mission feasibility, pure: PX4's checks of a stored mission against home, the geofence and
MIS_DIST_1WP (``docs/missions.md``).

PX4 (``navigator/mission_feasibility_checker.cpp``, ``MissionFeasibility/FeasibilityChecker.cpp``)
accepts every upload that its mission protocol can store (MISSION_ACK ACCEPTED), then checks the
mission in the navigator: when it is uploaded, when the geofence or home changed since, and at
the latest when Mission mode is asked for. An infeasible mission stays stored, but it is not
valid: Mission mode is refused. The findings go out as critical STATUSTEXTs, in PX4's words:

- ``First waypoint too far away: 5000000m, 10000 max``: the first item with a position is at least
  MIS_DIST_1WP (m, horizontally, PX4's great-circle distance) from home. A warning only, PX4's since
  its "Rework 1st waypoint check" (the mission stays valid).
- ``Geofence violation for waypoint N``: the first position outside the fence (its zones,
  GF_MAX_HOR_DIST, GF_MAX_VER_DIST), or a later one beyond GF_MAX_HOR_DIST or GF_MAX_VER_DIST;
  N counts items from 1, as PX4 does.
- ``Geofence breach on path to waypoint N``: the straight leg from the previous position to item N
  crosses the fence (an exclusion zone, out of the inclusion zones). As in PX4, the leg from the
  vehicle to the first position is not checked (the breach monitor guards it in flight).

Without a home the check waits (PX4 runs it once home is valid); Mission mode needs a home anyway.
Items "here" (a takeoff or landing at latitude and longitude 0, which this vehicle flies where it is;
PX4 reads them as the point 0, 0) have no horizontal position of their own: their altitude is checked
where they are flown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from trisitl_foundation.geodesy import geodetic_to_ned, ned_to_geodetic
from trisitl_foundation.rotations import Vec3

from autopilot.missions.geofence import Fence
from autopilot.missions.mission import (
    GLOBAL_FRAMES,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    RELATIVE_FRAMES,
    MissionItem,
)

WITH_POSITION = (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF)  # PX4: item_contains_position
EARTH_RADIUS = 6371000.0  # m: PX4's CONSTANTS_RADIUS_OF_EARTH, of its get_distance_to_next_waypoint


def great_circle(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """PX4's ``get_distance_to_next_waypoint`` (m): the haversine distance on its sphere."""
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dlat, dlon = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dlat / 2.0) ** 2 + math.sin(dlon / 2.0) ** 2 * math.cos(p1) * math.cos(p2)
    return 2.0 * EARTH_RADIUS * math.atan2(math.sqrt(a), math.sqrt(1.0 - a))


@dataclass(frozen=True)
class Finding:
    """One thing the check found: its STATUSTEXT (PX4's words), whether it makes the mission invalid, and
    what breaks it (the fence's word: "inside exclusion circle (fence item 4)"), given in the refusal."""

    text: str
    fatal: bool
    detail: str = ""


def _here(item: MissionItem) -> bool:
    return item.command in (NAV_TAKEOFF, NAV_LAND) and item.frame in GLOBAL_FRAMES and item.x == 0 and item.y == 0


def _position(item: MissionItem, origin, home: Vec3, here: Vec3) -> Vec3:
    """Where the item is, local NED: ``here``'s north and east for an item "here"; a landing on the
    ground (home's height: the check is of where it flies, not of the terrain)."""
    if item.frame in GLOBAL_FRAMES:
        if _here(item):
            n, e = here[0], here[1]
        else:
            n, e, _ = geodetic_to_ned(origin, item.x * 1e-7, item.y * 1e-7, origin[2])
        d = home[2] - item.z if item.frame in RELATIVE_FRAMES else origin[2] - item.z
    else:
        n, e, d = item.x, item.y, item.z
    return n, e, home[2] if item.command == NAV_LAND else d


def check(items: list[MissionItem], origin, home: Vec3 | None, fence: Fence, dist_1wp: float) -> list[Finding]:
    """PX4's findings on ``items`` (the first fatal one ends the geofence check, as in PX4) with home
    ``home`` (local NED, None: none yet) around ``origin`` and ``fence`` (its zones and limits)."""
    out: list[Finding] = []
    positioned = [it for it in items if it.command in WITH_POSITION]
    if home is None or origin is None:
        return out
    first = next((it for it in positioned if not _here(it)), None)
    if dist_1wp > 0.0 and first is not None:
        if first.frame in GLOBAL_FRAMES:  # PX4's distance from home's latitude and longitude
            lat, lon, _ = ned_to_geodetic(origin, *home)
            d = great_circle(lat, lon, first.x * 1e-7, first.y * 1e-7)
        else:
            d = math.hypot(first.x - home[0], first.y - home[1])
        if d >= dist_1wp:
            out.append(Finding(f"First waypoint too far away: {int(d)}m, {int(dist_1wp)} max", False))
    if fence.enabled:
        bad = _fence_finding(positioned, origin, home, fence)
        if bad is not None:
            out.append(bad)
    return out


def _fence_finding(items: list[MissionItem], origin, home: Vec3, fence: Fence) -> Finding | None:
    """PX4's ``checkMissionAgainstGeofence``: the first position against the whole fence, every later one
    against GF_MAX_HOR_DIST and GF_MAX_VER_DIST, and each leg between two positions against the zones."""
    limits = Fence((), fence.home, fence.max_hor, fence.max_ver)
    prev: Vec3 | None = None
    for it in items:
        p = _position(it, origin, home, prev if prev is not None else home)
        waypoint = it.seq + 1
        if not all(math.isfinite(c) for c in p):
            return Finding(f"Geofence violation for waypoint {waypoint}", True, "position not finite")
        bad = (fence if prev is None else limits).breach(p)
        if bad is not None:
            return Finding(f"Geofence violation for waypoint {waypoint}", True, bad.what)
        bad = fence.path_breach(prev, p) if prev is not None else None  # the first: its point, checked above
        if bad is not None:
            return Finding(f"Geofence breach on path to waypoint {waypoint}", True, bad.what)
        prev = p
    return None


def refusal(findings: list[Finding]) -> str | None:
    """The reason Mission mode is refused (the first fatal finding), or None."""
    bad = next((f for f in findings if f.fatal), None)
    if bad is None:
        return None
    return f"Mission denied: {bad.text}" + (f" ({bad.detail})" if bad.detail else "")


class MissionFeasibility:
    """The last check and what it was of (PX4's ``mission_result``: mission, geofence and home it was
    made for): checked again only when one of them changed, its findings said once then (critical
    STATUSTEXTs, as PX4's ``mavlink_log_critical``)."""

    def __init__(self):
        self._key: tuple | None = None
        self.findings: list[Finding] = []

    def update(
        self, items: list[MissionItem], origin, home: Vec3 | None, fence: Fence, dist_1wp: float, say
    ) -> list[Finding]:
        """The findings on ``items`` now; ``say(text)`` gets each of a new check's."""
        key = (items, fence, origin, home, dist_1wp)
        old = self._key
        if old is None or key[0] is not old[0] or key[1] is not old[1] or key[2:] != old[2:]:
            self._key = key
            self.findings = check(items, origin, home, fence, dist_1wp)
            for f in self.findings:
                say(f.text)
        return self.findings
