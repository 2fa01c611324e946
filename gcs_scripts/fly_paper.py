"""``trisitl gcs fly-paper``: fly the paper's section 4.2 trajectory as a mission and score it.

Against a running PX4-style vehicle (``trisitl run``, or any vehicle that flies
missions), as a ground station would::

    fly-paper --ki K [--json FILE] [--url udpin:127.0.0.1:14550] [--timeout S]

Steps:

1. connect; PARAM_SET ``TRI_KI = K`` and check the PARAM_VALUE that comes back;
   PARAM_SET ``TRI_MIS_REF = 1`` (the paper's linear interpolation: constant
   speed along each leg, the corner acceleration saturated), skipped with a
   warning when the vehicle has no such parameter (then it flies its own
   reference and the score says how far that is from the paper's). Both are
   put back to their old values after the flight (``--keep-params``: not).
2. build the mission from :data:`trisitl_foundation.paper_trajectory.PAPER_WAYPOINTS`
   around the vehicle's home (HOME_POSITION):

   - the table starts on the ground (``down = 0``), so the whole table is flown
     ``--altitude-offset`` metres (default 3 m) higher: point ``(n, e, d)`` is the
     waypoint ``n`` m north, ``e`` m east of home at ``offset - d`` m above home;
   - NAV_TAKEOFF to the first point (3 m above home), then NAV_WAYPOINT at the
     first point, holding ``--settle`` s (default 0: the first leg starts when
     the takeoff has ended, the vehicle at rest there);
   - each leg: DO_CHANGE_SPEED (ground speed = leg length / 5 s, the 3D length:
     the linear reference runs along the straight leg at that speed) and
     NAV_WAYPOINT (frame GLOBAL_RELATIVE_ALT_INT, hold 0, acceptance radius
     ``--acceptance``, default 0.25 m, yaw held at the heading the vehicle had
     before arming); the last waypoint holds ``--hold`` s (default 10 s: the
     headless run lasts 40 s, the table 30 s);
   - NAV_LAND at home.

   Latitude/longitude go as degE7 integers, so each corner is where its degE7
   rounding puts it (within 6 mm of the table); the reference below uses those
   corners, the ones the vehicle flies.
3. upload, arm, start (AUTO_MISSION; PX4 takes off from a mission that begins
   with NAV_TAKEOFF) and follow it with :func:`gcs_scripts.mission.fly` to the
   landing and disarm. LOCAL_POSITION_NED, POSITION_TARGET_LOCAL_NED and
   MISSION_CURRENT are asked for at 50 Hz (SET_MESSAGE_INTERVAL, simulated time)
   for the sampling.
4. score: the reference is the linear interpolation of the table in time,
   ``t = 0`` at the moment the vehicle leaves the first point. That moment (and
   where exactly the first point is in the vehicle's local frame) is read from
   POSITION_TARGET_LOCAL_NED, where the vehicle streams its controller's
   reference: the samples of the first leg move at ``v1`` along ``u1``, those of
   the second at ``v2`` along ``u2``; the two lines meet at the first corner, the
   first point is that corner minus the first leg, and each first-leg sample at
   distance ``s`` from it dates the start ``s / v1`` before its timestamp
   (:func:`fit_start`; millisecond-exact whatever the stream rate, and it
   assumes nothing about the vehicle's own leg timing). Fallbacks, in order: the
   target at rest at the first point plus the first sample that left it; the
   first MISSION_CURRENT past the first waypoint (as precise as the
   MISSION_CURRENT rate) with the reference placed at HOME_POSITION's local
   x, y, z. ``t0_source`` in the JSON says which was used.
   ``rms_position_error_after_7s_m`` is then computed as
   :func:`trisitl.paper.metrics` does: RMS over the samples of the 3D norm of
   (position - reference) for ``7 s <= t <= 30 s + hold``, with the positions of
   LOCAL_POSITION_NED (the vehicle's estimate; ground truth with the default
   estimator). The JSON also has the error against the vehicle's own target
   (``rms_tracking_error_after_7s_m``: tracking alone, without any timing
   difference between its mission and the table), the corner times the vehicle
   reported (MISSION_ITEM_REACHED), and the error of HIL_STATE_QUATERNION
   ground truth when the vehicle sends that on the link (trisitl does not: it
   is asked for at 50 Hz and used if it comes).

Exit 0 with the score printed; 1 with a one-line reason on a failure (the
JSON is still written, with ``"ok": false``); 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import sys
import time
from pathlib import Path

from gcs_scripts.mission import MissionClient, fly
from gcs_scripts.mission_files import (
    CMD_DO_CHANGE_SPEED,
    CMD_NAV_LAND,
    CMD_NAV_TAKEOFF,
    CMD_NAV_WAYPOINT,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_MISSION,
    MissionItem,
)
from gcs_scripts.vehicle import (
    Deadline,
    GcsError,
    Vehicle,
    add_signing_argument,
    decode_param,
    mavlink,
    mode_name,
    signing_key_of,
)
from trisitl_foundation.geodesy import geodetic_to_ned, ned_to_geodetic
from trisitl_foundation.paper_trajectory import PAPER_WAYPOINTS, SEGMENT_DURATION_S

DEFAULT_URL = "udpin:127.0.0.1:14550"
ALTITUDE_OFFSET_M = 3.0
SETTLE_S = 0.0
HOLD_S = 10.0  # trisitl.paper.PaperSettings.duration_s (40 s) - the table's 30 s
ACCEPTANCE_M = 0.25
METRIC_FROM_S = 7.0
SAMPLE_RATE_HZ = 50.0
SPEED_TYPE_GROUND = 1  # DO_CHANGE_SPEED param1
STREAMS = {  # message id -> what for
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "flown path",
    mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: "the vehicle's reference",
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: "leg timing",
    mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: "ground truth (if the vehicle sends it)",
}


# ====================================================================== mission
def paper_mission(
    home: tuple[float, float, float],
    yaw_deg: float = math.nan,
    offset: float = ALTITUDE_OFFSET_M,
    settle: float = SETTLE_S,
    hold: float = HOLD_S,
    acceptance: float = ACCEPTANCE_M,
    table=PAPER_WAYPOINTS,
):
    """(items, corners): the mission, and its corners ``(t, n, e, d)`` in metres from home as flown.

    ``home`` is (lat deg, lon deg, alt m AMSL); the corners are the degE7-rounded
    waypoints converted back to NED, ``d`` = -(height above home).
    """
    items: list[MissionItem] = []
    corners: list[tuple[float, float, float, float, int, int]] = []  # (t, n, e, d, lat degE7, lon degE7)
    for t, n, e, d in table:
        lat, lon, _ = ned_to_geodetic(home, n, e, 0.0)
        x, y = int(round(lat * 1e7)), int(round(lon * 1e7))
        nq, eq, _ = geodetic_to_ned(home, x * 1e-7, y * 1e-7, home[2])
        corners.append((t, nq, eq, d - offset, x, y))
    R = FRAME_GLOBAL_RELATIVE_ALT_INT

    def add(**kw):
        items.append(MissionItem(seq=len(items), current=1 if not items else 0, **kw))

    _, _, _, d0, x0, y0 = corners[0]
    add(frame=R, command=CMD_NAV_TAKEOFF, param4=yaw_deg, x=x0, y=y0, z=-d0)
    add(frame=R, command=CMD_NAV_WAYPOINT, param1=settle, param2=acceptance, param4=yaw_deg, x=x0, y=y0, z=-d0)
    for k in range(1, len(corners)):
        (t_a, n_a, e_a, d_a, _, _), (t_b, n_b, e_b, d_b, x, y) = corners[k - 1], corners[k]
        length = math.dist((n_a, e_a, d_a), (n_b, e_b, d_b))
        speed = length / (t_b - t_a)
        add(
            frame=FRAME_MISSION,
            command=CMD_DO_CHANGE_SPEED,
            param1=SPEED_TYPE_GROUND,
            param2=speed,
            param3=-1.0,
            param4=0.0,
            x=0.0,
            y=0.0,
            z=0.0,
        )
        add(
            frame=R,
            command=CMD_NAV_WAYPOINT,
            param1=hold if k == len(corners) - 1 else 0.0,
            param2=acceptance,
            param4=yaw_deg,
            x=x,
            y=y,
            z=-d_b,
        )
    add(frame=R, command=CMD_NAV_LAND, param4=yaw_deg, x=x0, y=y0, z=0.0)
    return items, [c[:4] for c in corners]


def interpolate(corners, t: float) -> tuple[float, float, float]:
    """The linear interpolation of ``corners`` ``(t, x, y, z)`` at ``t`` (held before the first and after the last)."""
    ts = [c[0] for c in corners]
    if t <= ts[0]:
        return corners[0][1:4]
    if t >= ts[-1]:
        return corners[-1][1:4]
    i = bisect.bisect_right(ts, t) - 1
    (ta, *a), (tb, *b) = corners[i], corners[i + 1]
    f = (t - ta) / (tb - ta)
    return tuple(a[k] + f * (b[k] - a[k]) for k in range(3))


def rms_error(samples, corners, t_from: float = METRIC_FROM_S, t_to: float = math.inf) -> tuple[float, int]:
    """(RMS of |p - ref(t)|, count) over ``samples`` ``(t, x, y, z)`` with ``t_from <= t <= t_to``."""
    acc, n = 0.0, 0
    for t, *p in samples:
        if t_from - 1e-9 <= t <= t_to + 1e-9:
            r = interpolate(corners, t)
            acc += sum((p[k] - r[k]) ** 2 for k in range(3))
            n += 1
    return (math.sqrt(acc / n) if n else math.nan), n


# ==================================================================== recording
class Recorder:
    """Collects the vehicle's position, its reference and the mission events on the vehicle's clock."""

    def __init__(self, items: list[MissionItem], corners, first_wp_seq: int = 1):
        self.items = items
        self.corners = corners  # (t, n, e, d) from home
        self.first_wp = first_wp_seq
        self.t_now: float | None = None  # newest vehicle time (s) seen
        self.local: list[tuple[float, float, float, float]] = []
        self.target: list[tuple[float, float, float, float, float, float, float]] = []
        self.truth: list[tuple[float, float, float, float]] = []  # (t, lat, lon, alt)
        self.reached: list[tuple[int, float | None]] = []
        self.current: list[tuple[int, float | None]] = []
        self.hold_target: tuple[float, float, float] | None = None  # target while holding the first point
        self.t0: float | None = None
        self.t0_source = ""
        (_, *a), (_, *b) = corners[0], corners[1]
        self.leg1 = [b[k] - a[k] for k in range(3)]
        self.leg1_len = math.sqrt(sum(c * c for c in self.leg1))
        self.v1 = self.leg1_len / (corners[1][0] - corners[0][0])

    def _cur(self) -> int | None:
        return self.current[-1][0] if self.current else None

    def feed(self, m) -> None:
        t = m.get_type()
        ms = getattr(m, "time_boot_ms", None)
        if ms is not None:
            self.t_now = ms * 1e-3
        if t == "LOCAL_POSITION_NED":
            self.local.append((m.time_boot_ms * 1e-3, m.x, m.y, m.z))
        elif t == "POSITION_TARGET_LOCAL_NED":
            tt = m.time_boot_ms * 1e-3
            self.target.append((tt, m.x, m.y, m.z, m.vx, m.vy, m.vz))
            self._watch_target(tt, m)
        elif t == "HIL_STATE_QUATERNION":
            self.truth.append((m.time_usec * 1e-6, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3))
        elif t == "MISSION_ITEM_REACHED":
            if not self.reached or self.reached[-1][0] != m.seq:
                self.reached.append((m.seq, self.t_now))
        elif t == "MISSION_CURRENT":
            if self._cur() != m.seq:
                self.current.append((m.seq, self.t_now))
                if self.t0 is None and self.hold_target is None and m.seq > self.first_wp and self.t_now is not None:
                    # no POSITION_TARGET_LOCAL_NED seen at the first point: date the start from MISSION_CURRENT
                    self.t0, self.t0_source = self.t_now, "MISSION_CURRENT"

    def _watch_target(self, tt: float, m) -> None:
        if self.t0 is not None and self.t0_source.startswith("POSITION_TARGET_LOCAL_NED"):
            return
        vel = (m.vx, m.vy, m.vz)
        speed = math.sqrt(sum(c * c for c in vel)) if all(map(math.isfinite, vel)) else 0.0
        cur = self._cur()
        if speed < 1e-3:
            if self.t0 is None and (cur is None or cur <= self.first_wp):
                self.hold_target = (m.x, m.y, m.z)  # at rest at the first point (end of the takeoff, or its hold)
            return
        if self.hold_target is None:
            return
        u = [c / self.leg1_len for c in self.leg1]
        d = [(m.x, m.y, m.z)[k] - self.hold_target[k] for k in range(3)]
        s = sum(d[k] * u[k] for k in range(3))
        if sum(vel[k] * u[k] for k in range(3)) >= 0.9 * speed:  # moving along the first leg
            if 1e-3 < s < self.leg1_len:  # the linear reference left the first point at t - s / v1
                self.t0, self.t0_source = tt - s / self.v1, "POSITION_TARGET_LOCAL_NED"
        elif self.t0 is None and cur is not None and cur > self.first_wp and math.sqrt(sum(c * c for c in d)) > 1e-3:
            # off the first point but not on the first leg (a reference that skipped it)
            self.t0, self.t0_source = tt - self.leg1_len / self.v1, "POSITION_TARGET_LOCAL_NED (late sample)"

    def done(self, t_end: float) -> bool:
        return self.t0 is not None and bool(self.local) and self.local[-1][0] - self.t0 > t_end + 0.5


def _leg(corners, k):
    (ta, *a), (tb, *b) = corners[k], corners[k + 1]
    d = [b[i] - a[i] for i in range(3)]
    length = math.sqrt(sum(c * c for c in d))
    return [c / length for c in d], length, length / (tb - ta)


def fit_start(target, corners):
    """(t0, P0) from the vehicle's reference on the first two legs, or None.

    The first leg's samples move at ``v1`` along ``u1``, the second leg's at ``v2``
    along ``u2``; the two lines meet at the first corner ``C1``, so the first
    point is ``P0 = C1 - L1 u1`` and each first-leg sample dates the start:
    ``t0 = t - (p - P0) . u1 / v1`` (the smallest over the samples: a sample holds the
    reference of the last control step before it). Nothing here assumes the vehicle's timing.
    """
    (u1, l1, v1), (u2, _, v2) = _leg(corners, 0), _leg(corners, 1)

    def on(p, u, v):
        return math.dist(p[4:7], [c * v for c in u]) < 0.02 * v

    i = next((k for k, p in enumerate(target) if on(p, u1, v1)), None)
    if i is None:
        return None
    j = i
    while j + 1 < len(target) and on(target[j + 1], u1, v1):
        j += 1
    first = target[i : j + 1]
    k = next((k for k in range(j + 1, min(j + 6, len(target))) if on(target[k], u2, v2)), None)
    if k is None:
        return None
    pa, pb = first[-1][1:4], target[k][1:4]
    w = [pb[n] - pa[n] for n in range(3)]
    c = sum(u1[n] * u2[n] for n in range(3))
    det = 1.0 - c * c
    if det < 1e-6:
        return None
    wu1, wu2 = sum(w[n] * u1[n] for n in range(3)), sum(w[n] * u2[n] for n in range(3))
    a = (wu1 - c * wu2) / det  # closest points: pa + a u1 and pb + b u2
    b = (c * wu1 - wu2) / det
    c1 = [0.5 * (pa[n] + a * u1[n] + pb[n] + b * u2[n]) for n in range(3)]
    p0 = tuple(c1[n] - l1 * u1[n] for n in range(3))
    # each sample carries the reference of the vehicle's last control step, at or before its timestamp:
    # t - s / v1 >= t0 for every sample, equal for a sample sent in a control step; the smallest is t0
    starts = [p[0] - sum((p[1 + n] - p0[n]) * u1[n] for n in range(3)) / v1 for p in first]
    s_first = sum((first[0][1 + n] - p0[n]) * u1[n] for n in range(3))
    if not -0.01 <= s_first <= l1 + 0.01 or max(starts) - min(starts) > 0.1:
        return None
    return min(starts), p0


def score(rec: Recorder, home_msg, t_end: float) -> dict:
    """The metric and the paths (times from the start of the first leg)."""
    fit = fit_start(rec.target, rec.corners) if rec.target else None
    if fit is not None:
        rec.t0, p0 = fit
        rec.t0_source = "POSITION_TARGET_LOCAL_NED (first corner fit)"
    if rec.t0 is None:
        raise GcsError("the vehicle never left the first waypoint (no start of the first leg seen)")
    if fit is not None:
        anchor = tuple(p0[k] - rec.corners[0][1 + k] for k in range(3))
        anchor_source = "the vehicle's reference on the first two legs (first point = first corner - leg 1)"
    elif rec.hold_target is not None:
        anchor = tuple(rec.hold_target[k] - rec.corners[0][1 + k] for k in range(3))
        anchor_source = "the vehicle's target at rest at the first point"
    elif home_msg is not None:
        anchor = (home_msg.x, home_msg.y, home_msg.z)
        anchor_source = "HOME_POSITION x, y, z"
    else:
        raise GcsError("no HOME_POSITION and no POSITION_TARGET_LOCAL_NED: cannot place the reference")
    ref = [(c[0], c[1] + anchor[0], c[2] + anchor[1], c[3] + anchor[2]) for c in rec.corners]
    t0 = rec.t0
    flown = [(t - t0, x, y, z) for t, x, y, z in rec.local]
    rms, n = rms_error(flown, ref, METRIC_FROM_S, t_end)
    if n == 0:
        raise GcsError(f"no LOCAL_POSITION_NED samples between {METRIC_FROM_S:g} s and {t_end:g} s of the trajectory")
    target = [(t - t0, x, y, z) for t, x, y, z, *_ in rec.target]
    out = {
        "rms_position_error_after_7s_m": rms,
        "samples": n,
        "window_s": [METRIC_FROM_S, t_end],
        "t0_source": rec.t0_source,
        "t0_vehicle_s": t0,
        "reference_anchor": anchor_source,
        "reference_corners_local_ned": [list(c) for c in ref],
    }
    if target:
        legs = [p for p in target if -0.5 <= p[0] <= t_end]  # from the end of the takeoff to the end of the hold
        out["target_jump_max_m"], out["target_jump_at_s"] = _largest_jump(legs, rec.items)
        trk, _ = _rms_against(flown, target, METRIC_FROM_S, t_end)
        out["rms_tracking_error_after_7s_m"] = trk
        out["rms_target_vs_reference_after_7s_m"] = rms_error(target, ref, METRIC_FROM_S, t_end)[0]
    if rec.truth and home_msg is not None:
        home = (home_msg.latitude * 1e-7, home_msg.longitude * 1e-7, home_msg.altitude * 1e-3)
        truth = []
        for t, lat, lon, alt in rec.truth:
            n_, e_, d_ = geodetic_to_ned(home, lat, lon, alt)
            truth.append((t - t0, n_ + home_msg.x, e_ + home_msg.y, d_ + home_msg.z))
        out["rms_ground_truth_error_after_7s_m"] = rms_error(truth, ref, METRIC_FROM_S, t_end)[0]
        out["ground_truth"] = _path(truth, t_end)
    else:
        out["ground_truth"] = None
    # corner times: when the vehicle reported each leg's waypoint reached, against 5 s per leg
    wp_seqs = [it.seq for it in rec.items if it.command == CMD_NAV_WAYPOINT][1:]
    out["corner_reached_s"] = [
        {"seq": seq, "table_s": rec.corners[k + 1][0], "reported_s": (tr - t0) if tr is not None else None}
        for k, seq in enumerate(wp_seqs)
        for s2, tr in rec.reached
        if s2 == seq
    ]
    out["flown"] = _path(flown, t_end)
    out["reference"] = _path([(t, *interpolate(ref, t)) for t, *_ in flown], t_end)
    out["vehicle_target"] = _path(target, t_end) if target else None
    return out


def _largest_jump(target, items) -> tuple[float, float | None]:
    """The largest step of the vehicle's reference beyond what its fastest leg moves in one sample gap."""
    vmax = max([it.param2 for it in items if it.command == CMD_DO_CHANGE_SPEED] + [0.0])
    worst, at = 0.0, None
    for a, b in zip(target, target[1:]):
        step = math.dist(a[1:4], b[1:4]) - vmax * 1.5 * max(b[0] - a[0], 0.0)
        if step > worst:
            worst, at = step, b[0]
    return worst, at


def _rms_against(flown, target, t_from, t_to):
    """RMS of flown - target, the target interpolated in time at each flown sample."""
    ts = [p[0] for p in target]
    acc, n = 0.0, 0
    for t, *p in flown:
        if not (t_from - 1e-9 <= t <= t_to + 1e-9) or t < ts[0] or t > ts[-1]:
            continue
        i = min(max(bisect.bisect_right(ts, t) - 1, 0), len(ts) - 2) if len(ts) > 1 else 0
        if len(ts) > 1 and ts[i + 1] > ts[i]:
            f = (t - ts[i]) / (ts[i + 1] - ts[i])
            r = [target[i][1 + k] + f * (target[i + 1][1 + k] - target[i][1 + k]) for k in range(3)]
        else:
            r = list(target[i][1:4])
        acc += sum((p[k] - r[k]) ** 2 for k in range(3))
        n += 1
    return (math.sqrt(acc / n) if n else math.nan), n


def _path(samples, t_end: float) -> dict:
    keep = [s for s in samples if -5.0 <= s[0] <= t_end + 0.5]
    return {k: [round(s[i], 5) for s in keep] for i, k in enumerate(("t", "x", "y", "z"))}


# ======================================================================= params
def _set_param(v: Vehicle, name: str, value: float, param_type: int, tol: float) -> float:
    got = v.param_set(name, value, param_type)
    if not abs(got - value) <= tol:
        text = v.statustexts[-1] if v.statustexts else ""
        raise GcsError(f"the vehicle kept {name}={got:g} instead of {value:g}" + (f" ({text!r})" if text else ""))
    return got


# ========================================================================== CLI
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--ki", type=float, required=True, metavar="K", help="integral gain TRI_KI for the flight")
    p.add_argument("--json", metavar="FILE", help="write the metric, the flown and the reference paths here")
    p.add_argument("--url", default=DEFAULT_URL, help=f"MAVLink connection (default {DEFAULT_URL})")
    p.add_argument(
        "--timeout",
        type=float,
        default=600.0,
        metavar="S",
        help="wall-clock seconds for the whole run (default 600; the flight is about 60 s of vehicle time)",
    )
    p.add_argument(
        "--altitude-offset",
        type=float,
        default=ALTITUDE_OFFSET_M,
        metavar="M",
        help=f"fly the table this much higher than home (default {ALTITUDE_OFFSET_M:g} m)",
    )
    p.add_argument(
        "--settle",
        type=float,
        default=SETTLE_S,
        metavar="S",
        help=f"hover at the first point before the first leg (default {SETTLE_S:g} s)",
    )
    p.add_argument(
        "--hold",
        type=float,
        default=HOLD_S,
        metavar="S",
        help=f"hold at the last point, scored like the headless run (default {HOLD_S:g} s)",
    )
    p.add_argument(
        "--acceptance",
        type=float,
        default=ACCEPTANCE_M,
        metavar="M",
        help=f"waypoint acceptance radius (default {ACCEPTANCE_M:g} m)",
    )
    p.add_argument(
        "--keep-params",
        action="store_true",
        help="leave TRI_KI and TRI_MIS_REF as set (default: put the old values back)",
    )
    add_signing_argument(p)


def _say(text: str) -> None:
    print(f"fly-paper: {text}", flush=True)


def _check(args) -> str | None:
    for name in ("ki", "timeout", "altitude_offset", "settle", "hold", "acceptance"):
        if not math.isfinite(getattr(args, name)):
            return f"--{name.replace('_', '-')} must be finite"
    if args.timeout <= 0 or args.acceptance <= 0 or args.settle < 0 or args.hold < 0 or args.ki < 0:
        return "--timeout and --acceptance must be > 0; --ki, --settle and --hold >= 0"
    lowest = min(d for _, _, _, d in PAPER_WAYPOINTS)
    highest = max(d for _, _, _, d in PAPER_WAYPOINTS)
    if args.altitude_offset - highest < 1.0:
        return f"--altitude-offset must keep the table 1 m above the ground (>= {1.0 + highest:g} m)"
    if args.altitude_offset - lowest > 100.0:
        return "--altitude-offset too large"
    return None


def run(args) -> int:
    problem = _check(args)
    if problem:
        print(f"fly-paper: error: {problem}", file=sys.stderr)
        return 2
    wall0 = time.monotonic()
    deadline = Deadline(args.timeout)
    result: dict = {
        "ok": False,
        "k_i": args.ki,
        "altitude_offset_m": args.altitude_offset,
        "settle_s": args.settle,
        "hold_s": args.hold,
        "acceptance_m": args.acceptance,
        "url": args.url,
    }
    v = None
    restore: list[tuple[str, float, int]] = []
    code = 1
    try:
        key = signing_key_of(args)
        try:
            v = Vehicle(args.url, timeout=30.0, signing_key=key)
        except Exception as exc:  # noqa: BLE001
            raise GcsError(f"cannot open {args.url}: {exc}") from None
        try:
            hb = v.connect(deadline)
        except GcsError:
            raise GcsError(f"no vehicle heartbeat on {args.url}") from None
        _say(f"connected to system {v.target_system} (mode {mode_name(hb.custom_mode)})")
        if v.armed:
            raise GcsError("the vehicle is armed: land and disarm it first")
        v.wait_healthy(deadline)
        code = _fly(v, args, deadline, result, restore)
    except GcsError as exc:
        result["reason"] = str(exc)
        print(f"fly-paper: failed: {exc}", file=sys.stderr, flush=True)
        code = 1
    except KeyboardInterrupt:
        result["reason"] = "interrupted"
        code = 130
    finally:
        if v is not None:
            for name, value, ptype in restore:
                try:
                    v.param_set(name, value, ptype, timeout=2.0)
                    _say(f"{name} back to {value:g}")
                except GcsError as exc:
                    print(f"fly-paper: warning: could not restore {name}: {exc}", file=sys.stderr)
            v.close()
        result["wall_s"] = round(time.monotonic() - wall0, 2)
        if args.json:
            try:
                Path(args.json).write_text(json.dumps(result, indent=1, allow_nan=True) + "\n")
                _say(f"wrote {args.json}")
            except OSError as exc:
                print(f"fly-paper: failed: cannot write {args.json}: {exc}", file=sys.stderr)
                code = 1
    return code


def _fly(v: Vehicle, args, deadline: Deadline, result: dict, restore: list) -> int:
    # ---- parameters
    old = v.param_value("TRI_KI", 2.0)
    if old is None:
        raise GcsError("the vehicle has no parameter TRI_KI (no PARAM_VALUE for it)")
    _set_param(v, "TRI_KI", args.ki, mavlink.MAV_PARAM_TYPE_REAL32, 1e-6 * max(1.0, abs(args.ki)))
    if not args.keep_params:
        restore.append(("TRI_KI", decode_param(old), mavlink.MAV_PARAM_TYPE_REAL32))
    _say(f"TRI_KI = {args.ki:g}")
    ref = v.param_value("TRI_MIS_REF", 2.0)
    if ref is None:
        print(
            "fly-paper: warning: the vehicle has no TRI_MIS_REF: it flies its own mission reference, not the "
            "paper's linear interpolation",
            file=sys.stderr,
            flush=True,
        )
        result["tri_mis_ref"] = None
    else:
        _set_param(v, "TRI_MIS_REF", 1, ref.param_type, 0.0)
        if not args.keep_params:
            restore.append(("TRI_MIS_REF", decode_param(ref), ref.param_type))
        result["tri_mis_ref"] = 1
        _say("TRI_MIS_REF = 1 (the paper's linear interpolation)")

    # ---- the mission, around home
    home = v.last.get("HOME_POSITION") or v.wait("HOME_POSITION", timeout=deadline.left("HOME_POSITION"))
    home_geo = (home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3)
    att = v.wait("ATTITUDE", timeout=min(5.0, deadline.left("ATTITUDE")))
    yaw_deg = math.degrees(att.yaw)
    items, corners = paper_mission(home_geo, yaw_deg, args.altitude_offset, args.settle, args.hold, args.acceptance)
    result["home"] = {"lat": home_geo[0], "lon": home_geo[1], "alt": home_geo[2], "local": [home.x, home.y, home.z]}
    result["yaw_deg"] = yaw_deg
    result["mission"] = [it.describe() for it in items]
    t_end = PAPER_WAYPOINTS[-1][0] - PAPER_WAYPOINTS[0][0] + args.hold
    _say(
        f"mission: takeoff to {args.altitude_offset:g} m, {len(corners) - 1} legs of "
        f"{SEGMENT_DURATION_S:g} s, hold {args.hold:g} s, land ({len(items)} items)"
    )

    # ---- sampling rates (simulated time)
    interval_us = int(1e6 / SAMPLE_RATE_HZ)
    for msg_id, what in STREAMS.items():
        try:
            ack = v.command(
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us, check=False, timeout=1.0, retries=2
            )
            if ack.result != mavlink.MAV_RESULT_ACCEPTED and msg_id != mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
                print(
                    f"fly-paper: warning: {SAMPLE_RATE_HZ:g} Hz for {what} refused (result {ack.result})",
                    file=sys.stderr,
                )
        except GcsError:
            pass

    # ---- fly
    rec = Recorder(items, corners, first_wp_seq=1)
    client = MissionClient(v)
    res = fly(client, items, timeout=deadline.left("the flight"), say=_say, on_message=rec.feed)
    result["items_reached"] = [
        [s, (t - rec.t0) if (t is not None and rec.t0 is not None) else None] for s, t in rec.reached
    ]
    result["flight"] = res.reason
    result["statustexts"] = res.texts
    if rec.t0 is not None and rec.local:
        try:
            result.update(score(rec, v.last.get("HOME_POSITION"), t_end))
        except GcsError as exc:
            if res.ok:
                raise
            result["score_error"] = str(exc)
    if not res.ok:
        raise GcsError(res.reason)
    if "rms_position_error_after_7s_m" not in result:
        result.update(score(rec, v.last.get("HOME_POSITION"), t_end))
    if not rec.done(t_end):
        last = rec.local[-1][0] - rec.t0 if rec.local else math.nan  # type: ignore[operator]  # samples: t0 set
        raise GcsError(f"the samples end {last:.1f} s into the trajectory, before {t_end:g} s")
    result["ok"] = True
    rms = result["rms_position_error_after_7s_m"]
    jump, at = result.get("target_jump_max_m", 0.0), result.get("target_jump_at_s")
    if jump > 0.05 and at is not None and -1.0 <= at <= t_end:
        print(
            f"fly-paper: warning: the vehicle's reference (POSITION_TARGET_LOCAL_NED) jumped {jump:.2f} m at "
            f"t = {at:.2f} s: its legs do not follow the table in time there",
            file=sys.stderr,
            flush=True,
        )
    extra = ""
    if "rms_tracking_error_after_7s_m" in result:
        extra = f", against the vehicle's own reference {result['rms_tracking_error_after_7s_m']:.4f} m"
    _say(
        f"rms_position_error_after_7s_m = {rms:.4f} m (k_i = {args.ki:g}, {result['samples']} samples, "
        f"start from {result['t0_source']}{extra})"
    )
    print(f"rms_position_error_after_7s_m={rms:.6f}", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="fly-paper", description=__doc__.split("\n\n")[0])
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
