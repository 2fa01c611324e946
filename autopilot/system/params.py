"""Parameters: definitions, validation and persistence (pure but for the file).

Names follow PX4 where PX4 has the parameter (MIS_TAKEOFF_ALT, COM_OF_LOSS_T,
MPC_*, CAL_*_ID, SYS_HITL) so ground stations find what they look for; the
paper's controller lives under ``TRI_``. Names are at most 16 characters
(PARAM_VALUE.param_id). Every value is checked on set: finite, in range,
integral for INT32 parameters, and the gain set it would produce must pass
the paper's gain check. A refused set leaves the old value.

Persistence: only values set by the user (differing from the default; not
a preset's values, which hold for one run) are written, as JSON, atomically (temporary file, fsync, rename), so a crash
never leaves a half-written file.
"""

from __future__ import annotations

import builtins
import contextlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, cast

from autopilot.control import outputs
from autopilot.control.controller import Gains
from autopilot.control.gain_check import check_gains
from autopilot.system.storage import write_json_atomic

FLOAT, INT32 = "float", "int32"
LINK_LOSS_VALUES = (0, 1, 2, 3, 5, 6)  # PX4's NAV_DLL_ACT values (NAV_RCL_ACT: without 0); 4 is not one


@dataclass(frozen=True)
class ParamDef:
    name: str
    default: float
    minimum: float
    maximum: float
    kind: str = FLOAT
    description: str = ""
    reboot: bool = False  # takes effect at the next start
    values: tuple | None = None  # the only values allowed (an enumeration with gaps), None: the range


def _defs() -> list[ParamDef]:
    f, i = FLOAT, INT32
    g = Gains()  # Table 2: one source for the defaults
    return [
        # --- the paper's controller (Table 2) and resolver
        ParamDef("TRI_KX", g.k_x, 0.01, 100.0, f, "position gain k_x (per unit mass), eq 15"),
        ParamDef("TRI_KV", g.k_v, 0.01, 100.0, f, "velocity gain k_v (per unit mass), eq 15"),
        ParamDef("TRI_KI", g.k_i, 0.0, 100.0, f, "position integral gain k_i (per unit mass), eq 15"),
        ParamDef("TRI_KR", g.k_R, 0.01, 1000.0, f, "attitude gain k_R (per unit inertia), eq 10"),
        ParamDef("TRI_KOMEGA", g.k_Omega, 0.01, 1000.0, f, "angular-rate gain k_Omega (per unit inertia), eq 10"),
        ParamDef("TRI_CHI_MAX", g.chi_max, 0.0, 100.0, f, "integrator saturation ||chi|| (m s)"),
        # 0.02 s suits the 250 Hz controller of real flights (0.15 s lags it: 14 cm tracking error
        # on a 1 m move); the paper preset (60 Hz, impulsive corners) uses Gains' 0.15 s
        ParamDef("TRI_RATES_TAU", 0.02, 0.0, 2.0, f, "Omega_d filter time constant (s)"),
        ParamDef("TRI_CTRL_RATE", 250.0, 10.0, 1000.0, f, "controller rate on the plant clock (Hz)"),
        ParamDef("TRI_RESOLVER", 0, 0, 1, i, "command signal resolver: 0 closed form, 1 Newton-Raphson"),
        ParamDef("TRI_NR_ITER", 12, 1, 50, i, "Newton-Raphson iteration cap per input"),
        ParamDef("TRI_ALLOC_MODEL", 0, 0, 1, i, "resolver torque model: 0 exact, 1 the paper's eq 30"),
        ParamDef(
            "TRI_ESTIMATOR",
            1,
            0,
            1,
            i,
            "state estimator: 0 ground truth (HIL_STATE_QUATERNION), 1 EKF (default)",
            reboot=True,
        ),
        # --- navigation
        ParamDef("MIS_TAKEOFF_ALT", 2.5, 0.5, 100.0, f, "takeoff altitude above the takeoff point (m)"),
        ParamDef("MPC_TKO_SPEED", 1.5, 0.2, 5.0, f, "takeoff climb speed (m/s)"),
        ParamDef("MPC_LAND_SPEED", 0.7, 0.2, 3.0, f, "landing descent speed (m/s)"),
        ParamDef("MPC_XY_CRUISE", 3.0, 0.5, 10.0, f, "horizontal speed of goto, RTL and missions (m/s)"),
        ParamDef("MPC_XY_VEL_MAX", 5.0, 0.5, 15.0, f, "horizontal speed limit of shaped setpoints (m/s)"),
        ParamDef("MPC_Z_VEL_MAX_UP", 2.0, 0.2, 8.0, f, "climb speed limit of shaped setpoints (m/s)"),
        ParamDef("MPC_Z_VEL_MAX_DN", 1.0, 0.2, 4.0, f, "descent speed limit of shaped setpoints (m/s)"),
        ParamDef("MPC_ACC_HOR", 2.0, 0.2, 10.0, f, "horizontal acceleration of shaped setpoints (m/s^2)"),
        ParamDef("MPC_ACC_VERT", 2.0, 0.2, 10.0, f, "vertical acceleration of shaped setpoints (m/s^2)"),
        # --- Return (autopilot/navigator/rtl.py, return_types.py; docs/safety.md): PX4's RTL_* names and meanings
        ParamDef(
            "RTL_RETURN_ALT",
            30.0,
            0.0,
            500.0,
            f,
            "Return: altitude above the destination flown at (m; RTL_CONE_ANG lowers it near the destination)",
        ),
        ParamDef(
            "RTL_TYPE",
            0,
            0,
            6,
            i,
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
            f,
            "Return: descend to this height above the destination before RTL_LAND_DELAY and the landing (m)",
        ),
        ParamDef(
            "RTL_LAND_DELAY",
            0.0,
            -1.0,
            300.0,
            f,
            "Return: wait this long at RTL_DESCEND_ALT before landing (s; -1 loiter there, no landing)",
        ),
        ParamDef(
            "RTL_MIN_DIST",
            10.0,
            0.5,
            100.0,
            f,
            "Return: within this horizontal distance of the destination the return altitude is the cone's (m)",
        ),
        ParamDef(
            "RTL_CONE_ANG",
            45,
            0,
            90,
            i,
            "Return: half-angle of the cone over the destination that "
            "bounds the return altitude (deg; 0 no cone, always RTL_RETURN_ALT)",
        ),
        ParamDef(
            "RTL_APPR_FORCE",
            0,
            0,
            1,
            i,
            "Return: 1 only destinations with a VTOL landing approach "
            "(PX4 applies it to a VTOL flying as a fixed-wing: no effect here)",
        ),
        ParamDef(
            "GF_AVOID_NODES",
            100,
            0,
            200,
            i,
            "Return: most fence corners its path round the geofence may use "
            "(0 off: straight; a fence needing more: straight)",
        ),
        ParamDef("NAV_ACC_RAD", 1.0, 0.05, 50.0, f, "default waypoint acceptance radius (m)"),
        ParamDef("MPC_JERK_AUTO", 4.0, 0.5, 50.0, f, "jerk limit of the smooth mission reference (m/s^3)"),
        ParamDef(
            "MPC_XY_TRAJ_P",
            0.5,
            0.1,
            1.0,
            f,
            "share of MPC_ACC_HOR a mission corner flown through may take as centripetal acceleration",
        ),
        ParamDef("MPC_JERK_MAX", 8.0, 0.5, 50.0, f, "jerk limit of offboard setpoint tracking (m/s^3)"),
        ParamDef(
            "MIS_DIST_1WP",
            10000.0,
            -1.0,
            100000.0,
            f,
            "warning (STATUSTEXT) when the first waypoint is at least this far from home (m, horizontal); "
            "no effect on the mission's validity (PX4); 0 or less: off",
        ),
        ParamDef(
            "MIS_TKO_LAND_REQ",
            0,
            0,
            5,
            i,
            "mission items required: 0 none, 1 a takeoff, 2 a landing, 3 both, 4 both or neither, "
            "5 as 4 on the ground and a landing in the air (PX4's 0-5)",
        ),
        ParamDef(
            "MPC_YAWRAUTO_MAX",
            45.0,
            5.0,
            360.0,
            f,
            "yaw rate limit of every reference, offboard yaw rates too (deg/s; the tail servo's yaw costs tilt)",
        ),
        ParamDef(
            "MPC_VEL_MANUAL",
            10.0,
            0.5,
            20.0,
            f,
            "Position mode: horizontal speed at full stick (m/s; MPC_XY_VEL_MAX still limits it)",
        ),
        ParamDef("MPC_HOLD_DZ", 0.1, 0.0, 0.9, f, "stick deadzone of the manual modes (fraction of the travel)"),
        ParamDef(
            "MPC_MAN_Y_MAX",
            150.0,
            0.0,
            400.0,
            f,
            "manual modes: yaw rate at full stick (deg/s; MPC_YAWRAUTO_MAX still limits it)",
        ),
        ParamDef("MPC_MAN_TILT_MAX", 35.0, 1.0, 85.0, f, "Altitude mode: tilt at full roll / pitch stick (deg)"),
        ParamDef(
            "TRI_MIS_REF", 0, 0, 1, i, "mission reference: 0 smooth jerk-limited, 1 the paper's linear interpolation"
        ),
        ParamDef("TRI_MIS_ACC", 2.0, 0.1, 20.0, f, "linear mission reference: corner acceleration saturation (m/s^2)"),
        # --- commander and failsafes
        ParamDef("COM_OF_LOSS_T", 1.0, 0.1, 60.0, f, "offboard setpoint loss timeout (s)"),
        ParamDef("COM_OBL_ACT", 1, 0, 2, i, "offboard loss action: 0 Land, 1 Hold, 2 Return"),
        ParamDef(
            "COM_RC_LOSS_T",
            0.5,
            0.0,
            35.0,
            f,
            "manual control (MANUAL_CONTROL) loss timeout: older sticks count as centred, then NAV_RCL_ACT (s)",
        ),
        ParamDef(
            "NAV_RCL_ACT",
            2,
            1,
            6,
            i,
            "manual control loss action: 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm (PX4's values)",
            values=LINK_LOSS_VALUES[1:],
        ),
        ParamDef(
            "COM_RCL_EXCEPT",
            0,
            0,
            7,
            i,
            "manual control loss ignored in (bits): 0 Mission, 1 auto modes "
            "(Hold, Takeoff, Land, Return, Orbit), 2 Offboard",
        ),
        ParamDef("COM_DL_LOSS_T", 10.0, 5.0, 300.0, f, "data link (GCS HEARTBEAT) loss timeout (s)"),
        ParamDef(
            "NAV_DLL_ACT",
            0,
            0,
            6,
            i,
            "data link loss action: 0 disabled, 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm (PX4's values)",
            values=LINK_LOSS_VALUES,
        ),
        # --- geofence (autopilot/missions/geofence.py, GeofenceBreach monitor); PX4 names, values, defaults
        ParamDef(
            "GF_ACTION", 2, 0, 5, i, "geofence breach action: 0 none, 1 warning, 2 Hold, 3 Return, 4 Terminate, 5 Land"
        ),
        ParamDef("GF_MAX_HOR_DIST", 0.0, 0.0, 10000.0, f, "geofence: maximum horizontal distance from home (m; 0 off)"),
        ParamDef("GF_MAX_VER_DIST", 0.0, 0.0, 10000.0, f, "geofence: maximum height above home (m; 0 off)"),
        ParamDef(
            "GF_PREDICT", 1, 0, 1, i, "geofence: 1 breach predicted from the braking distance, 0 the position only"
        ),
        ParamDef("COM_DISARM_LAND", 2.0, -1.0, 20.0, f, "auto-disarm this long after landing (s; -1 off)"),
        ParamDef(
            "COM_DISARM_PRFLT", 10.0, -1.0, 60.0, f, "auto-disarm this long after arming without takeoff (s; -1 off)"
        ),
        # --- battery (autopilot/commander/battery.py, docs/battery.md): PX4's names, meanings and defaults
        ParamDef("BAT_LOW_THR", 0.15, 0.12, 0.5, f, "low battery: a warning below this remaining charge (fraction)"),
        ParamDef(
            "BAT_CRIT_THR",
            0.07,
            0.05,
            0.25,
            f,
            "critical battery: COM_LOW_BAT_ACT below this remaining charge, arming refused (fraction)",
        ),
        ParamDef(
            "BAT_EMERGEN_THR",
            0.05,
            0.03,
            0.1,
            f,
            "emergency battery: COM_LOW_BAT_ACT below this remaining charge (fraction)",
        ),
        ParamDef(
            "COM_LOW_BAT_ACT",
            0,
            0,
            3,
            i,
            "battery failsafe: 0 warning, 2 Land, 3 Return at critical and Land at emergency (PX4's values)",
            values=(0, 2, 3),
        ),
        ParamDef("BAT1_N_CELLS", 4, 1, 14, i, "cells in series (the voltage-based estimate's; the shipped pack's 4)"),
        ParamDef("BAT1_V_CHARGED", 4.05, 3.8, 4.4, f, "a full cell's voltage (V; the voltage-based estimate's)"),
        ParamDef("BAT1_V_EMPTY", 3.6, 2.5, 3.8, f, "an empty cell's voltage (V; the voltage-based estimate's)"),
        # --- what ground stations ask for (PX4 SITL values)
        ParamDef("CAL_ACC0_ID", 1310988, 0, 2**31 - 1, i, "accelerometer 0 device id (SITL)"),
        ParamDef("CAL_GYRO0_ID", 1310988, 0, 2**31 - 1, i, "gyro 0 device id (SITL)"),
        ParamDef("CAL_MAG0_ID", 197388, 0, 2**31 - 1, i, "magnetometer 0 device id (SITL)"),
        ParamDef("SYS_HITL", 0, 0, 0, i, "hardware in the loop: 0 (this is SITL)"),
        ParamDef("SYS_FAILURE_EN", 0, 0, 1, i, "failure injection (MAV_CMD_INJECT_FAILURE): 0 refused, 1 enabled"),
        ParamDef(
            "SYS_FAIL_BAT_LVL",
            2,
            1,
            3,
            i,
            "battery 'wrong' failure: the warning level reported (1 low, 2 critical, 3 emergency)",
        ),
        # --- the flight log (autopilot/mavlink/ulogger.py, docs/logs.md); PX4's SDLOG_*
        ParamDef(
            "SDLOG_MODE",
            0,
            -1,
            4,
            i,
            "when to log: -1 never, 0 from arming to disarming (a file per flight), "
            "1 from boot until the first disarm, 2 from boot until shutdown, 3 while "
            "AUX1 > 30 % (no AUX1 here: never), 4 from the first arming until shutdown",
            reboot=True,
        ),
        ParamDef(
            "SDLOG_PROFILE",
            1,
            0,
            4095,
            i,
            "logged topic sets (bits): 0 default, 1 estimator replay, "
            "3 system identification, 4 high rate (others: no topics here)",
            reboot=True,
        ),
        # --- motor failure detection (autopilot/commander/failure_detector.py, docs/safety.md)
        ParamDef(
            "FD_ACT_EN",
            1,
            0,
            1,
            i,
            "motor failure detection from the ESC report: 1 a failed motor terminates the flight, 0 off",
        ),
        ParamDef("FD_ACT_MOT_TOUT", 100, 10, 10000, i, "a motor off its command this long has failed (ms)"),
        # --- thrust-vector envelope (autopilot/control/envelope.py, docs/safety.md); PX4's meanings
        ParamDef("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, f, "maximum tilt of the thrust vector in flight (deg)"),
        ParamDef("MPC_TILTMAX_LND", 12.0, 10.0, 89.0, f, "maximum tilt of the thrust vector near the ground (deg)"),
        ParamDef(
            "MPC_THR_MIN",
            0.12,
            0.05,
            0.5,
            f,
            "minimum collective thrust, fraction of the maximum (upward, never negative)",
        ),
        ParamDef("MPC_THR_MAX", 1.0, 0.5, 1.0, f, "maximum collective thrust, fraction of the maximum"),
        ParamDef(
            "TRI_OMEGA_D_MAX",
            220.0,
            30.0,
            1000.0,
            f,
            "bound of the desired-rate feedforward Omega_d: its roll-pitch norm and its yaw (deg/s)",
        ),
        # --- follow-me (FOLLOW_TARGET, AUTO_FOLLOW_TARGET: autopilot/navigator/follow.py); PX4's FLW_TGT_*
        ParamDef(
            "FLW_TGT_HT", 8.0, 8.0, 500.0, f, "follow-me height above home (FLW_TGT_ALT_M 0, 1) or the target (2) (m)"
        ),
        ParamDef("FLW_TGT_DST", 8.0, 1.0, 1000.0, f, "follow-me horizontal distance from the target (m)"),
        ParamDef(
            "FLW_TGT_FA",
            180.0,
            -180.0,
            180.0,
            f,
            "follow-me angle from the target's course, clockwise (deg): 0 ahead, 90 right, 180 behind",
        ),
        ParamDef(
            "FLW_TGT_RS",
            0.1,
            0.0,
            1.0,
            f,
            "follow-me target smoothing: lower follows the target's changes sooner, higher filters more "
            "(0.1 to 0.9 used)",
        ),
        ParamDef(
            "FLW_TGT_ALT_M",
            0,
            0,
            2,
            i,
            "follow-me altitude: 0 FLW_TGT_HT above home, 1 above the terrain (flat here: as 0), 2 above the target",
        ),
        ParamDef(
            "FLW_TGT_MAX_VEL",
            5.0,
            0.0,
            20.0,
            f,
            "follow-me: the largest tangential speed round the target when the follow angle changes (m/s)",
        ),
        # --- EKF height reference (autopilot/estimation/ekf.py; EKF2_HGT_REF values; 2 range, 3 vision not fitted)
        ParamDef(
            "EKF2_HGT_REF",
            1,
            0,
            1,
            i,
            "EKF height reference: 0 barometer, 1 GPS (the baro's offset estimated)",
            reboot=True,
        ),
        ParamDef(
            "EKF2_PREDICT_US",
            10000,
            1000,
            20000,
            i,
            "EKF covariance prediction period (us): the IMU samples in it are predicted as one step "
            "(the nearest whole number of samples: 3 at 250 Hz)",
            reboot=True,
        ),
        # --- barometer calibration (autopilot/estimation/baro_calibration.py, docs/estimation.md); PX4's sensors module
        ParamDef(
            "SENS_BAR_AUTOCAL",
            1,
            0,
            3,
            i,
            "barometer auto calibration (bits): 0 the offset against the GNSS "
            "altitude once per start, on the ground (bit 1, PX4's thrust compensation, is not modelled)",
        ),
        ParamDef(
            "CAL_BARO0_OFF",
            0.0,
            -1e4,
            1e4,
            f,
            "barometer 0 offset (Pa), subtracted from its pressure; SENS_BAR_AUTOCAL writes it",
        ),
        *_output_defs(),
    ]


def _output_defs() -> list[ParamDef]:
    """PWM_MAIN_FUNCn, DISn, MINn, MAXn, FAILn of outputs 1..8 (PX4's pwm_out_sim, autopilot/control/outputs.py)."""
    o, i = outputs, INT32
    defs = []
    for n in range(1, o.OUTPUT_COUNT + 1):
        name = o.param_name
        if n <= len(o.WIRED):  # wired to the plant's rotors and servo: their function only
            w = o.WIRED[n - 1]
            what = f"Motor {w - o.MOTOR1 + 1}" if w < o.SERVO1 else "Servo 1 (the tail servo)"
            defs.append(
                ParamDef(
                    name("FUNC", n),
                    w,
                    w,
                    w,
                    i,
                    f"output {n} function: {w}, {what} (wired to the plant; no other function)",
                    values=(w,),
                )
            )
        else:
            defs.append(
                ParamDef(
                    name("FUNC", n),
                    o.DISABLED,
                    0,
                    o.ACTUATOR_SET1 + o.ACTUATOR_SET_COUNT - 1,
                    i,
                    f"output {n} function: 0 disabled, 1 constant min, 2 constant max, 101-112 "
                    "motor 1-12, 201-215 servo 1-15, 301-306 peripheral via actuator set 1-6 "
                    "(applied at the next disarm)",
                    values=o.FUNCTIONS,
                )
            )
        for kind, (lo, hi, default), what in (
            ("DIS", o.DISARMED_LIMITS, "disarmed value (us)"),
            ("MIN", o.MIN_LIMITS, "minimum value (us)"),
            ("MAX", o.MAX_LIMITS, "maximum value (us)"),
            ("FAIL", o.FAIL_LIMITS, "failsafe value (us; -1: the function's, the disarmed value)"),
        ):
            defs.append(ParamDef(name(kind, n), default, lo, hi, i, f"output {n} {what}"))
    return defs


GAIN_PARAMS = {"TRI_KX": "k_x", "TRI_KV": "k_v", "TRI_KI": "k_i", "TRI_KR": "k_R", "TRI_KOMEGA": "k_Omega"}


class ParamError(ValueError):
    """A refused parameter set; the message says why."""


class _ReadLog(dict):
    """The values dict while :meth:`ParamStore.reads` records: every name looked up is noted."""

    def __init__(self, values: dict[str, float]):
        super().__init__(values)
        self.read: set[str] = set()

    def __getitem__(self, name: str) -> float:
        self.read.add(name)
        return super().__getitem__(name)


class ParamStore:
    """All parameters of one vehicle, in a fixed order (the PARAM_VALUE index).

    Whoever builds something from parameters subscribes (:meth:`subscribe`) and learns of every
    change, whoever made it (a ground station, the vehicle itself, a file); :meth:`reads` tells a
    builder which parameters it read, so it rebuilds exactly when one of those changes."""

    def __init__(
        self,
        mass: float,
        path: Path | None = None,
        overrides: dict[str, float] | None = None,
        on_change: Callable[[str, float], None] | None = None,
    ):
        self.defs = _defs()
        self.index = {d.name: i for i, d in enumerate(self.defs)}
        self.values = {d.name: float(d.default) for d in self.defs}
        self.user: dict[str, float] = {}  # what set() or the file gave: what is persisted
        self._gain_check_key = None
        self._gain_check = None
        self.mass = mass
        self.path = Path(path) if path is not None else None
        self._listeners: list[Callable[[str, float], None]] = [on_change] if on_change is not None else []
        self.load_warnings: list[str] = []
        if self.path is not None and self.path.exists():
            self._load()
        for name, value in (overrides or {}).items():  # a preset: this run only, not persisted
            self.values[name] = self.validate(name, value)

    # ---------------------------------------------------------------- access
    def __len__(self) -> int:
        return len(self.defs)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def get_int(self, name: str) -> int:
        return int(self.values[name])

    def definition(self, name: str) -> ParamDef:
        return self.defs[self.index[name]]

    def names(self) -> list[str]:
        return [d.name for d in self.defs]

    def gains(self, **replace) -> dict[str, float]:
        g = {key: self.values[name] for name, key in GAIN_PARAMS.items()}
        g.update(replace)
        return g

    # ------------------------------------------------------------ validation
    def validate(self, name: str, value) -> float:
        if name not in self.index:
            raise ParamError(f"unknown parameter {name}")
        d = self.definition(name)
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ParamError(f"{name}: {value!r} is not a number") from None
        if not math.isfinite(v):
            raise ParamError(f"{name}: {v} is not finite")
        if d.kind == INT32 and v != int(v):
            raise ParamError(f"{name}: {v} is not an integer")
        if not (d.minimum <= v <= d.maximum):
            if d.minimum == d.maximum:  # a fixed value (SYS_HITL, the outputs wired to the rotors and servo)
                raise ParamError(f"{name}: {v:g} refused, fixed at {d.minimum:g}: {d.description}")
            raise ParamError(f"{name}: {v:g} out of range [{d.minimum:g}, {d.maximum:g}]")
        if d.values is not None and v not in d.values:
            raise ParamError(f"{name}: {v:g} is not one of {', '.join(str(x) for x in d.values)}")
        if name in GAIN_PARAMS:
            r = check_gains(mass=self.mass, refine=False, **self.gains(**{GAIN_PARAMS[name]: v}))  # type: ignore[arg-type]  # gains() has the five gains only
            if not r.ok:
                raise ParamError(f"{name}={v:g} rejected by the gain check: {r.reason}")
        return v

    def set(self, name: str, value) -> float:
        """Validate and set; persist; returns the stored value. Raises ParamError."""
        v = self.validate(name, value)
        changed = v != self.values[name]
        self.values[name] = v
        if self.user.get(name) != v:
            self.user[name] = v
            self.save()
        if changed:
            for listener in tuple(self._listeners):
                listener(name, v)
        return v

    def subscribe(self, listener: Callable[[str, float], None]) -> None:
        """``listener(name, value)`` after every change of a value, in the order subscribed."""
        self._listeners.append(listener)

    @contextlib.contextmanager
    def reads(self) -> Iterator[builtins.set[str]]:  # (set: the method above, in this class)
        """``with params.reads() as used:`` the names read inside the block (``[]`` and
        :meth:`get_int`), filled when the block ends. Costs nothing outside such a block."""
        used: set[str] = set()
        values, log = self.values, _ReadLog(self.values)
        self.values = log
        try:
            yield used
        finally:
            self.values = values
            values.update(log)  # a set() inside the block lands in the real dict
            used |= log.read

    def gain_check(self):
        """The gain check of the current gains (cached: it runs a numerical search)."""
        key = tuple(self.gains().values())
        if self._gain_check_key != key:
            self._gain_check_key, self._gain_check = key, check_gains(mass=self.mass, **self.gains())
        return self._gain_check

    # ----------------------------------------------------------- persistence
    def _load(self) -> None:
        try:
            data = json.loads(cast(Path, self.path).read_text())  # loaded only with a path
            if not isinstance(data, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError) as exc:
            self.load_warnings.append(f"{self.path}: unreadable ({exc}); using defaults")
            return
        for name, value in data.items():
            try:
                if name in GAIN_PARAMS:  # checked below as a set
                    d = self.definition(name)
                    v = float(value)
                    if not (math.isfinite(v) and d.minimum <= v <= d.maximum):
                        raise ParamError(f"{name}: {value!r} out of range")
                    self.values[name] = v
                else:
                    self.values[name] = self.validate(name, value)
                self.user[name] = self.values[name]
            except (ParamError, TypeError, ValueError) as exc:
                self.load_warnings.append(f"{self.path}: ignored {name}: {exc}")
        if not self.gain_check().ok:
            self.load_warnings.append(f"{self.path}: stored gains fail the gain check; using the defaults")
            for name in GAIN_PARAMS:
                self.values[name] = float(self.definition(name).default)
                self.user.pop(name, None)

    def save(self) -> None:
        if self.path is None:
            return
        changed = {name: v for name, v in self.user.items() if v != float(self.definition(name).default)}
        write_json_atomic(self.path, changed)
