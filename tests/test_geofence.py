"""The geofence: its geometry (autopilot/missions/geofence.py) and, in-process (SimulatedVehicle, ground truth,
no sockets), the commander's GeofenceBreach monitor through the failsafe arbitration: a setpoint
beyond the fence stops before the line with GF_PREDICT (and crosses it without), each GF_ACTION's
mode, which of them the user may leave (PX4's rules), FENCE_STATUS, and a mission or a goto whose
path crosses the fence refused with the item named. docs/safety.md's geofence section.

One vehicle hovers at home at MIS_TAKEOFF_ALT (module fixture); each case flies on from a deep copy.
The fast suite (``-m "not sitl"``) keeps one flight of each kind; the other flights (about 0.2 to 1 s
each) are marked sitl to keep it under its minute, as the suite's rule for flights asks.
"""

from __future__ import annotations

import copy
import math

import pytest

from autopilot.system.command_result import Result
from autopilot.commander.monitors import GEOFENCE
from autopilot.missions.fence_rally import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_VERTEX_EXCLUSION,
    FENCE_POLYGON_VERTEX_INCLUSION,
)
from autopilot.missions.geofence import (
    BREACH_BOUNDARY,
    BREACH_MAXALT,
    Fence,
    Zone,
    braking_distance,
    fence_from_items,
    predicted_position,
    shaped_braking_distance,
)
from autopilot.mavlink.telemetry import Telemetry
from autopilot.missions.mission import FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_WAYPOINT, MissionItem
from autopilot.system.modes import Mode
from autopilot.navigator.offboard import SetpointFrame
from trisitl_foundation.geodesy import ned_to_geodetic
from trisitl.headless import SimulatedVehicle

DT = 0.004
FLIGHT = pytest.mark.sitl  # an in-process flight beyond the fast suite's share (see the docstring)
LINE = 12.0  # m north of home: the fence's north edge in the flights
SQUARE = ((-LINE, -LINE), (LINE, -LINE), (LINE, LINE), (-LINE, LINE))
FAR = 20.0  # m: the north edge of the stopping flights (room to reach MPC_XY_VEL_MAX)
WIDE = ((-FAR, -FAR), (FAR, -FAR), (FAR, FAR), (-FAR, FAR))


# ================================================================= geometry
def test_polygon_and_circle_inclusion_exclusion_and_their_distances():
    square = Zone(True, 0, vertices=SQUARE)
    assert square.signed_distance(0.0, 0.0) == pytest.approx(LINE)
    assert square.signed_distance(LINE + 1.0, 0.0) == pytest.approx(-1.0)
    assert square.signed_distance(LINE + 3.0, LINE + 4.0) == pytest.approx(-5.0)  # to the corner
    disc = Zone(False, 4, centre=(5.0, 0.0), radius=2.0)
    assert disc.signed_distance(5.0, 1.0) == pytest.approx(1.0) and disc.signed_distance(0.0, 0.0) == pytest.approx(
        -3.0
    )
    f = Fence((square, disc))
    assert f.breach((0.0, 0.0, -5.0)) is None and f.margin((0.0, 0.0, -5.0)) == pytest.approx(3.0)
    assert f.breach((5.0, 0.5, -5.0)).what == "inside exclusion circle (fence item 4)"
    assert f.breach((13.0, 0.0, -5.0)).what == "outside inclusion polygon (fence item 0)"
    assert f.margin((13.0, 0.0, -5.0)) == pytest.approx(-1.0)
    # two inclusion zones: inside either is inside (PX4)
    f2 = Fence((square, Zone(True, 4, centre=(20.0, 0.0), radius=9.0)))
    assert f2.breach((18.0, 0.0, 0.0)) is None and f2.breach((0.0, 30.0, 0.0)).what == "outside all 2 inclusion zones"
    # around home: GF_MAX_HOR_DIST, GF_MAX_VER_DIST (height above home only)
    h = Fence((), home=(1.0, 1.0, 0.0), max_hor=10.0, max_ver=20.0)
    assert h.breach((1.0, 11.5, -5.0)).what == "beyond GF_MAX_HOR_DIST 10 m"
    assert h.breach((1.0, 1.0, -20.5)).kind == BREACH_MAXALT and h.breach((1.0, 1.0, 30.0)) is None
    assert not Fence((), home=None, max_hor=10.0).enabled  # no home: nothing to measure from


def test_a_path_breaches_where_a_point_on_it_does():
    square = Zone(True, 0, vertices=SQUARE)
    disc = Zone(False, 4, centre=(0.0, 5.0), radius=1.0)
    f = Fence((square, disc))
    assert f.path_breach((-5.0, 0.0, -3.0), (5.0, 0.0, -3.0)) is None
    assert f.path_breach((-5.0, 5.0, -3.0), (5.0, 5.0, -3.0)).what == "inside exclusion circle (fence item 4)"
    assert f.path_breach((-5.0, 5.9, -3.0), (5.0, 5.9, -3.0)) is not None  # grazes the disc, both ends outside it
    assert f.path_breach((-5.0, 6.1, -3.0), (5.0, 6.1, -3.0)) is None
    assert f.path_breach((0.0, 0.0, -3.0), (0.0, 30.0, -3.0)) is not None  # leaves the square
    # a non-convex inclusion (a U): both ends inside, the straight line between them is not
    u = Fence((Zone(True, 0, vertices=((0, 0), (10, 0), (10, 10), (0, 10), (0, 7), (8, 7), (8, 3), (0, 3))),))
    assert u.breach((1.0, 1.0, 0.0)) is None and u.breach((1.0, 9.0, 0.0)) is None
    assert u.path_breach((1.0, 1.0, 0.0), (1.0, 9.0, 0.0)) is not None
    assert u.path_breach((1.0, 1.0, 0.0), (9.0, 1.0, 0.0)) is None


def test_braking_distance_is_px4s():
    """v (v / 2a + a / j): at 5 m/s with MPC_ACC_HOR 2 and MPC_JERK_MAX 8, 5 (1.25 + 0.25) = 7.5 m."""
    assert braking_distance(5.0, 2.0, 8.0) == pytest.approx(7.5)
    n, e, d = predicted_position((1.0, 2.0, -3.0), (3.0, 4.0, -1.0), 2.0, 2.0, 8.0)
    assert (n, e) == pytest.approx((1.0 + 0.6 * 7.5, 2.0 + 0.8 * 7.5))
    assert d == pytest.approx(-3.0 - braking_distance(1.0, 2.0, 8.0))
    assert predicted_position((1.0, 2.0, -3.0), (0.0, 0.0, 0.0), 2.0, 2.0, 8.0) == (1.0, 2.0, -3.0)
    # the lead (the next look's distance) and the shaped reference's stop (Return, Land): v^2 / 2a + 2 v / omega
    assert predicted_position((0.0, 0.0, 0.0), (5.0, 0.0, 0.0), 2.0, 2.0, 8.0, lead=0.02)[0] == pytest.approx(7.6)
    assert shaped_braking_distance(5.0, 2.0, 4.0) == pytest.approx(8.75)
    assert predicted_position((0.0, 0.0, 0.0), (5.0, 0.0, 0.0), 2.0, 2.0, 8.0, omega=4.0)[0] == pytest.approx(8.75)
    # a speed still growing at 2 m/s^2: its ramp to zero first (0.25 s, +0.25 m/s)
    assert braking_distance(5.0, 2.0, 8.0, a0=2.0) == pytest.approx(5 * 0.25 + 8 / 192 + 5.25 * (5.25 / 4 + 0.25))


# ============================================================== in flight
def fence_items(origin, zones) -> list[MissionItem]:
    """Fence items for zones given in local NED: (command, [(n, e), ...]) polygons and
    (command, (n, e), radius) circles."""
    items = []
    for z in zones:
        cmd = z[0]
        if cmd in (FENCE_POLYGON_VERTEX_INCLUSION, FENCE_POLYGON_VERTEX_EXCLUSION):
            pts, radius = z[1], float(len(z[1]))
        else:
            pts, radius = [z[1]], z[2]
        for n, e in pts:
            lat, lon, _ = ned_to_geodetic(origin, n, e, 0.0)
            items.append(
                MissionItem(
                    len(items),
                    FRAME_GLOBAL_INT,
                    cmd,
                    0,
                    1,
                    radius,
                    0,
                    0,
                    0,
                    int(round(lat * 1e7)),
                    int(round(lon * 1e7)),
                    0.0,
                )
            )
    return items


@pytest.fixture(scope="module")
def hovering(hover_snapshot):
    v = copy.deepcopy(hover_snapshot)  # the session's take-off (conftest.py)
    v.events.clear()
    return v


def fly(hovering, zones=((FENCE_POLYGON_VERTEX_INCLUSION, SQUARE),), **params) -> SimulatedVehicle:
    v = copy.deepcopy(hovering)
    for name, value in params.items():
        v.params.set(name, value)
    v.commander.fence.replace(fence_items(v.commander.origin, zones))
    return v


def offboard_to(v, target, seconds: float, watch=None):
    """Offboard position setpoints at ``target`` every step for ``seconds``; ``watch(v)`` each step."""
    c = v.commander

    def each(s):
        c.nav_commands.offboard_setpoint(SetpointFrame.LOCAL_NED, target, None, None, 0.0, None)
        if watch is not None:
            watch(s)

    each(v)
    assert c.set_mode(Mode.OFFBOARD).ok
    v.run(seconds, each)


class Track:
    """The fence margin of the truth each step (how far inside; negative: beyond the line by that
    much), the speed when the commander acted."""

    def __init__(self, v):
        self.fence = v.commander.current_fence()
        self.worst = math.inf
        self.speed_at_action = self.acted_at = None

    def __call__(self, v):
        s = v.plant.state
        self.worst = min(self.worst, self.fence.margin(s.position))
        if self.speed_at_action is None and v.commander.failsafe == GEOFENCE:
            self.speed_at_action = math.hypot(s.velocity[0], s.velocity[1])
            self.acted_at = v.commander.time


# MPC_XY_VEL_MAX: the speed when the commander acted (at 8 m/s still accelerating); measured, how far inside
# the line the vehicle stayed: 0.36, 0.66 and 0.84 m
SPEEDS = {3.0: 3.0, 5.0: 5.0, 8.0: 5.71}


def stop_at_the_line(hovering, vel_max: float, **params):
    v = fly(hovering, zones=((FENCE_POLYGON_VERTEX_INCLUSION, WIDE),), MPC_XY_VEL_MAX=vel_max, **params)
    track = Track(v)
    offboard_to(v, (FAR + 30.0, 0.0, -2.5), FAR / vel_max + 4.5, track)
    return v, track


@pytest.mark.parametrize("vel_max", [pytest.param(3.0, marks=FLIGHT), 5.0, pytest.param(8.0, marks=FLIGHT)])
def test_a_setpoint_beyond_the_fence_stops_before_the_line(hovering, vel_max):
    """GF_PREDICT 1 (PX4's default), GF_ACTION 2 (Hold, the default): a setpoint 30 m beyond the north
    edge at MPC_XY_VEL_MAX; the breach is predicted, Hold brakes and the vehicle stops inside, by
    less than a metre: the braking distance's ramp term, v a / j, is about twice the ramp flown
    (v a / 2j = 0.125 v here), the look every 0.02 s adds up to 0.02 v. FENCE_STATUS: one breach,
    BOUNDARY, at the plant time the commander acted, over now."""
    v, track = stop_at_the_line(hovering, vel_max)
    c = v.commander
    assert c.mode is Mode.HOLD and c.armed
    speed = track.speed_at_action
    assert speed == pytest.approx(SPEEDS[vel_max], abs=0.1)
    assert 0.0 < track.worst < (0.125 + 0.02) * speed + 0.1
    assert any(t.startswith("Geofence breach predicted: outside inclusion polygon (fence item 0)") for t in v.texts())
    assert "Failsafe: geofence, holding" in v.texts() and "Geofence breach cleared" in v.texts()
    assert v.plant.state.position[0] < FAR and math.hypot(*v.plant.state.velocity[:2]) < 0.05
    m = Telemetry(v.stack, 1).status.fence_status()
    assert (m.breach_status, m.breach_count, m.breach_type) == (0, 1, BREACH_BOUNDARY)
    assert m.breach_time == int(track.acted_at * 1000)  # ms of plant time


@FLIGHT
@pytest.mark.parametrize("action,mode", [(3, Mode.RTL), (5, Mode.LAND)])
def test_return_and_land_stop_before_the_line_too(hovering, action, mode):
    """Return and Land brake on the shaped reference (a longer stop than Hold's: v^2 / 2a + 2 v / omega),
    and the prediction takes that one for them: measured 0.17 m (Return) and 0.04 m (Land) inside at
    5 m/s; without it they crossed by 1.0 and 1.15 m."""
    v, track = stop_at_the_line(hovering, 5.0, GF_ACTION=action)
    assert v.commander.mode is mode and 0.0 < track.worst < 0.5


@FLIGHT
def test_without_prediction_the_line_is_crossed(hovering):
    """GF_PREDICT 0: the breach is the position's; braking starts at the line and ends its braking
    distance beyond it (measured 6.94 m at 5 m/s; up to 0.1 m either way with where the 0.02 s
    looks fall)."""
    v, track = stop_at_the_line(hovering, 5.0, GF_PREDICT=0)
    assert v.commander.mode is Mode.HOLD
    assert track.speed_at_action == pytest.approx(5.0, abs=0.1)
    assert track.worst == pytest.approx(-6.94, abs=0.15)
    assert any(t.startswith("Geofence breached: outside inclusion polygon") for t in v.texts())


def test_a_goto_under_way_is_stopped_by_the_hold(hovering):
    """A goto 10 m north flown in Hold, then a fence uploaded whose edge is 6 m north: Hold in Hold
    enters Hold afresh, so the goto brakes and the vehicle stops before the line."""
    v = fly(hovering, zones=())
    c = v.commander
    assert c.nav_commands.reposition((10.0, 0.0, -2.5), None, None).ok
    v.run(1.0)
    c.fence.replace(fence_items(c.origin, [(FENCE_POLYGON_VERTEX_INCLUSION, ((-6, -6), (6, -6), (6, 6), (-6, 6)))]))
    track = Track(v)
    v.run(4.0, track)
    assert c.mode is Mode.HOLD and "Failsafe: geofence, holding" in v.texts()
    assert 0.0 < track.worst < 1.0 and v.plant.state.position[0] < 6.0  # measured 0.35 m inside at 2.91 m/s


@FLIGHT
def test_a_climb_stops_below_gf_max_ver_dist(hovering):
    """GF_MAX_VER_DIST 6 m, an offboard setpoint 20 m above home: the climb's breach is predicted
    (MPC_ACC_VERT, MPC_JERK_MAX), Hold stops it below the limit; FENCE_STATUS says MAXALT."""
    v = fly(hovering, zones=(), GF_MAX_VER_DIST=6.0)
    track = Track(v)
    offboard_to(v, (0.0, 0.0, -20.0), 8.0, track)
    assert v.commander.mode is Mode.HOLD
    assert 0.0 < track.worst < 1.0  # measured 0.25 m below, climbing at 1.99 m/s (MPC_Z_VEL_MAX_UP 2)
    assert Telemetry(v.stack, 1).status.fence_status().breach_type == BREACH_MAXALT
    assert any(t.startswith("Geofence breach predicted: above GF_MAX_VER_DIST 6 m") for t in v.texts())


GF_ACTION_MODES = [
    pytest.param(0, Mode.OFFBOARD, marks=FLIGHT),
    pytest.param(1, Mode.OFFBOARD, marks=FLIGHT),
    (2, Mode.HOLD),
    pytest.param(3, Mode.RTL, marks=FLIGHT),
    (4, None),
    pytest.param(5, Mode.LAND, marks=FLIGHT),
]


@pytest.mark.parametrize("action,mode", GF_ACTION_MODES)
def test_each_gf_action(hovering, action, mode):
    """GF_MAX_HOR_DIST 4 m, a setpoint 20 m away: none and warning keep Offboard (warning says so),
    Hold, Return, Land, and Terminate stops the motors."""
    v = fly(hovering, zones=(), GF_MAX_HOR_DIST=4.0, GF_ACTION=action)
    offboard_to(v, (20.0, 0.0, -2.5), 2.0)
    c = v.commander
    if mode is None:
        assert not c.armed and not v.stack.output.armed
    else:
        assert c.mode is mode and c.armed
    said = v.texts()
    assert any(t.startswith("Geofence breach predicted: beyond GF_MAX_HOR_DIST 4 m") for t in said) is (action != 0)
    assert ("Failsafe: geofence, warning only" in said) is (action == 1)
    assert c.geofence.count == 1  # one breach, acted on once


@FLIGHT
@pytest.mark.parametrize("action,mode", [(2, Mode.HOLD), (3, Mode.RTL), (5, Mode.LAND)])
def test_the_user_may_leave_hold_return_and_land(hovering, action, mode):
    """PX4 lets the user switch out of the geofence's Hold, Return and Land while the breach lasts
    ("ensure the user can escape again"); the breach does not take over again until it clears."""
    v = fly(hovering, zones=(), GF_MAX_HOR_DIST=4.0, GF_ACTION=action, GF_PREDICT=0)
    offboard_to(v, (20.0, 0.0, -2.5), 3.0)
    c = v.commander
    assert c.mode is mode and c.failsafe == GEOFENCE and c.geofence.breach is not None
    assert c.set_mode(Mode.POSCTL).ok
    v.run(1.0)
    assert c.mode is Mode.POSCTL and c.geofence.breach is not None


def test_terminate_cannot_be_overridden(hovering):
    """GF_ACTION 4: PX4's UserTakeoverAllowed::Never, so the arbiter acts on it again whenever the
    vehicle does not do what it calls for (the motors have stopped, in any case)."""
    v = fly(hovering, zones=(), GF_MAX_HOR_DIST=4.0, GF_ACTION=4)
    offboard_to(v, (20.0, 0.0, -2.5), 2.0)
    c = v.commander
    assert not c.armed and "Failsafe: geofence, motors stopped" in v.texts()
    terminate = c.geofence._condition
    assert not terminate.user_can_override
    c.failsafes.update([terminate], lambda a: True)
    assert c.failsafes.update([terminate], lambda a: False) is terminate


def waypoints(origin, points, alt=2.5) -> list[MissionItem]:
    out = []
    for k, (n, e) in enumerate(points):
        lat, lon, _ = ned_to_geodetic(origin, n, e, 0.0)
        out.append(
            MissionItem(
                k,
                FRAME_GLOBAL_RELATIVE_ALT_INT,
                NAV_WAYPOINT,
                int(k == 0),
                1,
                0,
                0.5,
                0,
                math.nan,
                int(round(lat * 1e7)),
                int(round(lon * 1e7)),
                alt,
            )
        )
    return out


def test_a_mission_crossing_the_fence_is_refused_naming_the_item(hovering):
    v = fly(hovering, zones=((FENCE_POLYGON_VERTEX_INCLUSION, SQUARE), (FENCE_CIRCLE_EXCLUSION, (5.0, 5.0), 1.5)))
    c = v.commander
    c.mission.store.replace(waypoints(c.origin, [(5.0, 0.0), (5.0, 10.0), (0.0, 10.0)]))
    r = c.set_mode(Mode.MISSION)
    assert r.result is Result.DENIED
    assert r.reason == "Mission denied: Geofence breach on path to waypoint 2 (inside exclusion circle (fence item 4))"
    c.mission.store.replace(waypoints(c.origin, [(5.0, 0.0), (10.0, 0.0), (10.0, 20.0)]))
    r = c.set_mode(Mode.MISSION)
    assert r.reason == (
        "Mission denied: Geofence breach on path to waypoint 3 (outside inclusion polygon (fence item 0))"
    )
    c.mission.store.replace(waypoints(c.origin, [(5.0, 0.0), (5.0, -10.0)], alt=30.0))
    v.params.set("GF_MAX_VER_DIST", 20.0)
    assert (
        c.set_mode(Mode.MISSION).reason
        == "Mission denied: Geofence violation for waypoint 1 (above GF_MAX_VER_DIST 20 m)"
    )
    c.mission.store.replace(waypoints(c.origin, [(5.0, 0.0), (5.0, -10.0)]))
    assert c.set_mode(Mode.MISSION).ok
    # a goto too: PX4 refuses one outside the fence; here one whose straight path leaves it
    assert c.set_mode(Mode.HOLD).ok
    r = c.nav_commands.reposition((0.0, 20.0, -2.5), None, None)
    assert r.result is Result.DENIED and "Reposition denied: the leg to the target crosses the geofence" in r.reason


def test_a_zone_home_is_not_in_is_ignored_as_px4_does(airframe):
    """PX4's ``Geofence::_updateFence``: a zone that does not let home be where it is (an inclusion zone
    home is outside of, an exclusion zone home is inside) is left out, with "Geofence invalid, doesn't
    contain Home position"; so the vehicle at home is inside what remains and may arm."""
    v = SimulatedVehicle(airframe)
    v.run(0.2)
    c = v.commander
    c.fence.replace(
        fence_items(
            c.origin,
            [
                (FENCE_CIRCLE_INCLUSION, (30.0, 0.0), 10.0),
                (FENCE_CIRCLE_EXCLUSION, (0.0, 0.0), 5.0),
                (FENCE_CIRCLE_EXCLUSION, (0.0, 20.0), 5.0),
            ],
        )
    )
    c.plans.fence_replaced()
    v.run(0.05)
    texts = v.texts()
    assert (
        "Geofence invalid, doesn't contain Home position: inclusion circle (fence item 0) ignored" in texts
        and "Geofence invalid, doesn't contain Home position: exclusion circle (fence item 1) ignored" in texts
    )
    assert [z.seq for z in c.current_fence().zones] == [2]  # the exclusion circle away from home is kept
    assert c.arm().ok


def test_fence_items_in_local_ned():
    """fence_from_items: polygons of param1 vertices and circles of radius param1, around the origin."""
    origin = (47.397742, 8.545594, 488.0)
    items = fence_items(
        origin,
        [
            (FENCE_POLYGON_VERTEX_EXCLUSION, ((1.0, 1.0), (3.0, 1.0), (2.0, 3.0))),
            (FENCE_CIRCLE_INCLUSION, (10.0, -5.0), 50.0),
        ],
    )
    f = fence_from_items(items, origin, None)
    poly, circle = f.zones
    assert not poly.inclusion and poly.seq == 0 and len(poly.vertices) == 3
    assert poly.vertices[2] == pytest.approx((2.0, 3.0), abs=0.02)  # degE7: ~1 cm
    assert circle.inclusion and circle.seq == 3 and circle.radius == 50.0
    assert circle.centre == pytest.approx((10.0, -5.0), abs=0.02)


# =========================================================== over the wire
def upload(v, mission_type: int, rows) -> None:
    """Plain pymavlink: MISSION_COUNT, a MISSION_ITEM_INT for each MISSION_REQUEST_INT, the ACK.
    ``rows``: (frame, command, param1, lat degE7, lon degE7, z)."""
    from gcs_scripts.vehicle import mavlink

    mav = v.master.mav
    mav.mission_count_send(v.target_system, 1, len(rows), mission_type)
    for _ in rows:
        req = v.wait("MISSION_REQUEST_INT", lambda m: m.mission_type == mission_type, timeout=10)
        frame, command, p1, lat, lon, z = rows[req.seq]
        mav.mission_item_int_send(
            v.target_system,
            1,
            req.seq,
            frame,
            command,
            int(req.seq == 0),
            1,
            p1,
            0,
            0,
            math.nan,
            lat,
            lon,
            z,
            mission_type,
        )
    ack = v.wait("MISSION_ACK", lambda m: m.mission_type == mission_type, timeout=10)
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED


@pytest.mark.sitl
def test_sitl_fence_uploaded_with_pymavlink_is_breached(sitl):
    """The pair over UDP: an inclusion circle of 10 m around home uploaded as the FENCE mission type
    with plain pymavlink messages; a mission leaving it refused at MISSION_START (DENIED, the item
    named); FENCE_STATUS asked for at 5 Hz (SET_MESSAGE_INTERVAL); an offboard setpoint 30 m away:
    the breach is predicted, the vehicle holds inside the circle (on its own estimate,
    LOCAL_POSITION_NED), says so, and FENCE_STATUS counts the breach."""
    from gcs_scripts.vehicle import Deadline, mavlink, px4_custom_mode

    v = sitl.vehicle
    home = v.wait("HOME_POSITION", timeout=30)
    radius = 10.0
    upload(
        v,
        mavlink.MAV_MISSION_TYPE_FENCE,
        [
            (
                mavlink.MAV_FRAME_GLOBAL_INT,
                mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                radius,
                home.latitude,
                home.longitude,
                0.0,
            )
        ],
    )
    north_15m = home.latitude + int(15.0 / 111_195.0 * 1e7)
    wp = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, 0.0
    upload(
        v,
        mavlink.MAV_MISSION_TYPE_MISSION,
        [(*wp, home.latitude, home.longitude, 3.0), (*wp, north_15m, home.longitude, 3.0)],
    )
    ack = v.command(mavlink.MAV_CMD_MISSION_START, check=False)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    v.pump(0.3)
    assert "Geofence breach on path to waypoint 2" in v.statustexts  # PX4's, when the mission is checked
    assert (
        "Mission denied: Geofence breach on path to waypoint 2 (outside inclusion circle (fence item 0))"
        in v.statustexts
    )
    v.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_FENCE_STATUS, 200000)
    status = v.wait("FENCE_STATUS", timeout=10)
    assert (status.breach_status, status.breach_count) == (0, 0)

    v.set_mode("HOLD")
    v.arm()
    v.takeoff()
    v.wait_takeoff(timeout=60)
    v.wait_mode("HOLD", timeout=30)
    alt = -v.wait("LOCAL_POSITION_NED").z
    loiter = px4_custom_mode("AUTO_LOITER")
    for _ in range(5):
        v.send_position_ned(30.0, 0.0, -alt)
        v.pump(0.02)
    v.set_mode("OFFBOARD")
    farthest, held, stamps, t_ms = 0.0, None, [], []
    deadline = Deadline(60)
    while held is None or len(stamps) < 2:  # then two FENCE_STATUS more: the vehicle at rest in Hold
        deadline.left("the geofence's Hold")
        if held is None:
            v.send_position_ned(30.0, 0.0, -alt)
        m = v.recv(["LOCAL_POSITION_NED", "HEARTBEAT", "FENCE_STATUS"], 0.05)
        if m is None:
            continue
        if m.get_type() == "LOCAL_POSITION_NED":
            farthest = max(farthest, math.hypot(m.x, m.y))
            t_ms.append(m.time_boot_ms)
        elif (
            m.get_type() == "HEARTBEAT" and m.custom_mode == loiter and m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        ):
            held = held or m
        elif m.get_type() == "FENCE_STATUS" and held is not None:
            stamps.append(m)
    v.pump(3.0)  # braked and still
    m = v.wait("LOCAL_POSITION_NED")
    farthest = max(farthest, math.hypot(m.x, m.y))
    assert farthest < radius  # stopped inside the circle: measured 9.46 and 9.49 m in two runs (EKF estimate)
    assert any(
        t.startswith("Geofence breach predicted: outside inclusion circle (fence item 0)") for t in v.statustexts
    )
    assert "Failsafe: geofence, holding" in v.statustexts
    last = v.wait("FENCE_STATUS", timeout=10)
    assert (last.breach_count, last.breach_type) == (1, mavlink.FENCE_BREACH_BOUNDARY)
    assert t_ms[0] < last.breach_time <= t_ms[-1]  # ms since boot on the plant clock, while flying out
    v.land()
    v.wait_disarmed(timeout=90)
