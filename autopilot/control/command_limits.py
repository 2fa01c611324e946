"""Sanity bounds on what commands and missions may ask of the vehicle (docs/safety.md).

PX4 has its own (MIS_DIST_1WP, the geofence, altitude checks); these are
this vehicle's, checked where the command or mission is accepted, and
refused with a reason.
"""

from __future__ import annotations

import math

from trisitl_foundation.rotations import Vec3

MAX_DISTANCE = 10_000.0  # m: horizontal distance from home of any target (goto, waypoint, setpoint)
MAX_HEIGHT = 500.0  # m: the highest target above home
MIN_HEIGHT = -100.0  # m: the lowest waypoint below home (a valley); not for takeoff
MIN_TAKEOFF_HEIGHT = 0.5  # m above home: a takeoff target must be above the ground it leaves
MAX_JUMPS_PER_SECOND = 10  # DO_JUMPs within one second of flight: more is a loop that flies nothing


def target_refusal(what: str, target: Vec3, home: Vec3, min_height: float = MIN_HEIGHT) -> str | None:
    """Why ``target`` (local NED) is out of bounds relative to ``home``, or None."""
    if not all(math.isfinite(c) for c in target):
        return f"{what}: target not finite"
    d = math.hypot(target[0] - home[0], target[1] - home[1])
    if d > MAX_DISTANCE:
        return f"{what}: {d / 1000:.1f} km from home, beyond {MAX_DISTANCE / 1000:.0f} km"
    h = home[2] - target[2]
    if h > MAX_HEIGHT:
        return f"{what}: {h:.0f} m above home, beyond {MAX_HEIGHT:.0f} m"
    if h < min_height:
        return f"{what}: {-h:.1f} m below home" if h < 0 else f"{what}: {h:.1f} m above home, below {min_height} m"
    return None
