"""``trisitl plot LOG --out DIR``: paper-style figures and a summary of one flight log.

Reads a MAVLink .tlog (what ``trisitl run`` writes, or any PX4 telemetry log)
with :class:`gcs_scripts.tlog.Tlog` (pymavlink), or a ULog flight log (.ulg,
the autopilot's own, read by ``trisitl_foundation.ulog``: the topics below in
brackets), and draws, on the vehicle's
clock (``time_boot_ms`` / ``time_usec`` of the messages, simulated seconds
in SITL; not the tlog's wall-clock stamps):

=====================  =========================================================
``position.png``       north, east, height: ground truth (HIL_STATE_QUATERNION,
                       converted to local NED about its first sample with
                       ``trisitl_foundation.geodesy``; LOCAL_POSITION_NED without it
                       [vehicle_local_position]) and the controller's reference
                       (POSITION_TARGET_LOCAL_NED [vehicle_local_position_setpoint],
                       dashed), flight modes shaded [vehicle_status]
``track.png``          the same seen from above (north-east plane)
``position_error.png`` position minus reference, per axis and the norm
``attitude.png``       roll, pitch, yaw (ATTITUDE [vehicle_attitude]); reference
                       yaw dashed
``tail.png``           tail servo angle (NAMED_VALUE_FLOAT TAIL
                       [tri_controller_status.servo_angle], else
                       SERVO_OUTPUT_RAW channel 4 as PWM [actuator_outputs])
``rotors.png``         rotor speeds (DEBUG_VECT RPM [tri_controller_status.
                       rotor_speeds], else SERVO_OUTPUT_RAW 1-3)
``attitude_error.png`` ||e_R|| (DEBUG_VECT E_R [tri_controller_status.e_r])
``integrator.png``     chi, the position integrator (DEBUG_VECT CHI [.chi])
``resolver.png``       resolver iterations (NR_ITER), residual (RESID) and
                       saturation flags (SAT) [.iterations, .residual, .saturated]
=====================  =========================================================

A figure whose data is not in the log is skipped (listed in the summary).
``summary.json`` holds the duration, the maximum height, the position error
against the reference and other numbers. Exit 0 when at least one figure or
number came out, 2 when the file is missing, unreadable or holds no MAVLink
(nor ULog). A .ulg holds the vehicle's estimate, not the plant's truth: its
position figures are the estimate against the reference.

Ground truth is put in local NED about its first sample, the reference is
in the vehicle's local frame: the summary gives their offset at the first
LOCAL_POSITION_NED (zero for trisitl, whose origin is where the vehicle
starts), and past 0.1 m the truth is shifted into the vehicle's frame.
Flight-mode bands come from HEARTBEAT (1 Hz), each change placed at the
ground station's request that caused it when the log holds one.
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import matplotlib  # noqa: E402
import matplotlib.ticker  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from trisitl_foundation import px4_modes, ulog  # noqa: E402

TYPES = [
    "HEARTBEAT",
    "HIL_STATE_QUATERNION",
    "LOCAL_POSITION_NED",
    "POSITION_TARGET_LOCAL_NED",
    "ATTITUDE",
    "NAMED_VALUE_FLOAT",
    "DEBUG_VECT",
    "SERVO_OUTPUT_RAW",
    "STATUSTEXT",
    "EXTENDED_SYS_STATE",
    "COMMAND_LONG",
    "COMMAND_INT",
    "SET_MODE",
]
MAV_AUTOPILOT_INVALID = 8
# commands that change the flight mode (MAV_CMD): NAV_LOITER_UNLIM, RTL, LAND, TAKEOFF, DO_SET_MODE, MISSION_START
MODE_COMMANDS = {17, 20, 21, 22, 176, 300}
ARM_COMMAND = 400
SHORT_MODE_NAMES = {"AUTO_LOITER": "HOLD"}  # the label of a mode: QGroundControl's, else PX4's without AUTO_
MODE_COLORS = {
    "TAKEOFF": "#d9f0d3",
    "HOLD": "#e8e8e8",
    "OFFBOARD": "#dbe9f6",
    "LAND": "#fde0c5",
    "RTL": "#f6d5e5",
    "MISSION": "#fff3b0",
    "POSCTL": "#eadcf5",
}
AXIS_COLORS = ("tab:blue", "tab:orange", "tab:green")
STYLE = {
    "font.family": "serif",
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linestyle": ":",
    "lines.linewidth": 1.2,
    "savefig.dpi": 150,
    "figure.dpi": 100,
    "axes.spines.top": False,
    "axes.spines.right": False,
}
REF_MATCH_S = 0.1  # a reference sample farther than this from a position sample is no reference for it


class LogError(Exception):
    pass


def add_arguments(p) -> None:
    p.add_argument("log", metavar="LOG", help="flight log (.tlog or .ulg)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the PNGs and summary.json")


# ====================================================================== reading
class Series:
    """Samples of one quantity: time (s, vehicle clock) and rows of values."""

    def __init__(self):
        self.t: list[float] = []
        self.v: list[tuple] = []

    def add(self, t: float, *values: float) -> None:
        self.t.append(t)
        self.v.append(values)

    def __len__(self) -> int:
        return len(self.t)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Sorted by time, duplicates (the same message logged twice) removed."""
        t = np.asarray(self.t, dtype=float)
        v = np.asarray(self.v, dtype=float).reshape(len(self.t), -1)
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
        if len(t) > 1:
            keep = np.concatenate(([True], np.diff(t) > 0))
            t, v = t[keep], v[keep]
        return t, v


def _unwrap_us(raw: int, state: dict, key: str) -> float:
    """uint32 microsecond stamps (SERVO_OUTPUT_RAW) wrap every 71.6 min: unwrap."""
    last, offset = state.get(key, (None, 0))
    if last is not None and raw + offset < last - 2**31:
        offset += 2**32
    state[key] = (raw + offset, offset)
    return (raw + offset) * 1e-6


def read_log(path: Path) -> dict:
    from gcs_scripts.tlog import Tlog

    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if not path.is_file():
        raise LogError(f"{path}: not a file")
    try:
        with path.open("rb") as fh:
            if not fh.read(1):
                raise LogError(f"{path}: empty file")
    except OSError as exc:
        raise LogError(f"{path}: cannot read: {exc.strerror}") from None
    with path.open("rb") as fh:
        if fh.read(len(ulog.MAGIC)) == ulog.MAGIC:
            return read_ulog(path)
    try:
        log = Tlog(path, TYPES)
    except Exception as exc:  # noqa: BLE001 - pymavlink raises many kinds
        raise LogError(f"{path}: not readable as a MAVLink log: {exc}") from None
    msgs = list(log)
    data = _collect(path, msgs, log.error)
    data["unparsed_records"] = log.unparsed
    return data


def _collect(path: Path, msgs: list, read_error: str | None = None) -> dict:
    vehicle = None
    for m in msgs:
        if m.get_type() == "HEARTBEAT" and m.autopilot != MAV_AUTOPILOT_INVALID:
            vehicle = m.get_srcSystem()
            break
    d = {
        name: Series()
        for name in ("truth_geo", "truth_att", "lpos", "ref", "att", "servo", "modes", "landed", "requests")
    }
    named: dict[str, Series] = {}
    vect: dict[str, Series] = {}
    texts: list[tuple[float, str]] = []
    wrap: dict = {}
    now = None  # newest vehicle time seen: stamps the messages that carry none
    counted = 0
    for m in msgs:
        t = m.get_type()
        if vehicle is not None and m.get_srcSystem() != vehicle:
            # a ground station's messages in the same log: only its mode and arm requests matter, to place
            # the mode changes (HEARTBEAT comes once a second) at the request that caused them
            if now is not None and t in ("COMMAND_LONG", "COMMAND_INT"):
                if m.command in MODE_COMMANDS:
                    d["requests"].add(now, 0)
                elif m.command == ARM_COMMAND:
                    d["requests"].add(now, 1)
            elif now is not None and t == "SET_MODE":
                d["requests"].add(now, 0)
            continue
        counted += 1
        if t == "HIL_STATE_QUATERNION":
            now = m.time_usec * 1e-6
            d["truth_geo"].add(now, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3)
            d["truth_att"].add(now, *m.attitude_quaternion)
        elif t == "LOCAL_POSITION_NED":
            now = m.time_boot_ms * 1e-3
            d["lpos"].add(now, m.x, m.y, m.z)
        elif t == "POSITION_TARGET_LOCAL_NED":
            now = m.time_boot_ms * 1e-3
            d["ref"].add(now, m.x, m.y, m.z, m.yaw)
        elif t == "ATTITUDE":
            now = m.time_boot_ms * 1e-3
            d["att"].add(now, m.roll, m.pitch, m.yaw)
        elif t == "NAMED_VALUE_FLOAT":
            now = m.time_boot_ms * 1e-3
            named.setdefault(_name(m.name), Series()).add(now, m.value)
        elif t == "DEBUG_VECT":
            now = m.time_usec * 1e-6
            vect.setdefault(_name(m.name), Series()).add(now, m.x, m.y, m.z)
        elif t == "SERVO_OUTPUT_RAW":
            now = _unwrap_us(m.time_usec, wrap, "servo")
            d["servo"].add(now, m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw)
        elif t == "HEARTBEAT" and now is not None and m.autopilot != MAV_AUTOPILOT_INVALID:
            main, sub = px4_modes.decode(m.custom_mode)
            armed = bool(m.base_mode & 128)
            d["modes"].add(now, main, sub, armed)
        elif t == "EXTENDED_SYS_STATE" and now is not None:
            d["landed"].add(now, m.landed_state)
        elif t == "STATUSTEXT":
            texts.append((now if now is not None else 0.0, _name(m.text)))
    if counted == 0:
        raise LogError(f"{path}: no MAVLink messages of a vehicle found" + (f" ({read_error})" if read_error else ""))
    return {
        "path": str(path),
        "vehicle": vehicle,
        "series": d,
        "named": named,
        "vect": vect,
        "texts": texts,
        "read_error": read_error,
    }


# PX4's vehicle_status.nav_state (msg/VehicleStatus.msg NAVIGATION_STATE_*) -> the HEARTBEAT mode's name
NAV_STATE_MODES = {
    0: "MANUAL",
    1: "ALTCTL",
    2: "POSCTL",
    3: "AUTO_MISSION",
    4: "AUTO_LOITER",
    5: "AUTO_RTL",
    10: "ACRO",
    14: "OFFBOARD",
    15: "STABILIZED",
    17: "AUTO_TAKEOFF",
    18: "AUTO_LAND",
    19: "AUTO_FOLLOW_TARGET",
    20: "AUTO_PRECLAND",
    21: "POSCTL_ORBIT",
}
ULOG_SOURCES = {
    "ATTITUDE": "vehicle_attitude",
    "LOCAL_POSITION_NED": "vehicle_local_position",
    "POSITION_TARGET_LOCAL_NED": "vehicle_local_position_setpoint",
    "NAMED_VALUE_FLOAT TAIL": "tri_controller_status servo_angle",
    "SERVO_OUTPUT_RAW channel 4": "actuator_outputs output[3]",
    "SERVO_OUTPUT_RAW channels 1-3": "actuator_outputs output[0..2]",
    "DEBUG_VECT RPM": "tri_controller_status rotor_speeds",
    "DEBUG_VECT E_R": "tri_controller_status e_r",
    "DEBUG_VECT CHI": "tri_controller_status chi",
    "NAMED_VALUE_FLOAT NR_ITER, RESID, SAT": "tri_controller_status iterations, residual, saturated",
}


def read_ulog(path: Path) -> dict:
    """A ULog flight log into the series the figures draw (the topics in the module's table)."""
    try:
        u = ulog.read(path.read_bytes())
    except (ValueError, KeyError, UnicodeDecodeError) as exc:  # struct.error is a ValueError
        raise LogError(f"{path}: not readable as a ULog file: {exc}") from None
    d = {
        name: Series()
        for name in ("truth_geo", "truth_att", "lpos", "ref", "att", "servo", "modes", "landed", "requests")
    }
    named: dict[str, Series] = {}
    vect: dict[str, Series] = {}

    def rows(topic, *cols):
        t = u.data.get(topic, {})
        if not t.get("timestamp") or any(c not in t for c in cols):
            return []
        return zip(t["timestamp"], *(t[c] for c in cols))

    for ts, *p in rows("vehicle_local_position", "x", "y", "z"):
        d["lpos"].add(ts * 1e-6, *p)
    for ts, *p in rows("vehicle_local_position_setpoint", "x", "y", "z", "yaw"):
        d["ref"].add(ts * 1e-6, *p)
    for ts, *q in rows("vehicle_attitude", "q[0]", "q[1]", "q[2]", "q[3]"):
        d["att"].add(ts * 1e-6, *_euler(*q))
    for ts, *o in rows("actuator_outputs", "output[0]", "output[1]", "output[2]", "output[3]"):
        d["servo"].add(ts * 1e-6, *o)
    for ts, nav, arming in rows("vehicle_status", "nav_state", "arming_state"):
        main, sub = px4_modes.MODES.get(NAV_STATE_MODES.get(nav, ""), (0, nav))
        d["modes"].add(ts * 1e-6, main, sub, arming == 2)
    for ts, landed in rows("vehicle_land_detected", "landed"):
        d["landed"].add(ts * 1e-6, 1 if landed else 2)  # EXTENDED_SYS_STATE's on ground / in air
    for ts, command in rows("vehicle_command", "command"):
        if command in MODE_COMMANDS:
            d["requests"].add(ts * 1e-6, 0)
        elif command == ARM_COMMAND:
            d["requests"].add(ts * 1e-6, 1)
    cols = (
        "e_r[0]",
        "e_r[1]",
        "e_r[2]",
        "chi[0]",
        "chi[1]",
        "chi[2]",
        "rotor_speeds[0]",
        "rotor_speeds[1]",
        "rotor_speeds[2]",
        "servo_angle",
        "f",
        "iterations",
        "residual",
        "saturated",
    )
    for ts, *v in rows("tri_controller_status", *cols):
        t = ts * 1e-6
        vect.setdefault("E_R", Series()).add(t, *v[0:3])
        vect.setdefault("CHI", Series()).add(t, *v[3:6])
        vect.setdefault("RPM", Series()).add(t, *v[6:9])
        for key, x in zip(("TAIL", "THRUST", "NR_ITER", "RESID", "SAT"), v[9:]):
            named.setdefault(key, Series()).add(t, x)
    texts = [(ts * 1e-6, text) for ts, _level, text in u.messages]
    if not any(len(s) for s in d.values()) and not named:
        raise LogError(f"{path}: a ULog file without any topic trisitl plot draws")
    sysid = u.info.get("sys_uuid", "")
    vehicle = int(sysid.rsplit("-", 1)[1]) if sysid.startswith("trisitl-") and sysid[8:].isdigit() else None
    return {
        "path": str(path),
        "vehicle": vehicle,
        "series": d,
        "named": named,
        "vect": vect,
        "texts": texts,
        "read_error": None,
        "unparsed_records": 0,
        "sources": ULOG_SOURCES,
        "dropouts_ms": list(u.dropouts),
    }


def _euler(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Roll, pitch, yaw (ZYX, rad) of a unit quaternion, as ATTITUDE carries them."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def _src(data: dict, name: str) -> str:
    """The name of a source in the log read: a MAVLink message's, or the ULog topic that stands for it."""
    return data.get("sources", {}).get(name, name)


def _name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


# ===================================================================== analysis
def mode_intervals(data: dict) -> list[tuple[float, float, str, bool]]:
    """(from, to, mode, armed) from the HEARTBEATs. A change is placed at the ground station's request that
    caused it (COMMAND_LONG/INT, SET_MODE) when one came since the previous HEARTBEAT, else at the HEARTBEAT
    (up to a heartbeat period late: failsafes)."""
    s = data["series"]["modes"]
    if not len(s):
        return []
    req = data["series"]["requests"]
    t, v = s.t, s.v
    end = max(_last_time(data), t[-1])
    out = []

    def name(state):
        return mode_label(int(state[0]), int(state[1]))

    start, cur, prev_t = t[0], v[0], t[0]
    for ti, vi in zip(t[1:], v[1:]):
        if vi != cur:
            kind = 0 if vi[:2] != cur[:2] else 1  # a mode change, else an arm/disarm
            asked = [tr for tr, (k,) in zip(req.t, req.v) if prev_t <= tr <= ti and k == kind]
            at = max(start, asked[-1]) if asked else ti
            out.append((start, at, name(cur), bool(cur[2])))
            start, cur = at, vi
        prev_t = ti
    out.append((start, end, name(cur), bool(cur[2])))
    return out


def mode_label(main: int, sub: int) -> str:
    """The band label of PX4 mode (main, sub): HOLD, TAKEOFF, MISSION, OFFBOARD, POSCTL, ..."""
    if (main, sub) not in px4_modes.MODES.values():
        return f"{main}/{sub}"
    full = px4_modes.name(px4_modes.encode(main, sub))
    return SHORT_MODE_NAMES.get(full, full.removeprefix("AUTO_"))


def _last_time(data: dict) -> float:
    ts = [max(s.t) for s in data["series"].values() if len(s)]
    ts += [max(s.t) for s in data["named"].values() if len(s)] + [max(s.t) for s in data["vect"].values() if len(s)]
    return max(ts) if ts else 0.0


def _first_time(data: dict) -> float:
    ts = [min(s.t) for s in data["series"].values() if len(s)]
    ts += [min(s.t) for s in data["named"].values() if len(s)] + [min(s.t) for s in data["vect"].values() if len(s)]
    return min(ts) if ts else 0.0


FRAME_SHIFT_M = 0.1  # ground truth further than this from the estimate at the start: another origin


def position(data: dict) -> tuple[np.ndarray, np.ndarray, str, list | None] | None:
    """(t, NED positions, source, offset): ground truth when logged, else the vehicle's LOCAL_POSITION_NED.

    Ground truth is put in local NED about its first sample; the reference is in the vehicle's local frame.
    Where both ground truth and LOCAL_POSITION_NED are logged, their difference at the first estimate is
    the offset between the two origins (zero for trisitl, whose origin is where the vehicle starts): past
    FRAME_SHIFT_M the truth is shifted into the vehicle's frame so that errors against the reference mean
    something."""
    geo = data["series"]["truth_geo"]
    lpos = data["series"]["lpos"]
    if len(geo):
        from trisitl_foundation.geodesy import geodetic_to_ned

        t, v = geo.arrays()
        home = tuple(float(c) for c in v[0])
        ned = np.array([geodetic_to_ned(home, *row) for row in v])  # type: ignore[arg-type]  # home: v[0]'s (lat, lon, alt)
        source = "ground truth (HIL_STATE_QUATERNION)"
        offset = None
        if len(lpos):
            tl, vl = lpos.arrays()
            i = int(np.clip(np.searchsorted(t, tl[0]), 0, len(t) - 1))
            offset = vl[0] - ned[i]
            if np.linalg.norm(offset) > FRAME_SHIFT_M:
                ned = ned + offset
                source += ", shifted to the vehicle's local origin"
        return t, ned, source, None if offset is None else [round(float(c), 4) for c in offset]
    if len(lpos):
        t, v = lpos.arrays()
        return t, v, f"estimate ({_src(data, 'LOCAL_POSITION_NED')})", None
    return None


def matched_reference(t: np.ndarray, data: dict) -> np.ndarray | None:
    """The reference at each time of ``t`` (linear between samples), NaN where none was logged nearby
    (disarmed: the controller has no reference then)."""
    ref = data["series"]["ref"]
    if not len(ref):
        return None
    tr, vr = ref.arrays()
    out = np.empty((len(t), 3))
    for i in range(3):
        out[:, i] = np.interp(t, tr, vr[:, i])
    hi = np.clip(np.searchsorted(tr, t), 0, len(tr) - 1)
    lo = np.clip(hi - 1, 0, len(tr) - 1)
    nearest = np.minimum(np.abs(t - tr[lo]), np.abs(t - tr[hi]))
    bracketed = (tr[lo] <= t) & (t <= tr[hi]) & (tr[hi] - tr[lo] <= 2 * REF_MATCH_S)
    out[~(bracketed | (nearest <= REF_MATCH_S))] = np.nan
    return out


# ====================================================================== figures
class View(list):
    """The flight-mode intervals, plus the time span every figure shows."""

    def __init__(self, modes, xlim=None):
        super().__init__(modes)
        self.xlim = xlim


def _shade_modes(ax, modes) -> None:
    """Armed flight modes as background bands (explained once by ``_mode_legend``); the view's time span."""
    for t0, t1, name, armed in modes:
        if armed:
            ax.axvspan(t0, t1, color=MODE_COLORS.get(name, "#f0f0f0"), alpha=0.6, lw=0, zorder=0)
    xlim = getattr(modes, "xlim", None)
    if xlim is not None and xlim[1] > xlim[0]:
        ax.set_xlim(*xlim)


def flight_span(modes, t0: float, t1: float, margin: float = 2.0) -> tuple[float, float]:
    """From a little before the first arming to a little after the last disarm; the whole log if never armed."""
    armed = [(a, b) for a, b, _, on in modes if on]
    if not armed:
        return t0, t1
    return max(t0, armed[0][0] - margin), min(t1, armed[-1][1] + margin)


def _finish(fig, path: Path, written: list) -> None:
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    written.append(path.name)


def _mode_legend(fig, ax, modes) -> None:
    """The mode shading explained once, under the title."""
    handles = []
    seen = []
    for _, _, name, armed in modes:
        if armed and name not in seen:
            seen.append(name)
    import matplotlib.patches as mpatches

    for name in seen:
        handles.append(mpatches.Patch(color=MODE_COLORS.get(name, "#f0f0f0"), label=name))
    if handles:
        data_legend = ax.get_legend()  # ax.legend() replaces it: keep it as an extra artist
        ax.legend(
            handles=handles,
            loc="lower center",
            bbox_to_anchor=(0.5, 1.0),
            ncol=len(handles),
            frameon=False,
            fontsize=7,
            title=None,
            borderaxespad=0.2,
        )
        if data_legend is not None:
            ax.add_artist(data_legend)


def fig_position(out, t, p, ref_t, ref_v, modes, source, written) -> None:
    fig, axs = plt.subplots(3, 1, figsize=(7.0, 6.4), sharex=True)
    labels = ("north $x$ [m]", "east $y$ [m]", "height $-z$ [m]")
    sign = (1, 1, -1)
    for i, ax in enumerate(axs):
        _shade_modes(ax, modes)
        ax.plot(t, sign[i] * p[:, i], color=AXIS_COLORS[i], label="vehicle")
        if ref_t is not None:
            ax.plot(ref_t, sign[i] * ref_v[:, i], color="k", ls="--", lw=1.0, label="reference")
        ax.set_ylabel(labels[i])
        ax.legend(loc="best")
    _mode_legend(fig, axs[0], modes)
    axs[-1].set_xlabel("time [s]")
    fig.suptitle(f"Position, local NED: {source} vs controller reference")
    _finish(fig, out / "position.png", written)


def fig_track(out, p, ref_v, written) -> None:
    fig, ax = plt.subplots(figsize=(5.6, 5.2))
    ax.plot(p[:, 1], p[:, 0], color="tab:blue", label="vehicle")
    if ref_v is not None:
        ax.plot(ref_v[:, 1], ref_v[:, 0], color="k", ls="--", lw=1.0, label="reference")
    ax.plot(p[0, 1], p[0, 0], "o", color="tab:green", label="start")
    ax.plot(p[-1, 1], p[-1, 0], "s", color="tab:red", label="end")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set(xlabel="east $y$ [m]", ylabel="north $x$ [m]", title="Ground track, seen from above (north up)")
    ax.legend(loc="best")
    _finish(fig, out / "track.png", written)


def fig_error(out, t, err, modes, written) -> None:
    fig, axs = plt.subplots(2, 1, figsize=(7.0, 5.0), sharex=True)
    _shade_modes(axs[0], modes)
    for i, name in enumerate(("north", "east", "down")):
        axs[0].plot(t, err[:, i] * 100.0, color=AXIS_COLORS[i], label=f"$e_{{{name}}}$")
    axs[0].axhline(0.0, color="k", ls="--", lw=0.8)
    axs[0].set_ylabel("$x - x_d$ [cm]")
    axs[0].legend(loc="best", ncol=3)
    _mode_legend(fig, axs[0], modes)
    _shade_modes(axs[1], modes)
    axs[1].plot(t, np.linalg.norm(err, axis=1) * 100.0, color="tab:purple", label="$\\|x - x_d\\|$")
    axs[1].set_ylabel("$\\|x - x_d\\|$ [cm]")
    axs[1].set_xlabel("time [s]")
    axs[1].set_ylim(bottom=0.0)
    axs[1].legend(loc="best")
    fig.suptitle("Position error against the controller reference")
    _finish(fig, out / "position_error.png", written)


def fig_attitude(out, data, modes, written) -> bool:
    att = data["series"]["att"]
    if not len(att):
        return False
    t, v = att.arrays()
    ref = data["series"]["ref"]
    fig, axs = plt.subplots(3, 1, figsize=(7.0, 6.0), sharex=True)
    for i, name in enumerate(("roll $\\phi$", "pitch $\\theta$", "yaw $\\psi$")):
        _shade_modes(axs[i], modes)
        axs[i].plot(*_break_wraps(t, np.degrees(v[:, i])), color=AXIS_COLORS[i], label=name.split()[0])
        axs[i].set_ylabel(f"{name} [deg]")
    if len(ref):
        tr, vr = ref.arrays()
        axs[2].plot(*_break_wraps(tr, np.degrees(vr[:, 3])), color="k", ls="--", lw=1.0, label="reference")
    axs[2].set_ylim(-185.0, 185.0)
    axs[2].set_yticks([-180, -90, 0, 90, 180])
    for ax in axs:
        ax.legend(loc="best")
    _mode_legend(fig, axs[0], modes)
    axs[-1].set_xlabel("time [s]")
    fig.suptitle(f"Euler angles ({_src(data, 'ATTITUDE')}, ZYX)")
    _finish(fig, out / "attitude.png", written)
    return True


def _break_wraps(t: np.ndarray, deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angles in (-180, 180]: a gap (NaN) where they wrap, instead of a vertical line across the plot."""
    if len(deg) < 2:
        return t, deg
    jumps = np.nonzero(np.abs(np.diff(deg)) > 180.0)[0] + 1
    return np.insert(t.astype(float), jumps, np.nan), np.insert(deg.astype(float), jumps, np.nan)


def fig_tail(out, data, modes, written) -> str | None:
    tail = data["named"].get("TAIL")
    fig, ax = plt.subplots(figsize=(7.0, 3.2))
    _shade_modes(ax, modes)
    if tail is not None and len(tail):
        t, v = tail.arrays()
        ax.plot(t, np.degrees(v[:, 0]), color="tab:red", label="tail angle $\\alpha$ (commanded)")
        ax.set_ylabel("$\\alpha$ [deg]")
        source = _src(data, "NAMED_VALUE_FLOAT TAIL")
    elif len(data["series"]["servo"]):
        t, v = data["series"]["servo"].arrays()
        ax.plot(t, v[:, 3], color="tab:red", label="servo output, channel 4")
        ax.set_ylabel("PWM [$\\mu$s]")
        source = _src(data, "SERVO_OUTPUT_RAW channel 4")
    else:
        plt.close(fig)
        return None
    ax.set_xlabel("time [s]")
    fig.suptitle(f"Tail servo angle ({source})")
    ax.legend(loc="best")
    _mode_legend(fig, ax, modes)
    _finish(fig, out / "tail.png", written)
    return source


def fig_rotors(out, data, modes, written) -> str | None:
    rpm = data["vect"].get("RPM")
    fig, ax = plt.subplots(figsize=(7.0, 3.6))
    _shade_modes(ax, modes)
    if rpm is not None and len(rpm):
        t, v = rpm.arrays()
        for i in range(3):
            ax.plot(t, v[:, i], color=AXIS_COLORS[i], label=f"rotor {i + 1}")
        ax.set_ylabel("rotor speed $\\omega$ [rpm]")
        source = _src(data, "DEBUG_VECT RPM")
    elif len(data["series"]["servo"]):
        t, v = data["series"]["servo"].arrays()
        for i in range(3):
            ax.plot(t, v[:, i], color=AXIS_COLORS[i], label=f"motor {i + 1}")
        ax.set_ylabel("PWM [$\\mu$s]")
        source = _src(data, "SERVO_OUTPUT_RAW channels 1-3")
    else:
        plt.close(fig)
        return None
    ax.set_xlabel("time [s]")
    fig.suptitle(f"Rotor speeds, commanded ({source})")
    ax.legend(loc="best", ncol=3)
    _mode_legend(fig, ax, modes)
    _finish(fig, out / "rotors.png", written)
    return source


def fig_attitude_error(out, data, modes, written) -> bool:
    e = data["vect"].get("E_R")
    if e is None or not len(e):
        return False
    t, v = e.arrays()
    fig, ax = plt.subplots(figsize=(7.0, 3.2))
    _shade_modes(ax, modes)
    ax.plot(t, np.linalg.norm(v, axis=1), color="tab:purple", label="$\\|e_R\\|$")
    ax.set(xlabel="time [s]", ylabel="$\\|e_R\\|$ [-]")
    fig.suptitle("Attitude error $\\|e_R\\|$, eq. (11)")
    ax.set_ylim(bottom=0.0)
    ax.legend(loc="best")
    _mode_legend(fig, ax, modes)
    _finish(fig, out / "attitude_error.png", written)
    return True


def fig_integrator(out, data, modes, written) -> bool:
    c = data["vect"].get("CHI")
    if c is None or not len(c):
        return False
    t, v = c.arrays()
    fig, ax = plt.subplots(figsize=(7.0, 3.4))
    _shade_modes(ax, modes)
    for i, name in enumerate(("north", "east", "down")):
        ax.plot(t, v[:, i], color=AXIS_COLORS[i], label=f"$\\chi_{{{name}}}$")
    ax.plot(t, np.linalg.norm(v, axis=1), color="k", ls=":", lw=1.0, label="$\\|\\chi\\|$")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set(xlabel="time [s]", ylabel="$\\chi$ [m s]")
    fig.suptitle(f"Position integrator $\\chi$ ({_src(data, 'DEBUG_VECT CHI')})")
    ax.legend(loc="best", ncol=4)
    _mode_legend(fig, ax, modes)
    _finish(fig, out / "integrator.png", written)
    return True


def fig_resolver(out, data, modes, written) -> bool:
    it, res, sat = (data["named"].get(k) for k in ("NR_ITER", "RESID", "SAT"))
    panels = [(k, s) for k, s in (("NR_ITER", it), ("RESID", res), ("SAT", sat)) if s is not None and len(s)]
    if not panels:
        return False
    fig, axs = plt.subplots(len(panels), 1, figsize=(7.0, 2.2 * len(panels) + 0.6), sharex=True, squeeze=False)
    axs = axs[:, 0]
    for ax, (key, s) in zip(axs, panels):
        _shade_modes(ax, modes)
        t, v = s.arrays()
        if key == "NR_ITER":
            ax.step(t, v[:, 0], where="post", color="tab:blue", label="iterations")
            ax.set_ylabel("iterations [-]")
            ax.set_ylim(-0.5, max(1.0, float(v[:, 0].max())) + 0.5)
            ax.yaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
            if not v[:, 0].any():
                _note(ax, "0 iterations throughout: closed-form resolver (TRI_RESOLVER=0)")
        elif key == "RESID":
            r = v[:, 0]
            pos = r > 0
            if pos.any():
                ax.semilogy(t[pos], r[pos], color="tab:orange", lw=0.6, label="residual")
            else:
                ax.plot(t, r, color="tab:orange", label="residual")
            ax.set_ylabel("residual [-]")
        else:
            flags = v[:, 0].astype(int)
            for bit, name in enumerate(("rotor 1", "rotor 2", "rotor 3", "tail")):
                on = (flags >> bit) & 1
                ax.step(t, on * 0.8 + bit, where="post", color=f"C{bit}", label=name)
            ax.set_yticks(range(4), ["rotor 1", "rotor 2", "rotor 3", "tail"])
            ax.set_ylim(-0.2, 4.0)
            ax.set_ylabel("at its limit")
            if not flags.any():
                _note(ax, "no actuator reached its limit")
            continue
        ax.legend(loc="best")
    axs[-1].set_xlabel("time [s]")
    _mode_legend(fig, axs[0], modes)
    fig.suptitle(f"Command signal resolver ({_src(data, 'NAMED_VALUE_FLOAT NR_ITER, RESID, SAT')})")
    _finish(fig, out / "resolver.png", written)
    return True


def _note(ax, text: str) -> None:
    ax.text(
        0.01,
        0.95,
        text,
        transform=ax.transAxes,
        ha="left",
        va="top",
        fontsize=8,
        style="italic",
        bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "0.8"},
    )


# ====================================================================== summary
def _max(a) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else None


def _rms(a) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a * a))) if a.size else None


def _r(x, nd=4):
    return None if x is None else round(float(x), nd)


def make_figures(data: dict, out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    written: list[str] = []
    skipped: dict[str, str] = {}
    t0, t1 = _first_time(data), _last_time(data)
    intervals = mode_intervals(data)
    span = flight_span(intervals, t0, t1)
    modes = View(intervals, span)
    summary = {
        "log": data["path"],
        "vehicle_system_id": data["vehicle"],
        "time_start_s": _r(t0, 3),
        "time_end_s": _r(t1, 3),
        "duration_s": _r(t1 - t0, 3),
        "modes": [{"mode": name, "from_s": _r(a, 3), "to_s": _r(b, 3), "armed": armed} for a, b, name, armed in modes],
    }
    armed_s = sum(b - a for a, b, _, armed in modes if armed)
    summary["armed_s"] = _r(armed_s, 3)
    summary["figure_time_span_s"] = [_r(span[0], 3), _r(span[1], 3)]
    pos = position(data)
    ref = data["series"]["ref"]
    ref_t, ref_v = ref.arrays() if len(ref) else (None, None)
    with plt.rc_context(STYLE):  # type: ignore[arg-type]  # STYLE's keys are rcParams names
        if pos is not None:
            t, p, source, offset = pos
            summary["position_source"] = source
            if offset is not None:
                summary["estimate_minus_truth_at_start_m"] = offset
            summary["max_altitude_m"] = _r(_max(-p[:, 2]))
            summary["max_horizontal_distance_m"] = _r(_max(np.hypot(p[:, 0], p[:, 1])))
            summary["final_position_ned_m"] = [_r(c) for c in p[-1]]
            fig_position(out, t, p, ref_t, ref_v[:, :3] if ref_v is not None else None, modes, source, written)
            fig_track(out, p, ref_v[:, :3] if ref_v is not None else None, written)
            ref_at = matched_reference(t, data)
            if ref_at is not None and np.isfinite(ref_at).any():
                err = p - ref_at
                norm = np.linalg.norm(err, axis=1)
                summary["max_position_error_m"] = _r(_max(norm))
                summary["rms_position_error_m"] = _r(_rms(norm))
                summary["max_position_error_axis_m"] = [_r(_max(np.abs(err[:, i]))) for i in range(3)]
                by_mode = {}
                for name in dict.fromkeys(n for _, _, n, on in modes if on):
                    mask = np.zeros(len(t), dtype=bool)
                    for a, b, n, on in modes:
                        if on and n == name:
                            mask |= (t >= a) & (t < b)
                    if np.isfinite(norm[mask]).any():
                        by_mode[name] = {"max_m": _r(_max(norm[mask])), "rms_m": _r(_rms(norm[mask]))}
                summary["position_error_by_mode"] = by_mode
                airborne = _airborne_mask(t, data)
                if airborne is not None and np.isfinite(norm[airborne]).any():
                    summary["max_position_error_in_air_m"] = _r(_max(norm[airborne]))
                    summary["rms_position_error_in_air_m"] = _r(_rms(norm[airborne]))
                fig_error(out, t, err, modes, written)
            else:
                skipped["position_error.png"] = "no POSITION_TARGET_LOCAL_NED"
        else:
            for name in ("position.png", "track.png", "position_error.png"):
                skipped[name] = "no HIL_STATE_QUATERNION or LOCAL_POSITION_NED"
        if fig_attitude(out, data, modes, written):
            _, a = data["series"]["att"].arrays()
            summary["max_tilt_deg"] = _r(_max(np.degrees(np.hypot(a[:, 0], a[:, 1]))), 3)
        else:
            skipped["attitude.png"] = "no ATTITUDE"
        src = fig_tail(out, data, modes, written)
        if src is None:
            skipped["tail.png"] = "no NAMED_VALUE_FLOAT TAIL or SERVO_OUTPUT_RAW"
        elif "TAIL" in data["named"]:
            _, v = data["named"]["TAIL"].arrays()
            summary["tail_angle_deg_range"] = [_r(np.degrees(v.min()), 3), _r(np.degrees(v.max()), 3)]
        src = fig_rotors(out, data, modes, written)
        if src is None:
            skipped["rotors.png"] = "no DEBUG_VECT RPM or SERVO_OUTPUT_RAW"
        elif "RPM" in data["vect"]:
            _, v = data["vect"]["RPM"].arrays()
            summary["rotor_speed_rpm_range"] = [_r(v.min(), 1), _r(v.max(), 1)]
        if fig_attitude_error(out, data, modes, written):
            _, v = data["vect"]["E_R"].arrays()
            summary["max_attitude_error_norm"] = _r(_max(np.linalg.norm(v, axis=1)), 5)
        else:
            skipped["attitude_error.png"] = "no DEBUG_VECT E_R"
        if fig_integrator(out, data, modes, written):
            _, v = data["vect"]["CHI"].arrays()
            summary["max_integrator_norm_m_s"] = _r(_max(np.linalg.norm(v, axis=1)), 5)
        else:
            skipped["integrator.png"] = "no DEBUG_VECT CHI"
        if fig_resolver(out, data, modes, written):
            if "NR_ITER" in data["named"]:
                _, v = data["named"]["NR_ITER"].arrays()
                summary["resolver_iterations_max"] = _r(v.max(), 1)
                summary["resolver_iterations_mean"] = _r(v.mean(), 3)
            if "SAT" in data["named"]:
                _, v = data["named"]["SAT"].arrays()
                summary["saturated_fraction"] = _r(np.mean(v[:, 0] != 0), 4)
        else:
            skipped["resolver.png"] = "no NAMED_VALUE_FLOAT NR_ITER/RESID/SAT"
    summary["statustexts"] = [{"t_s": _r(t, 3), "text": s} for t, s in data["texts"]]
    if data["read_error"]:
        summary["read_error"] = data["read_error"]
    summary["unparsed_records"] = data.get("unparsed_records", 0)
    if "dropouts_ms" in data:
        summary["dropouts_ms"] = data["dropouts_ms"]
    summary["figures"] = written
    summary["skipped"] = skipped
    return summary


def _airborne_mask(t: np.ndarray, data: dict) -> np.ndarray | None:
    """True where EXTENDED_SYS_STATE said in air (2) or landing (4)."""
    s = data["series"]["landed"]
    if not len(s):
        return None
    tl = np.asarray(s.t)
    vl = np.asarray([v[0] for v in s.v])
    order = np.argsort(tl, kind="stable")
    tl, vl = tl[order], vl[order]
    idx = np.searchsorted(tl, t, side="right") - 1
    state = np.where(idx >= 0, vl[np.clip(idx, 0, len(vl) - 1)], 0)
    return (state == 2) | (state == 4)


# ========================================================================== CLI
def run(args) -> int:
    path = Path(args.log)
    out = Path(args.out)
    try:
        data = read_log(path)
    except LogError as exc:
        print(f"trisitl plot: error: {exc}", file=sys.stderr)
        return 2
    summary = make_figures(data, out)
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    for name in summary["figures"]:
        print(out / name)
    for name, why in summary["skipped"].items():
        print(f"trisitl plot: skipped {name}: {why}", file=sys.stderr)
    print(out / "summary.json")
    return 0


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="trisitl plot", description=__doc__.split("\n\n")[0])
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
