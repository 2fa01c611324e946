"""Return types (PX4's RTL_TYPE 0-6), pure: where Return lands and along which path, one function a type.

Each type takes a :class:`ReturnContext` (where the vehicle is, home, the rally points, the mission's
landing and its position items, all in local NED) and gives a :class:`ReturnPlan`;
:class:`autopilot.navigator.rtl.ReturnPhases` flies it. PX4's rules (``rtl.cpp``
``setRtlTypeAndDestination``, ``findRtlDestination``, ``findClosestSafePoint``): distances are horizontal;
a candidate replaces the best so far only when it is MIN_DIST_THRESHOLD (2 m) closer; a rally point within
LAND_APPROACH_ASSOCIATION (10 m) of home is home's and is skipped, except by types 5 and 6; the mission's
landing counts only when the mission has a landing item. A direct return (:data:`DIRECT`) climbs to the
return altitude (:func:`return_altitude`), flies straight (around the fence:
``autopilot/missions/geofence_avoidance.py``),
descends to RTL_DESCEND_ALT above the destination, waits RTL_LAND_DELAY and lands; to the mission's landing
it lands on arrival (the landing item is flown as the mission flies it). A mission return
(:data:`MISSION_FORWARD`, :data:`MISSION_REVERSE`) flies the mission's position items at their own
altitudes as plain waypoints (no hold times, DO items skipped) and lands at the mission's landing
(forward) or at home (reverse, after the first item).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import cast

from trisitl_foundation.rotations import Vec3

MIN_DIST_THRESHOLD = 2.0  # m: how much closer a destination must be to replace the best so far (PX4's)
LAND_APPROACH_ASSOCIATION = 10.0  # m: a rally point this close to home counts as home's (PX4's)
DIRECT, MISSION_FORWARD, MISSION_REVERSE = "direct", "mission", "reverse"
RTL_TYPES = {
    0: "direct to home or rally point",
    1: "direct to mission landing or rally point",
    2: "mission path to landing, else reverse home",
    3: "direct to closest safe destination",
    4: "mission path, closest of landing or home",
    5: "direct to rally point only",
    6: "home if battery allows, else rally point",
}


@dataclass(frozen=True)
class ReturnContext:
    here: Vec3
    home: Vec3
    rally: tuple = ()  # rally points' NED, in their order
    landing: tuple | None = None  # (seq, NED) of the mission's landing item, None without one
    items: tuple = ()  # (seq, NED, is_takeoff) of the mission's position items, in order
    current: int = 0  # the mission's current item
    in_mission: bool = False  # Return was entered from the mission (PX4: the current item, else the closest)


@dataclass(frozen=True)
class ReturnPlan:
    kind: str  # DIRECT, MISSION_FORWARD or MISSION_REVERSE
    destination: Vec3  # where it lands (its height: the ground's there, the return altitude's reference)
    name: str  # "home", "rally point 0", "mission landing"
    index: int | None = None  # the rally point's
    path: tuple = field(default=())  # mission returns: the items' NED flown through before the destination

    @property
    def mission_landing(self) -> bool:
        return self.name == "mission landing"


def _hdist(a: Vec3, b: Vec3) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def _home(ctx: ReturnContext) -> ReturnPlan:
    return ReturnPlan(DIRECT, ctx.home, "home")


def closest_rally(ctx: ReturnContext, min_dist: float, near_home_too: bool) -> ReturnPlan | None:
    """PX4's findClosestSafePoint: the closest rally point at least MIN_DIST_THRESHOLD nearer than
    ``min_dist``; those within LAND_APPROACH_ASSOCIATION of home skipped unless ``near_home_too``."""
    best = None
    for i, p in enumerate(ctx.rally):
        if not near_home_too and _hdist(p, ctx.home) <= LAND_APPROACH_ASSOCIATION:
            continue
        d = _hdist(p, ctx.here)
        if d + MIN_DIST_THRESHOLD < min_dist:
            min_dist, best = d, ReturnPlan(DIRECT, p, f"rally point {i}", i)
    return best


def _direct(ctx: ReturnContext, rtl_type: int) -> ReturnPlan:
    """PX4's findRtlDestination for types 0, 1, 3 and 5."""
    plan, min_dist = _home(ctx), math.inf
    if rtl_type != 5:
        if rtl_type != 1:  # type 1 puts the mission landing and rally points before home
            min_dist = _hdist(ctx.here, ctx.home)
        if rtl_type in (1, 3) and ctx.landing is not None:
            d = _hdist(ctx.here, ctx.landing[1])
            if d + MIN_DIST_THRESHOLD < min_dist:
                min_dist, plan = d, ReturnPlan(DIRECT, ctx.landing[1], "mission landing")
    rally = closest_rally(ctx, min_dist, near_home_too=rtl_type == 5)
    if rally is not None:
        return rally
    if rtl_type == 5:  # no rally point: land where it is
        return ReturnPlan(DIRECT, ctx.here, "current position")
    return plan


def direct_home_or_rally(ctx: ReturnContext) -> ReturnPlan:
    """Type 0: the closest of home and the rally points, straight."""
    return _direct(ctx, 0)


def direct_landing_or_rally(ctx: ReturnContext) -> ReturnPlan:
    """Type 1: the closest of the mission landing and the rally points (home only without either)."""
    return _direct(ctx, 1)


def closest_safe_destination(ctx: ReturnContext) -> ReturnPlan:
    """Type 3: the closest of home, the mission landing and the rally points, straight."""
    return _direct(ctx, 3)


def rally_only(ctx: ReturnContext) -> ReturnPlan:
    """Type 5: the closest rally point, home and the mission landing not considered; none: land here."""
    return _direct(ctx, 5)


def home_if_battery_allows(ctx: ReturnContext) -> ReturnPlan:
    """Type 6: PX4 goes home when the battery's time remaining covers its return time estimate; without
    a time remaining (this vehicle's battery reports none) it cannot judge, and takes the closest of home
    and the rally points, those near home included (PX4's branch for an unknown time remaining)."""
    return closest_rally(ctx, _hdist(ctx.here, ctx.home), near_home_too=True) or _home(ctx)


def _closest_item(ctx: ReturnContext) -> int:
    """PX4's setMissionToClosestItem: the position item nearest in 3D (its index in ``ctx.items``)."""
    return min(range(len(ctx.items)), key=lambda k: math.dist(ctx.items[k][1], ctx.here))


def mission_forward(ctx: ReturnContext) -> ReturnPlan:
    """The rest of the mission to its landing: from the current item when Return came from the mission,
    else from the closest item (PX4's RtlMissionFast)."""
    landing = cast(tuple, ctx.landing)  # the policies take this return only with a mission landing
    seq_land = landing[0]
    if ctx.in_mission:
        start = next((k for k, it in enumerate(ctx.items) if it[0] >= ctx.current), len(ctx.items))
    else:
        start = _closest_item(ctx)
    path = tuple(it[1] for it in ctx.items[start:] if it[0] < seq_land)
    return ReturnPlan(MISSION_FORWARD, landing[1], "mission landing", path=path)


def mission_reverse(ctx: ReturnContext) -> ReturnPlan:
    """The mission backwards from the closest item to its first (a takeoff item included), then home
    (PX4's RtlMissionFastReverse)."""
    start = _closest_item(ctx)
    path = tuple(it[1] for it in reversed(ctx.items[: start + 1]))
    return ReturnPlan(MISSION_REVERSE, ctx.home, "home", path=path)


def mission_path(ctx: ReturnContext) -> ReturnPlan:
    """Type 2: along the mission to its landing; without one, the mission reversed to home; without a
    mission, straight home."""
    if ctx.landing is not None and ctx.items:
        return mission_forward(ctx)
    return mission_reverse(ctx) if ctx.items else _home(ctx)


def mission_path_closest(ctx: ReturnContext) -> ReturnPlan:
    """Type 4: forward to the landing when fewer items lie ahead of the current one than behind it
    (PX4's reverseIsFurther, by item indices), else reversed to home."""
    if ctx.landing is not None and ctx.items and ctx.landing[0] - ctx.current < ctx.current:
        return mission_forward(ctx)
    return mission_reverse(ctx) if ctx.items else _home(ctx)


RETURN_TYPES = {
    0: direct_home_or_rally,
    1: direct_landing_or_rally,
    2: mission_path,
    3: closest_safe_destination,
    4: mission_path_closest,
    5: rally_only,
    6: home_if_battery_allows,
}


def return_altitude(here: Vec3, destination: Vec3, params) -> float:
    """PX4's computeReturnAltitude for a multicopter, as the NED down coordinate flown: RTL_RETURN_ALT
    above the destination; with RTL_CONE_ANG > 0, within RTL_MIN_DIST of it only as high as the cone
    (``distance / tan(angle)``), never below ``2 NAV_ACC_RAD`` outside NAV_ACC_RAD (``2 distance`` inside);
    never below the vehicle's height."""
    up_here, up_dest = -here[2], -destination[2]
    top = up_dest + params["RTL_RETURN_ALT"]
    cone = params["RTL_CONE_ANG"]
    if cone <= 0:
        return -max(up_here, top)
    d = _hdist(here, destination)
    acc = params["NAV_ACC_RAD"]
    up = top
    if d <= acc:
        up = up_dest + 2.0 * d
    else:
        if d <= params["RTL_MIN_DIST"]:
            up = min(d / math.tan(math.radians(min(max(cone, 1.0), 89.0))) + up_dest, up)
        up = max(up, up_dest + 2.0 * acc)
    return -min(max(up, up_here), max(top, up_here))
