"""The parameters of the commander: the mission check, the failsafes and the geofence breach, auto-disarm,
the battery, motor failure detection.

Declared here, next to the code that reads them (``commander.py``, ``monitors.py``, ``battery.py``);
``autopilot/parameters.py`` puts the groups in the PARAM_VALUE order.
"""

from __future__ import annotations

from autopilot.system.params import FLOAT, INT32, ParamDef

LINK_LOSS_VALUES = (0, 1, 2, 3, 5, 6)  # PX4's NAV_DLL_ACT values (NAV_RCL_ACT: without 0); 4 is not one

# --- the stored mission's feasibility findings (commander.py, autopilot/missions/mission_feasibility.py)
MISSION_CHECK: tuple[ParamDef, ...] = (
    ParamDef(
        "MIS_DIST_1WP",
        10000.0,
        -1.0,
        100000.0,
        FLOAT,
        "warning (STATUSTEXT) when the first waypoint is at least this far from home (m, horizontal); "
        "no effect on the mission's validity (PX4); 0 or less: off",
        unit="m",
    ),
)

# --- commander and failsafes (monitors.py)
FAILSAFES: tuple[ParamDef, ...] = (
    ParamDef("COM_OF_LOSS_T", 1.0, 0.1, 60.0, FLOAT, "offboard setpoint loss timeout (s)", unit="s"),
    ParamDef("COM_OBL_ACT", 1, 0, 2, INT32, "offboard loss action: 0 Land, 1 Hold, 2 Return"),
    ParamDef(
        "COM_RC_LOSS_T",
        0.5,
        0.0,
        35.0,
        FLOAT,
        "manual control (MANUAL_CONTROL) loss timeout: older sticks count as centred, then NAV_RCL_ACT (s)",
        unit="s",
    ),
    ParamDef(
        "NAV_RCL_ACT",
        2,
        1,
        6,
        INT32,
        "manual control loss action: 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm (PX4's values)",
        values=LINK_LOSS_VALUES[1:],
    ),
    ParamDef(
        "COM_RCL_EXCEPT",
        0,
        0,
        7,
        INT32,
        "manual control loss ignored in (bits): 0 Mission, 1 auto modes "
        "(Hold, Takeoff, Land, Return, Orbit), 2 Offboard",
    ),
    ParamDef("COM_DL_LOSS_T", 10.0, 5.0, 300.0, FLOAT, "data link (GCS HEARTBEAT) loss timeout (s)", unit="s"),
    ParamDef(
        "NAV_DLL_ACT",
        0,
        0,
        6,
        INT32,
        "data link loss action: 0 disabled, 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm (PX4's values)",
        values=LINK_LOSS_VALUES,
    ),
)

# --- geofence (monitors.py's GeofenceBreach on autopilot/missions/geofence.py); PX4 names, values, defaults
GEOFENCE: tuple[ParamDef, ...] = (
    ParamDef(
        "GF_ACTION",
        2,
        0,
        5,
        INT32,
        "geofence breach action: 0 none, 1 warning, 2 Hold, 3 Return, 4 Terminate, 5 Land",
    ),
    ParamDef(
        "GF_MAX_HOR_DIST",
        0.0,
        0.0,
        10000.0,
        FLOAT,
        "geofence: maximum horizontal distance from home (m; 0 off)",
        unit="m",
    ),
    ParamDef("GF_MAX_VER_DIST", 0.0, 0.0, 10000.0, FLOAT, "geofence: maximum height above home (m; 0 off)", unit="m"),
    ParamDef(
        "GF_PREDICT", 1, 0, 1, INT32, "geofence: 1 breach predicted from the braking distance, 0 the position only"
    ),
)

# --- auto-disarm (commander.py)
AUTO_DISARM: tuple[ParamDef, ...] = (
    ParamDef("COM_DISARM_LAND", 2.0, -1.0, 20.0, FLOAT, "auto-disarm this long after landing (s; -1 off)", unit="s"),
    ParamDef(
        "COM_DISARM_PRFLT",
        10.0,
        -1.0,
        60.0,
        FLOAT,
        "auto-disarm this long after arming without takeoff (s; -1 off)",
        unit="s",
    ),
)

# --- battery (battery.py, docs/battery.md): PX4's names, meanings and defaults
BATTERY: tuple[ParamDef, ...] = (
    ParamDef(
        "BAT_LOW_THR",
        0.15,
        0.12,
        0.5,
        FLOAT,
        "low battery: a warning below this remaining charge (fraction)",
        unit="norm",
    ),
    ParamDef(
        "BAT_CRIT_THR",
        0.07,
        0.05,
        0.25,
        FLOAT,
        "critical battery: COM_LOW_BAT_ACT below this remaining charge, arming refused (fraction)",
        unit="norm",
    ),
    ParamDef(
        "BAT_EMERGEN_THR",
        0.05,
        0.03,
        0.1,
        FLOAT,
        "emergency battery: COM_LOW_BAT_ACT below this remaining charge (fraction)",
        unit="norm",
    ),
    ParamDef(
        "COM_LOW_BAT_ACT",
        0,
        0,
        3,
        INT32,
        "battery failsafe: 0 warning, 2 Land, 3 Return at critical and Land at emergency (PX4's values)",
        values=(0, 2, 3),
    ),
    ParamDef("BAT1_N_CELLS", 4, 1, 14, INT32, "cells in series (the voltage-based estimate's; the shipped pack's 4)"),
    ParamDef(
        "BAT1_V_CHARGED",
        4.05,
        3.8,
        4.4,
        FLOAT,
        "a full cell's voltage (V; the voltage-based estimate's)",
        unit="V",
    ),
    ParamDef(
        "BAT1_V_EMPTY",
        3.6,
        2.5,
        3.8,
        FLOAT,
        "an empty cell's voltage (V; the voltage-based estimate's)",
        unit="V",
    ),
)

# --- motor failure detection (commander.py, failure_detector.py, docs/safety.md)
FAILURE_DETECTION: tuple[ParamDef, ...] = (
    ParamDef(
        "FD_ACT_EN",
        1,
        0,
        1,
        INT32,
        "motor failure detection from the ESC report: 1 a failed motor terminates the flight, 0 off",
    ),
    ParamDef("FD_ACT_MOT_TOUT", 100, 10, 10000, INT32, "a motor off its command this long has failed (ms)", unit="ms"),
)

PARAMS = (*MISSION_CHECK, *FAILSAFES, *GEOFENCE, *AUTO_DISARM, *BATTERY, *FAILURE_DETECTION)
