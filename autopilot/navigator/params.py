"""The parameters of the navigator: speeds and limits of the references, Return, missions, the manual
modes, follow-me.

Declared here, next to the modes that read them; ``autopilot/parameters.py`` puts the groups in the
PARAM_VALUE order.
"""

from __future__ import annotations

from autopilot.system.params import FLOAT, INT32, ParamDef

NAVIGATION: tuple[ParamDef, ...] = (
    # --- takeoff, landing, cruise and the shaped setpoints' limits (navigator.py, takeoff.py, land.py)
    ParamDef("MIS_TAKEOFF_ALT", 2.5, 0.5, 100.0, FLOAT, "takeoff altitude above the takeoff point (m)", unit="m"),
    ParamDef("MPC_TKO_SPEED", 1.5, 0.2, 5.0, FLOAT, "takeoff climb speed (m/s)", unit="m/s"),
    ParamDef("MPC_LAND_SPEED", 0.7, 0.2, 3.0, FLOAT, "landing descent speed (m/s)", unit="m/s"),
    ParamDef("MPC_XY_CRUISE", 3.0, 0.5, 10.0, FLOAT, "horizontal speed of goto, RTL and missions (m/s)", unit="m/s"),
    ParamDef("MPC_XY_VEL_MAX", 5.0, 0.5, 15.0, FLOAT, "horizontal speed limit of shaped setpoints (m/s)", unit="m/s"),
    ParamDef("MPC_Z_VEL_MAX_UP", 2.0, 0.2, 8.0, FLOAT, "climb speed limit of shaped setpoints (m/s)", unit="m/s"),
    ParamDef("MPC_Z_VEL_MAX_DN", 1.0, 0.2, 4.0, FLOAT, "descent speed limit of shaped setpoints (m/s)", unit="m/s"),
    ParamDef("MPC_ACC_HOR", 2.0, 0.2, 10.0, FLOAT, "horizontal acceleration of shaped setpoints (m/s^2)", unit="m/s^2"),
    ParamDef("MPC_ACC_VERT", 2.0, 0.2, 10.0, FLOAT, "vertical acceleration of shaped setpoints (m/s^2)", unit="m/s^2"),
    # --- Return (rtl.py, return_types.py; docs/safety.md): PX4's RTL_* names and meanings
    ParamDef(
        "RTL_RETURN_ALT",
        30.0,
        0.0,
        500.0,
        FLOAT,
        "Return: altitude above the destination flown at (m; RTL_CONE_ANG lowers it near the destination)",
        unit="m",
    ),
    ParamDef(
        "RTL_TYPE",
        0,
        0,
        6,
        INT32,
        "return type: 0 direct to home or a rally point, 1 direct to the mission "
        "landing or a rally point, 2 mission path to the landing else reversed "
        "home, 3 direct to the closest of all, 4 mission path, landing or home "
        "by item count, 5 direct to a rally point only, 6 home if the battery "
        "allows else a rally point (PX4's values)",
    ),
    ParamDef(
        "RTL_DESCEND_ALT",
        30.0,
        0.0,
        500.0,
        FLOAT,
        "Return: descend to this height above the destination before RTL_LAND_DELAY and the landing (m)",
        unit="m",
    ),
    ParamDef(
        "RTL_LAND_DELAY",
        0.0,
        -1.0,
        300.0,
        FLOAT,
        "Return: wait this long at RTL_DESCEND_ALT before landing (s; -1 loiter there, no landing)",
        unit="s",
    ),
    ParamDef(
        "RTL_MIN_DIST",
        10.0,
        0.5,
        100.0,
        FLOAT,
        "Return: within this horizontal distance of the destination the return altitude is the cone's (m)",
        unit="m",
    ),
    ParamDef(
        "RTL_CONE_ANG",
        45,
        0,
        90,
        INT32,
        "Return: half-angle of the cone over the destination that "
        "bounds the return altitude (deg; 0 no cone, always RTL_RETURN_ALT)",
        unit="deg",
    ),
    ParamDef(
        "RTL_APPR_FORCE",
        0,
        0,
        1,
        INT32,
        "Return: 1 only destinations with a VTOL landing approach "
        "(PX4 applies it to a VTOL flying as a fixed-wing: no effect here)",
    ),
    ParamDef(
        "GF_AVOID_NODES",
        100,
        0,
        200,
        INT32,
        "Return: most fence corners its path round the geofence may use "
        "(0 off: straight; a fence needing more: straight)",
    ),
    # --- mission legs and offboard tracking (mission.py, orbit.py, navigator.py)
    ParamDef("NAV_ACC_RAD", 1.0, 0.05, 50.0, FLOAT, "default waypoint acceptance radius (m)", unit="m"),
    ParamDef(
        "MPC_JERK_AUTO", 4.0, 0.5, 50.0, FLOAT, "jerk limit of the smooth mission reference (m/s^3)", unit="m/s^3"
    ),
    ParamDef(
        "MPC_XY_TRAJ_P",
        0.5,
        0.1,
        1.0,
        FLOAT,
        "share of MPC_ACC_HOR a mission corner flown through may take as centripetal acceleration",
        unit="norm",
    ),
    ParamDef("MPC_JERK_MAX", 8.0, 0.5, 50.0, FLOAT, "jerk limit of offboard setpoint tracking (m/s^3)", unit="m/s^3"),
)

MODES: tuple[ParamDef, ...] = (
    # --- the items a mission needs (mission.py)
    ParamDef(
        "MIS_TKO_LAND_REQ",
        0,
        0,
        5,
        INT32,
        "mission items required: 0 none, 1 a takeoff, 2 a landing, 3 both, 4 both or neither, "
        "5 as 4 on the ground and a landing in the air (PX4's 0-5)",
    ),
    # --- yaw of every reference (navigator.py) and the manual modes' sticks (position.py, altitude.py)
    ParamDef(
        "MPC_YAWRAUTO_MAX",
        45.0,
        5.0,
        360.0,
        FLOAT,
        "yaw rate limit of every reference, offboard yaw rates too (deg/s; the tail servo's yaw costs tilt)",
        unit="deg/s",
    ),
    ParamDef(
        "MPC_VEL_MANUAL",
        10.0,
        0.5,
        20.0,
        FLOAT,
        "Position mode: horizontal speed at full stick (m/s; MPC_XY_VEL_MAX still limits it)",
        unit="m/s",
    ),
    ParamDef(
        "MPC_HOLD_DZ",
        0.1,
        0.0,
        0.9,
        FLOAT,
        "stick deadzone of the manual modes (fraction of the travel)",
        unit="norm",
    ),
    ParamDef(
        "MPC_MAN_Y_MAX",
        150.0,
        0.0,
        400.0,
        FLOAT,
        "manual modes: yaw rate at full stick (deg/s; MPC_YAWRAUTO_MAX still limits it)",
        unit="deg/s",
    ),
    ParamDef(
        "MPC_MAN_TILT_MAX",
        35.0,
        1.0,
        85.0,
        FLOAT,
        "Altitude mode: tilt at full roll / pitch stick (deg)",
        unit="deg",
    ),
    # --- the mission reference (mission.py)
    ParamDef(
        "TRI_MIS_REF",
        0,
        0,
        1,
        INT32,
        "mission reference: 0 smooth jerk-limited, 1 the paper's linear interpolation",
    ),
    ParamDef(
        "TRI_MIS_ACC",
        2.0,
        0.1,
        20.0,
        FLOAT,
        "linear mission reference: corner acceleration saturation (m/s^2)",
        unit="m/s^2",
    ),
)

# --- follow-me (FOLLOW_TARGET, AUTO_FOLLOW_TARGET: follow.py); PX4's FLW_TGT_*
FOLLOW: tuple[ParamDef, ...] = (
    ParamDef(
        "FLW_TGT_HT",
        8.0,
        8.0,
        500.0,
        FLOAT,
        "follow-me height above home (FLW_TGT_ALT_M 0, 1) or the target (2) (m)",
        unit="m",
    ),
    ParamDef("FLW_TGT_DST", 8.0, 1.0, 1000.0, FLOAT, "follow-me horizontal distance from the target (m)", unit="m"),
    ParamDef(
        "FLW_TGT_FA",
        180.0,
        -180.0,
        180.0,
        FLOAT,
        "follow-me angle from the target's course, clockwise (deg): 0 ahead, 90 right, 180 behind",
        unit="deg",
    ),
    ParamDef(
        "FLW_TGT_RS",
        0.1,
        0.0,
        1.0,
        FLOAT,
        "follow-me target smoothing: lower follows the target's changes sooner, higher filters more (0.1 to 0.9 used)",
        unit="norm",
    ),
    ParamDef(
        "FLW_TGT_ALT_M",
        0,
        0,
        2,
        INT32,
        "follow-me altitude: 0 FLW_TGT_HT above home, 1 above the terrain (flat here: as 0), 2 above the target",
    ),
    ParamDef(
        "FLW_TGT_MAX_VEL",
        5.0,
        0.0,
        20.0,
        FLOAT,
        "follow-me: the largest tangential speed round the target when the follow angle changes (m/s)",
        unit="m/s",
    ),
)

PARAMS = (*NAVIGATION, *MODES, *FOLLOW)
