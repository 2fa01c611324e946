"""MAVLink's standard modes beside PX4's custom modes, as PX4 serves them to recent QGroundControl:
AVAILABLE_MODES (one per mode, on MAV_CMD_REQUEST_MESSAGE with param2 = its index from 1, or 0 for
all), CURRENT_MODE (streamed, and sent at once with the HEARTBEAT when the mode changes),
AVAILABLE_MODES_MONITOR (its ``seq`` would change with the set of modes; this vehicle's set never
does), and MAV_CMD_DO_SET_STANDARD_MODE.

The mapping is PX4's for a multicopter (its ``standard_modes.hpp``): Position -> POSITION_HOLD,
Altitude -> ALTITUDE_HOLD, Orbit -> ORBIT, Return -> SAFE_RECOVERY, Mission, Land and Takeoff to
their own; Hold, Offboard and Follow Target are non-standard and carry PX4's name. Orbit is not
user-selectable (it needs MAV_CMD_DO_ORBIT). The three messages are in pymavlink's development
dialect (not yet in its common one): packed with their own classes, on the same links.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import development as dialect

from trisitl_foundation.mavlink_io import mavlink

from autopilot.system.command_result import CommandResult, Result
from autopilot.system.modes import Mode, custom_mode

NON_STANDARD = mavlink.MAV_STANDARD_MODE_NON_STANDARD
# (mode, standard mode, PX4's name, properties), in PX4's nav_state order
MODE_TABLE = (
    (Mode.ALTCTL, mavlink.MAV_STANDARD_MODE_ALTITUDE_HOLD, "Altitude", 0),
    (Mode.POSCTL, mavlink.MAV_STANDARD_MODE_POSITION_HOLD, "Position", 0),
    (Mode.MISSION, mavlink.MAV_STANDARD_MODE_MISSION, "Mission", 0),
    (Mode.HOLD, NON_STANDARD, "Hold", 0),
    (Mode.RTL, mavlink.MAV_STANDARD_MODE_SAFE_RECOVERY, "Return", 0),
    (Mode.OFFBOARD, NON_STANDARD, "Offboard", 0),
    (Mode.TAKEOFF, mavlink.MAV_STANDARD_MODE_TAKEOFF, "Takeoff", 0),
    (Mode.LAND, mavlink.MAV_STANDARD_MODE_LAND, "Land", 0),
    (Mode.FOLLOW, NON_STANDARD, "Follow Target", 0),
    (Mode.ORBIT, mavlink.MAV_STANDARD_MODE_ORBIT, "Orbit", dialect.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE),
)
STANDARD_OF = {mode: std for mode, std, _, _ in MODE_TABLE}
MODE_OF = {std: mode for mode, std, _, _ in MODE_TABLE if std != NON_STANDARD}
MODES_SEQ = 0  # AVAILABLE_MODES_MONITOR.seq: the set of modes is fixed
MSG_ID_AVAILABLE_MODES = dialect.MAVLINK_MSG_ID_AVAILABLE_MODES


def available_mode(index: int):
    """AVAILABLE_MODES for mode ``index`` (1..number of modes)."""
    mode, std, name, props = MODE_TABLE[index - 1]
    label = b"" if std != NON_STANDARD else name.encode()  # PX4 names only the non-standard ones
    return dialect.MAVLink_available_modes_message(len(MODE_TABLE), index, std, custom_mode(mode), props, label)


def available_modes(index: int) -> tuple | None:
    """REQUEST_MESSAGE(AVAILABLE_MODES, param2 = ``index``): every mode for 0, one for 1..N, None past N."""
    if index == 0:
        return tuple(available_mode(k) for k in range(1, len(MODE_TABLE) + 1))
    if 1 <= index <= len(MODE_TABLE):
        return (available_mode(index),)
    return None


def current_mode(fc):
    """CURRENT_MODE: the mode flown; the intended one is unknown (0) while a failsafe chose it."""
    mode = custom_mode(fc.mode)
    return dialect.MAVLink_current_mode_message(
        STANDARD_OF.get(fc.mode, NON_STANDARD), mode, 0 if fc.failsafe else mode
    )


def available_modes_monitor():
    return dialect.MAVLink_available_modes_monitor_message(MODES_SEQ)


def set_standard_mode(fc, standard: int) -> CommandResult:
    """MAV_CMD_DO_SET_STANDARD_MODE: the PX4 mode behind ``standard``, entered as a mode change."""
    mode = MODE_OF.get(standard)
    if mode is None:
        return CommandResult(Result.UNSUPPORTED, f"Standard mode {standard} not supported")
    return fc.set_mode(mode)
