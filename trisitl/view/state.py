"""What the 3-D view shows of each vehicle, merged from its two sources; no sockets, no clock.

- the plant's truth (:mod:`trisitl_foundation.view_wire` datagrams): pose, rotor speeds, tail angle,
  battery, simulated time and pacing;
- what the autopilot knows, as a ground station learns it over MAVLink (:mod:`trisitl.view.mavlink_tap`,
  or a flight log's messages in a replay): mode, armed, estimate (LOCAL_POSITION_NED), setpoint
  (POSITION_TARGET_LOCAL_NED), home (HOME_POSITION), e_x, e_R, chi (DEBUG_VECT), mission, fence and
  rally items.

The scene is NED in metres from the origin of the vehicle with the lowest system id (each plant's origin is
its home); every vehicle
carries the ``offset`` of its own origin in it, and everything of that vehicle is drawn relative to it.
:meth:`Fleet.snapshot` is the JSON object the page gets (docs/view.md).
"""

from __future__ import annotations

import math

from trisitl_foundation.geodesy import geodetic_to_ned, ned_to_geodetic
from trisitl_foundation.px4_modes import name as mode_name
from trisitl_foundation.view_wire import geometry_of  # noqa: F401  (the replay's geometry)

MAV_MODE_FLAG_SAFETY_ARMED = 128
MISSION, FENCE, RALLY = 0, 1, 2  # MAV_MISSION_TYPE
# MAV_FRAME of an item's altitude: relative to home, or above mean sea level
RELATIVE_FRAMES = frozenset({3, 6})  # GLOBAL_RELATIVE_ALT, GLOBAL_RELATIVE_ALT_INT
FENCE_POLYGON = frozenset({5001, 5002})  # MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / EXCLUSION
FENCE_CIRCLE = frozenset({5003, 5004})  # MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION / EXCLUSION
SPEED_WINDOW_S = 2.0  # wall seconds over which the speed factor is measured
ESTIMATE_SKEW_S = 0.5  # simulated seconds between a truth and an estimate still compared
TRUTHS_KEPT = 64  # truths kept to compare the estimate with (two wall seconds of them)


def _autopilot_time(truth: dict) -> float:
    """A truth's time on the autopilot's clock: its HIL time (``usec``, a plant's), else its ``t`` (a replay's)."""
    usec = truth.get("usec")
    return usec * 1e-6 if usec is not None else truth["t"]


class VehicleView:
    """One vehicle: the latest truth, the autopilot's view, and the items it holds."""

    def __init__(self, sysid: int, geometry: dict | None = None):
        self.sysid = sysid
        self.geometry = geometry  # the airframe's arms when no truth says them (a replay)
        self.truth: dict | None = None
        self.origin: tuple[float, float, float] | None = None  # the plant's origin (lat, lon, alt)
        self.mode = "?"
        self.armed = False
        self.estimate: list[float] | None = None  # NED, the autopilot's local frame
        self.setpoint: list[float] | None = None
        self.home: list[float] | None = None  # local NED
        self.home_alt: float | None = None  # AMSL m
        self.debug: dict[str, list[float]] = {}
        self.items: dict[int, list] = {MISSION: [], FENCE: [], RALLY: []}  # MISSION_ITEM_INTs as received
        self._points: tuple | None = None  # (origin, home_alt, items' identity) -> their points, cached
        self.current_item = -1
        self.battery_pct: float | None = None
        self.heard_mavlink = False
        self.attitude: list[float] | None = None  # ATTITUDE_QUATERNION (w, x, y, z)
        self.tail: float | None = None  # NAMED_VALUE_FLOAT TAIL (a flight log's), rad
        self.time_boot: float | None = None  # s, the autopilot's clock
        self.e_R_norm: float | None = None  # |e_R| where only the norm is known (a headless flight's log)
        self._speed_marks: list[tuple[float, float]] = []  # (wall, sim) of recent truths
        self._recent: list[dict] = []  # the last TRUTHS_KEPT truths: the estimate is compared with the nearest

    # ------------------------------------------------------------ the truth
    def on_truth(self, truth: dict) -> None:
        self.truth = truth
        recent = self._recent
        if recent and truth["t"] < recent[-1]["t"]:  # the plant restarted: its clock from 0 again
            recent.clear()
        recent.append(truth)
        if len(recent) > TRUTHS_KEPT:
            del recent[0]
        if self.origin is None and truth.get("home"):
            self.origin = tuple(truth["home"])
        marks = self._speed_marks
        marks.append((truth["wall"], truth["t"]))
        while len(marks) > 2 and marks[-1][0] - marks[0][0] > SPEED_WINDOW_S:
            marks.pop(0)

    def speed_factor(self) -> float | None:
        """Simulated seconds per wall second over the last SPEED_WINDOW_S (None: too few truths)."""
        m = self._speed_marks
        if len(m) < 2 or m[-1][0] <= m[0][0]:
            return None
        return (m[-1][1] - m[0][1]) / (m[-1][0] - m[0][0])

    # ------------------------------------------------------------ MAVLink
    def on_message(self, msg) -> None:
        """One message of the vehicle (pymavlink object) from its ground-station link or its flight log."""
        t = msg.get_type()
        self.heard_mavlink = True
        if t == "HEARTBEAT":
            if msg.type == 6:  # MAV_TYPE_GCS: another ground station's heartbeat in a log
                return
            self.armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            self.mode = mode_name(msg.custom_mode)
        elif t == "LOCAL_POSITION_NED":
            self.estimate = [msg.x, msg.y, msg.z]
            self.time_boot = msg.time_boot_ms * 1e-3
        elif t == "ATTITUDE_QUATERNION":
            self.attitude = [msg.q1, msg.q2, msg.q3, msg.q4]
        elif t == "NAMED_VALUE_FLOAT":
            if msg.name.rstrip("\x00") == "TAIL":
                self.tail = msg.value
        elif t == "POSITION_TARGET_LOCAL_NED":
            self.setpoint = [msg.x, msg.y, msg.z]
        elif t == "HOME_POSITION":
            self.home = [msg.x, msg.y, msg.z]
            self.home_alt = msg.altitude * 1e-3
            if self.origin is None:  # no plant to say it (a flight log): the autopilot's local origin
                home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
                self.origin = ned_to_geodetic(home, -msg.x, -msg.y, -msg.z)
        elif t == "DEBUG_VECT":
            name = msg.name.decode(errors="replace") if isinstance(msg.name, bytes) else str(msg.name)
            self.debug[name.rstrip("\x00")] = [msg.x, msg.y, msg.z]
        elif t == "SYS_STATUS":
            if msg.battery_remaining >= 0:
                self.battery_pct = float(msg.battery_remaining)
        elif t == "MISSION_CURRENT":
            self.current_item = msg.seq

    def set_items(self, mission_type: int, items: list) -> None:
        """The MISSION_ITEM_INTs of one type (downloaded, or uploaded in a flight log)."""
        self.items[mission_type] = list(items)

    def item_points(self) -> dict[int, list[dict]]:
        """Every list's items as points in the vehicle's frame (none until its origin is known)."""
        key = (self.origin, self.home_alt, tuple(id(v) for v in self.items.values()))
        if self._points is None or self._points[0] != key:
            pts = {k: [p for p in (self._item_point(it) for it in v) if p is not None] for k, v in self.items.items()}
            self._points = (key, pts)
        return self._points[1]

    def _item_point(self, it) -> dict | None:
        if self.origin is None or (it.x == 0 and it.y == 0):
            return None
        lat, lon = it.x * 1e-7, it.y * 1e-7
        if it.frame in RELATIVE_FRAMES:
            base = self.home_alt if self.home_alt is not None else self.origin[2]
            alt = base + it.z
        else:
            alt = it.z
        n, e, d = geodetic_to_ned(self.origin, lat, lon, alt)
        kind = "polygon" if it.command in FENCE_POLYGON else "circle" if it.command in FENCE_CIRCLE else "point"
        return {
            "seq": it.seq,
            "cmd": it.command,
            "x": [round(n, 3), round(e, 3), round(d, 3)],
            "kind": kind,
            "radius": it.param1 if it.command in FENCE_CIRCLE else 0.0,
            "inclusion": it.command in (5001, 5003),
        }

    def from_estimate(self) -> dict | None:
        """A truth-shaped pose from what the autopilot said (no plant to tell it: a flight log, or a vehicle
        whose plant sends its truth elsewhere): the estimate, the attitude, the logged rotor speeds and tail."""
        if self.estimate is None or self.attitude is None or self.geometry is None:
            return None
        rpm = self.debug.get("RPM", [0.0, 0.0, 0.0])
        return {
            "sysid": self.sysid,
            "t": self.time_boot or 0.0,
            "x": self.estimate,
            "q": self.attitude,
            "rpm": rpm,
            "tail": self.tail or 0.0,
            "geom": self.geometry,
            "battery": None,
            "speed": 1.0,
            "ground": False,
            "source": "estimate",
        }

    def estimate_error(self) -> float | None:
        """|estimate - truth| in metres at the estimate's time: of the last :data:`TRUTHS_KEPT` truths (30 a
        wall second, so a quarter of a simulated second apart at 7x) the nearest in time on the autopilot's
        clock (the truth's HIL time), carried there by its velocity; None without both, or more than
        :data:`ESTIMATE_SKEW_S` apart (the autopilot's clock offset from the plant's after a restart of either)."""
        if not self._recent or self.estimate is None or self.time_boot is None:
            return None
        tb = self.time_boot
        tr = min(self._recent, key=lambda truth: abs(_autopilot_time(truth) - tb))
        dt = tb - _autopilot_time(tr)
        if abs(dt) > ESTIMATE_SKEW_S:
            return None
        v = tr.get("v") or (0.0, 0.0, 0.0)
        return math.dist([x + vx * dt for x, vx in zip(tr["x"], v)], self.estimate)

    # ------------------------------------------------------------ the page's object
    def snapshot(self, scene_origin) -> dict:
        tr = self.truth if self.truth is not None else self.from_estimate()
        offset = [0.0, 0.0, 0.0]
        if self.origin is not None and scene_origin is not None:
            offset = [round(v, 3) for v in geodetic_to_ned(scene_origin, *self.origin)]
        points = self.item_points()
        est_err = self.estimate_error()
        return {
            "sysid": self.sysid,
            "offset": offset,
            "truth": tr,
            "mode": self.mode,
            "armed": self.armed,
            "estimate": self.estimate,
            "setpoint": self.setpoint,
            "home": self.home,
            "e_x": self.debug.get("E_X"),
            "e_R": self.debug.get("E_R"),
            "chi": self.debug.get("CHI"),
            "e_R_norm": self.e_R_norm,
            "estimate_error": est_err,
            "battery_pct": self.battery_pct,
            "speed_factor": self.speed_factor(),
            "mission": points[MISSION],
            "fence": points[FENCE],
            "rally": points[RALLY],
            "current_item": self.current_item,
            "mavlink": self.heard_mavlink,
        }


class Fleet:
    """Every vehicle seen, by system id; the scene's origin is the lowest system id's."""

    def __init__(self, geometry: dict | None = None):
        self.geometry = geometry
        self.vehicles: dict[int, VehicleView] = {}
        self.replay: dict | None = None  # a replay's clock: {"t", "duration", "speed", "paused"}

    @property
    def scene_origin(self) -> tuple[float, float, float] | None:
        """The origin of the lowest system id that has one (whichever vehicle was heard first)."""
        for k in sorted(self.vehicles):
            if self.vehicles[k].origin is not None:
                return self.vehicles[k].origin
        return None

    def vehicle(self, sysid: int) -> VehicleView:
        v = self.vehicles.get(sysid)
        if v is None:
            v = self.vehicles[sysid] = VehicleView(sysid, self.geometry)
        return v

    def on_truth(self, truth: dict) -> None:
        self.vehicle(truth["sysid"]).on_truth(truth)

    def snapshot(self) -> dict:
        origin = self.scene_origin
        return {"vehicles": [self.vehicles[k].snapshot(origin) for k in sorted(self.vehicles)], "replay": self.replay}
