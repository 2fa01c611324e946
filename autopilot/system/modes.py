"""This vehicle's flight modes and landed states, on PX4's mode numbers
(:mod:`trisitl_foundation.px4_modes`)."""

from __future__ import annotations

import enum

from trisitl_foundation import px4_modes


class Mode(enum.Enum):
    """The navigator modes; the value is the PX4 mode name ground stations show."""

    POSCTL = "POSCTL"  # Position: MANUAL_CONTROL sticks as velocities, centred holds
    ALTCTL = "ALTCTL"  # Altitude: sticks as tilt and climb rate
    HOLD = "AUTO_LOITER"
    TAKEOFF = "AUTO_TAKEOFF"
    LAND = "AUTO_LAND"
    RTL = "AUTO_RTL"
    MISSION = "AUTO_MISSION"
    OFFBOARD = "OFFBOARD"
    ORBIT = "POSCTL_ORBIT"  # MAV_CMD_DO_ORBIT
    FOLLOW = "AUTO_FOLLOW_TARGET"  # Follow Me: FOLLOW_TARGET from a ground station


_DECODING = {px4_modes.MODES[m.value]: m for m in Mode}


def custom_mode(mode: Mode) -> int:
    return px4_modes.custom_mode(mode.value)


def mode_from_px4(main: int, sub: int) -> Mode | None:
    """The mode for a (main, sub) pair, or None when this vehicle has no such mode."""
    if main not in px4_modes.SUB_MODES:
        sub = 0  # only AUTO and POSCTL use the sub mode
    return _DECODING.get((main, sub))


def px4_mode_name(main: int, sub: int) -> str:
    return px4_modes.name(px4_modes.encode(main, sub if main in px4_modes.SUB_MODES else 0))


class LandedState(enum.IntEnum):
    """Values of MAV_LANDED_STATE."""

    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4
