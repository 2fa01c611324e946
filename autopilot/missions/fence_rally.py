"""Geofence and rally point items, pure: what the mission protocol's FENCE and RALLY types
store and serve (``docs/missions.md``), their validation, and a rally point's position (Return's
destinations: ``autopilot/navigator/return_types.py``).

Items are :class:`autopilot.missions.mission.MissionItem` as MISSION_ITEM_INT carries them (global
x/y in degE7). What the vehicle does on a fence breach is not decided here: the fence is
stored and served only.
"""

from __future__ import annotations

import math

from trisitl_foundation.geodesy import geodetic_to_ned
from trisitl_foundation.rotations import Vec3

from autopilot.missions.mission import (
    GLOBAL_FRAMES,
    MISSION_ERROR,
    MISSION_INVALID_PARAM1,
    MISSION_INVALID_PARAM5_X,
    MISSION_INVALID_PARAM6_Y,
    MISSION_INVALID_PARAM7,
    MISSION_UNSUPPORTED,
    MISSION_UNSUPPORTED_FRAME,
    RELATIVE_FRAMES,
    MissionItem,
)

# MAV_CMD values
FENCE_RETURN_POINT = 5000
FENCE_POLYGON_VERTEX_INCLUSION = 5001
FENCE_POLYGON_VERTEX_EXCLUSION = 5002
FENCE_CIRCLE_INCLUSION = 5003
FENCE_CIRCLE_EXCLUSION = 5004
RALLY_POINT = 5100
FENCE_NAMES = {
    FENCE_RETURN_POINT: "FENCE_RETURN_POINT",
    FENCE_POLYGON_VERTEX_INCLUSION: "FENCE_POLYGON_VERTEX_INCLUSION",
    FENCE_POLYGON_VERTEX_EXCLUSION: "FENCE_POLYGON_VERTEX_EXCLUSION",
    FENCE_CIRCLE_INCLUSION: "FENCE_CIRCLE_INCLUSION",
    FENCE_CIRCLE_EXCLUSION: "FENCE_CIRCLE_EXCLUSION",
}
POLYGON = (FENCE_POLYGON_VERTEX_INCLUSION, FENCE_POLYGON_VERTEX_EXCLUSION)
CIRCLE = (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION)
MAX_VERTICES = 255


def _position_refusal(item: MissionItem, name: str, altitude: bool) -> tuple[int, str] | None:
    if item.frame not in GLOBAL_FRAMES:
        return (
            MISSION_UNSUPPORTED_FRAME,
            f"item {item.seq} {name}: frame {item.frame} not supported (global frames only)",
        )
    lat, lon = item.x * 1e-7, item.y * 1e-7
    if not (math.isfinite(lat) and -90.0 <= lat <= 90.0):
        return MISSION_INVALID_PARAM5_X, f"item {item.seq} {name}: latitude out of range"
    if not (math.isfinite(lon) and -180.0 <= lon <= 180.0):
        return MISSION_INVALID_PARAM6_Y, f"item {item.seq} {name}: longitude out of range"
    if altitude and not math.isfinite(item.z):
        return MISSION_INVALID_PARAM7, f"item {item.seq} {name}: altitude not finite"
    return None


def validate_fence_item(item: MissionItem) -> tuple[int, str] | None:
    """None when the item is a fence item this vehicle stores, else (MAV_MISSION_RESULT, reason)."""
    name = FENCE_NAMES.get(item.command)
    if name is None:
        return MISSION_UNSUPPORTED, f"fence item {item.seq}: command {item.command} is not a fence item"
    bad = _position_refusal(item, name, item.command == FENCE_RETURN_POINT)
    if bad is not None:
        return bad
    if item.command in POLYGON and math.isfinite(item.param1) and item.param1 < 2.5:
        # PX4 (mavlink_mission.cpp): a vertex count below 3 ("Fence: too few vertices") is MAV_MISSION_ERROR
        return MISSION_ERROR, f"item {item.seq} {name}: too few vertices ({item.param1:g}, at least 3)"
    if item.command in POLYGON and not (
        math.isfinite(item.param1) and item.param1 <= MAX_VERTICES and item.param1 == int(item.param1)
    ):
        return MISSION_INVALID_PARAM1, f"item {item.seq} {name}: vertex count {item.param1} (3 to {MAX_VERTICES})"
    if item.command in CIRCLE and not (math.isfinite(item.param1) and item.param1 >= 0.0):
        # PX4 stores any radius; 0 (MAVSDK's empty circle) is a circle with nothing inside, which the
        # geofence leaves out as PX4's does when home is not inside it (commander/monitors.py)
        return MISSION_INVALID_PARAM1, f"item {item.seq} {name}: radius {item.param1} must be >= 0"
    return None


def validate_fence(items: list[MissionItem]) -> tuple[int, str] | None:
    """Each item, and each polygon: ``param1`` consecutive vertices of one kind, each giving that count."""
    for it in items:
        bad = validate_fence_item(it)
        if bad is not None:
            return bad
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in POLYGON:
            n = int(it.param1)
            group = items[i : i + n]
            if len(group) < n or any(g.command != it.command or g.param1 != it.param1 for g in group):
                return MISSION_INVALID_PARAM1, (
                    f"item {it.seq} {FENCE_NAMES[it.command]}: a polygon of {n} vertices "
                    f"needs {n} consecutive vertices of its kind with that count"
                )
            i += n
        else:
            i += 1
    return None


def validate_rally_item(item: MissionItem) -> tuple[int, str] | None:
    if item.command != RALLY_POINT:
        return MISSION_UNSUPPORTED, f"rally item {item.seq}: command {item.command} is not NAV_RALLY_POINT"
    return _position_refusal(item, "NAV_RALLY_POINT", True)


def validate_rally(items: list[MissionItem]) -> tuple[int, str] | None:
    for it in items:
        bad = validate_rally_item(it)
        if bad is not None:
            return bad
    return None


def rally_ned(item: MissionItem, origin, home: Vec3) -> Vec3:
    """A rally point in local NED (its altitude relative to home in the relative frames)."""
    n, e, _ = geodetic_to_ned(origin, item.x * 1e-7, item.y * 1e-7, origin[2])
    d = home[2] - item.z if item.frame in RELATIVE_FRAMES else origin[2] - item.z
    return n, e, d
