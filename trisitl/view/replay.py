"""Replays for the 3-D view: a flight log (.tlog) or a campaign trial, played on the wall clock.

A replay is a time-ordered list of events, each ``(t, sysid, kind, payload)``: ``"msg"`` a MAVLink message
(:meth:`VehicleView.on_message`), ``"truth"`` a truth-shaped pose (:meth:`VehicleView.on_truth`),
``"items"`` a mission list. :class:`Player` applies them up to its clock; the page's slider seeks (a seek
back replays from the start, which is milliseconds for a flight's events), pauses and sets the speed.

- A ``.ulg`` (the autopilot's ULog) is read by :mod:`trisitl_foundation.ulog` and turned into the same
  messages (:func:`ulog_events`).
- A ``.tlog`` (the autopilot's, :mod:`gcs_scripts.tlog`) holds what the vehicle told its ground station
  and its controller's internals (DEBUG_VECT E_X, E_R, CHI, RPM; NAMED_VALUE_FLOAT TAIL), not the plant's
  truth: the vehicle is drawn at its estimate, with the logged attitude, rotor speeds and tail angle.
- A campaign trial is flown again headless (:func:`trisitl.campaign.trials.fly_trial`) and its
  :class:`~trisitl.headless.FlightLog` (the plant's truth at each control step) drawn as it is.
"""

from __future__ import annotations

import bisect
import math

from trisitl_foundation.rotations import rot_from_euler, rot_to_quat

from trisitl.view.state import Fleet

TLOG_TYPES = (
    "HEARTBEAT",
    "LOCAL_POSITION_NED",
    "ATTITUDE_QUATERNION",
    "POSITION_TARGET_LOCAL_NED",
    "HOME_POSITION",
    "DEBUG_VECT",
    "NAMED_VALUE_FLOAT",
    "SYS_STATUS",
    "MISSION_CURRENT",
    "MISSION_ITEM_INT",
)
AUTOPILOT_COMPONENT = 1
LOG_RATE_HZ = 50.0  # a FlightLog's rows kept for the replay (the control rate is more than the eye needs)


def tlog_events(path) -> list[tuple]:
    """The events of a .tlog: the vehicle's messages, and its mission lists as they were uploaded."""
    from gcs_scripts.tlog import Tlog

    events = []
    lists: dict[tuple[int, int], dict[int, object]] = {}
    with Tlog(path, TLOG_TYPES) as log:
        for msg in log:
            t = msg._timestamp
            if msg.get_type() == "MISSION_ITEM_INT":  # an upload (the ground station's) or a download's answer
                sysid = msg.target_system if msg.get_srcComponent() != AUTOPILOT_COMPONENT else msg.get_srcSystem()
                items = lists.setdefault((sysid, msg.mission_type), {})
                items[msg.seq] = msg
                events.append((t, sysid, "items", (msg.mission_type, [items[k] for k in sorted(items)])))
                continue
            if msg.get_srcComponent() != AUTOPILOT_COMPONENT:
                continue
            events.append((t, msg.get_srcSystem(), "msg", msg))
    return events


class ReplayError(ValueError):
    """A log this viewer cannot play (its kind, or a reader that is not installed)."""


def ulog_events(path) -> list[tuple]:
    """The events of the autopilot's ULog (``.ulg``, :mod:`trisitl_foundation.ulog`), as the MAVLink messages
    a ground station would have been sent (:func:`tlog_events`'s kind): vehicle_status as HEARTBEAT,
    vehicle_local_position, vehicle_attitude, vehicle_local_position_setpoint, home_position, mission_result;
    tri_controller_status as DEBUG_VECT ``E_X``, ``E_R``, ``CHI``, ``RPM`` and NAMED_VALUE_FLOAT ``TAIL``.
    A ULog holds no mission items: none are drawn."""
    from pathlib import Path

    from gcs_scripts.plot import NAV_STATE_MODES
    from trisitl_foundation import px4_modes, ulog
    from trisitl_foundation.mavlink_io import mavlink

    try:
        u = ulog.read(Path(path).read_bytes())
    except (ValueError, KeyError, UnicodeDecodeError) as exc:
        raise ReplayError(f"{path}: not readable as a ULog file: {exc}") from None
    uuid = str(u.info.get("sys_uuid", ""))
    sysid = int(uuid[8:]) if uuid.startswith("trisitl-") and uuid[8:].isdigit() else 1  # the system id, as logged
    events = []

    def rows(topic, *cols):
        t = u.data.get(topic, {})
        if not t.get("timestamp") or any(c not in t for c in cols):
            return []
        return zip(t["timestamp"], *(t[c] for c in cols))

    def put(ts, msg):
        events.append((ts * 1e-6, sysid, "msg", _Logged(msg, sysid)))

    for ts, nav, arming in rows("vehicle_status", "nav_state", "arming_state"):
        main, sub = px4_modes.MODES.get(NAV_STATE_MODES.get(nav, ""), (0, 0))
        put(
            ts,
            mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_TRICOPTER,
                mavlink.MAV_AUTOPILOT_PX4,
                (128 if arming == 2 else 0) | 1,
                px4_modes.encode(main, sub),
                4,
                3,
            ),
        )
    for ts, *v in rows("vehicle_local_position", "x", "y", "z", "vx", "vy", "vz"):
        put(ts, mavlink.MAVLink_local_position_ned_message(ts // 1000, *v))
    for ts, *q in rows("vehicle_attitude", "q[0]", "q[1]", "q[2]", "q[3]"):
        put(ts, mavlink.MAVLink_attitude_quaternion_message(ts // 1000, *q, 0, 0, 0))
    for ts, *v in rows("vehicle_local_position_setpoint", "x", "y", "z"):
        put(ts, mavlink.MAVLink_position_target_local_ned_message(ts // 1000, 1, 0, *v, 0, 0, 0, 0, 0, 0, 0, 0))
    for ts, lat, lon, alt, x, y, z in rows("home_position", "lat", "lon", "alt", "x", "y", "z"):
        put(
            ts,
            mavlink.MAVLink_home_position_message(
                int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1e3)), x, y, z, [1, 0, 0, 0], 0, 0, 0
            ),
        )
    for ts, seq in rows("mission_result", "seq_current"):
        put(ts, mavlink.MAVLink_mission_current_message(seq, 0, 0, 0))
    vects = (("E_X", "e_x"), ("E_R", "e_r"), ("CHI", "chi"), ("RPM", "rotor_speeds"))
    cols = [f"{field}[{i}]" for _, field in vects for i in range(3)] + ["servo_angle"]
    for ts, *v in rows("tri_controller_status", *cols):
        for k, (name, _) in enumerate(vects):
            put(ts, mavlink.MAVLink_debug_vect_message(name.encode(), ts, *v[3 * k : 3 * k + 3]))
        put(ts, mavlink.MAVLink_named_value_float_message(ts // 1000, b"TAIL", v[-1]))
    events.sort(key=lambda e: e[0])
    return events


class _Logged:
    """A message made from a log, answering as the vehicle's own (system id, component 1)."""

    def __init__(self, msg, sysid: int):
        self._msg, self._sysid = msg, sysid

    def __getattr__(self, name):
        return getattr(self._msg, name)

    def get_srcSystem(self) -> int:
        return self._sysid

    def get_srcComponent(self) -> int:
        return AUTOPILOT_COMPONENT


LOG_READERS = {".tlog": tlog_events, ".ulg": ulog_events}  # a log's suffix -> its events


def log_events(path) -> list[tuple]:
    """The events of a flight log by its suffix (:data:`LOG_READERS`)."""
    from pathlib import Path

    reader = LOG_READERS.get(Path(path).suffix.lower())
    if reader is None:
        raise ReplayError(f"{path}: not a flight log this viewer plays ({', '.join(LOG_READERS)})")
    return reader(path)


def flight_log_events(log, geometry: dict, home, sysid: int = 1) -> list[tuple]:
    """The events of a headless :class:`~trisitl.headless.FlightLog`: its truth, reference, chi and errors."""
    events = []
    step = max(1, int(round(1.0 / (LOG_RATE_HZ * max(float(log.t[1] - log.t[0]), 1e-6))))) if len(log.t) > 1 else 1
    for k in range(0, len(log.t), step):
        t = float(log.t[k])
        x = [float(v) for v in log.position[k]]
        ref = [float(v) for v in log.ref_position[k]]
        q = rot_to_quat(rot_from_euler(*(float(v) for v in log.euler[k])))
        truth = {
            "sysid": sysid,
            "instance": sysid - 1,
            "t": t,
            "step": k,
            "wall": t,
            "speed": 1.0,
            "x": x,
            "v": [float(v) for v in log.velocity[k]],
            "q": list(q),
            "rpm": [float(v) for v in log.rotor_speeds[k]],
            "tail": float(log.tail_angle[k]),
            "ground": False,
            "geom": geometry,
            "battery": None,
            "home": list(home),
        }
        events.append((t, sysid, "truth", truth))
        events.append(
            (
                t,
                sysid,
                "state",
                {
                    "setpoint": ref,
                    "e_x": [a - b for a, b in zip(x, ref)],
                    "chi": [float(v) for v in log.chi[k]],
                    "e_R_norm": float(log.e_R_norm[k]),
                    "mode": "headless",
                },
            )
        )
    return events


class Player:
    """Plays ``events`` into ``fleet`` at ``speed`` times the wall clock; ``command`` takes the page's."""

    def __init__(self, fleet: Fleet, events: list[tuple], speed: float = 1.0, loop: bool = False):
        self.fleet = fleet
        self.events = sorted(events, key=lambda e: e[0])
        self.times = [e[0] for e in self.events]
        self.t0 = self.times[0] if self.times else 0.0
        self.duration = (self.times[-1] - self.t0) if self.times else 0.0
        self.t = 0.0  # seconds from the first event
        self.speed = speed
        self.paused = False
        self.loop = loop
        self._next = 0  # the first event not applied
        self._wall: float | None = None
        self._publish()

    def command(self, cmd: dict) -> None:
        if not isinstance(cmd, dict):
            return
        if "seek" in cmd:
            self.seek(float(cmd["seek"]))
        if "speed" in cmd and math.isfinite(float(cmd["speed"])) and float(cmd["speed"]) > 0:
            self.speed = float(cmd["speed"])
        if cmd.get("toggle"):
            self.paused = not self.paused
        if "paused" in cmd:
            self.paused = bool(cmd["paused"])
        self._publish()

    def seek(self, t: float) -> None:
        t = min(max(t, 0.0), self.duration)
        if t < self.t:  # back: every vehicle anew, then up to t
            self.fleet.vehicles.clear()
            self._next = 0
        self.t = t
        self._apply()

    def advance(self, now: float) -> None:
        """Move the clock by the wall time since the last call (not while paused)."""
        if self._wall is not None and not self.paused:
            self.t = min(self.t + (now - self._wall) * self.speed, self.duration)
            if self.t >= self.duration and self.loop:
                self.seek(0.0)
        self._wall = now
        self._apply()

    def _apply(self) -> None:
        end = bisect.bisect_right(self.times, self.t0 + self.t)
        fleet = self.fleet
        for _t, sysid, kind, payload in self.events[self._next : end]:
            if kind == "truth":
                fleet.on_truth(payload)
            else:
                v = fleet.vehicle(sysid)
                if kind == "msg":
                    v.on_message(payload)
                elif kind == "items":
                    v.set_items(*payload)
                elif kind == "state":
                    v.setpoint = payload["setpoint"]
                    v.debug["E_X"], v.debug["CHI"] = payload["e_x"], payload["chi"]
                    v.e_R_norm = payload["e_R_norm"]
                    v.mode, v.armed = payload.get("mode", v.mode), True  # a headless flight: flying throughout
        self._next = max(self._next, end)
        self._publish()

    def _publish(self) -> None:
        self.fleet.replay = {
            "t": round(self.t, 3),
            "duration": round(self.duration, 3),
            "speed": self.speed,
            "paused": self.paused,
        }
