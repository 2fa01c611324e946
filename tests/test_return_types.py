"""Return types (PX4's RTL_TYPE 0-6), the return altitude (RTL_CONE_ANG, RTL_MIN_DIST), RTL_DESCEND_ALT and
RTL_LAND_DELAY, and the direct return round the geofence (PX4's test_return_direct_with_geofence_obstruction,
its mission and fence), flown in-process on SimulatedVehicle through the flight stack: where each lands,
the path it takes, the peak tilt of each new path within MPC_TILTMAX_AIR."""

from __future__ import annotations

import copy
import math

import pytest

from autopilot.missions.fence_rally import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_POLYGON_VERTEX_EXCLUSION,
    FENCE_POLYGON_VERTEX_INCLUSION,
    RALLY_POINT,
)
from autopilot.missions.geofence import Fence, Zone
from autopilot.missions.geofence_avoidance import avoidance_path, offset_polygon
from autopilot.missions.mission import (
    FRAME_GLOBAL_INT,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_LOCAL_NED,
    FRAME_MISSION,
    NAV_LAND,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
)
from autopilot.system.modes import Mode
from autopilot.navigator.return_types import ReturnContext, RETURN_TYPES, return_altitude
from autopilot.system.params import ParamStore
from test_mission_protocol import Link
from test_no_flip import Watch
from trisitl_foundation.geodesy import ned_to_geodetic
from trisitl_foundation.mavlink_io import mavlink

RALLY, FENCE = mavlink.MAV_MISSION_TYPE_RALLY, mavlink.MAV_MISSION_TYPE_FENCE
L = FRAME_LOCAL_NED
# the test mission (local NED, m): a square 5 m up, its landing 40 m east of home
SQUARE = [
    (L, NAV_TAKEOFF, 0, 0, 0, math.nan, 0.0, 0.0, -5.0),
    (L, NAV_WAYPOINT, 0, 0, 0, math.nan, 30.0, 0.0, -5.0),
    (L, NAV_WAYPOINT, 0, 0, 0, math.nan, 30.0, 30.0, -5.0),
    (L, NAV_WAYPOINT, 0, 0, 0, math.nan, 0.0, 30.0, -5.0),
    (L, NAV_LAND, 0, 0, 0, math.nan, 0.0, 40.0, 0.0),
]
SQUARE_NO_LANDING = SQUARE[:4] + [(FRAME_MISSION, NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0)]


# ------------------------------------------------------------------ pure: the rules of each type
def test_return_altitude_is_pxs_cone():
    """PX4's computeReturnAltitude (multicopter): RTL_RETURN_ALT (30) above the destination beyond RTL_MIN_DIST
    (10 m); within it the 45-degree cone, at least 2 NAV_ACC_RAD (2 m); within NAV_ACC_RAD twice the distance;
    never below the vehicle; RTL_CONE_ANG 0: always RTL_RETURN_ALT."""
    p = ParamStore(1.0)
    dest = (0.0, 0.0, 0.0)
    assert return_altitude((50.0, 0.0, -2.0), dest, p) == pytest.approx(-30.0)
    assert return_altitude((6.0, 0.0, -2.0), dest, p) == pytest.approx(-6.0)  # 6 m / tan 45
    assert return_altitude((1.5, 0.0, -0.5), dest, p) == pytest.approx(-2.0)  # the 2 NAV_ACC_RAD floor
    assert return_altitude((0.4, 0.0, -0.2), dest, p) == pytest.approx(-0.8)  # 2 x 0.4 m
    assert return_altitude((6.0, 0.0, -40.0), dest, p) == pytest.approx(-40.0)  # higher already: stays
    assert return_altitude((6.0, 0.0, -2.0), (0.0, 0.0, -10.0), p) == pytest.approx(-16.0)  # above the destination
    p.set("RTL_CONE_ANG", 0)
    assert return_altitude((6.0, 0.0, -2.0), dest, p) == pytest.approx(-30.0)


HOME = (0.0, 0.0, 0.0)
LANDING = (4, (0.0, 40.0, 0.0))
ITEMS = ((0, (0.0, 0.0, -5.0)), (1, (30.0, 0.0, -5.0)), (2, (30.0, 30.0, -5.0)), (3, (0.0, 30.0, -5.0)))


@pytest.mark.parametrize(
    "rtl_type, here, rally, landing, expected",
    [
        (0, (5.0, 5.0, -5.0), (), LANDING, "home"),  # type 0 never takes the mission landing
        (0, (0.0, 30.0, -5.0), ((0.0, 25.0, 0.0),), LANDING, "rally point 0"),
        (0, (0.0, 10.0, -5.0), ((0.0, 8.0, 0.0),), None, "home"),  # a rally point within 10 m of home is home's
        (1, (5.0, 5.0, -5.0), (), LANDING, "mission landing"),  # home only without landing or rally points
        (1, (5.0, 5.0, -5.0), (), None, "home"),
        (1, (5.0, 5.0, -5.0), ((-20.0, 0.0, 0.0),), LANDING, "rally point 0"),
        (3, (5.0, 5.0, -5.0), (), LANDING, "home"),
        (3, (5.0, 35.0, -5.0), (), LANDING, "mission landing"),
        (3, (5.0, 35.0, -5.0), ((5.0, 30.0, 0.0),), LANDING, "rally point 0"),
        (3, (0.0, 1.5, -5.0), (), ((4, (0.0, 0.0, 0.0))), "home"),  # not 2 m closer: home kept
        (5, (0.0, 0.0, -5.0), ((-20.0, 0.0, 0.0),), LANDING, "rally point 0"),  # home not considered
        (5, (7.0, 3.0, -5.0), (), LANDING, "current position"),  # no rally point: land where it is
        (6, (0.0, 10.0, -5.0), ((0.0, 8.0, 0.0),), None, "rally point 0"),  # no battery time: closest, near home too
        (6, (50.0, 0.0, -5.0), ((0.0, 8.0, 0.0),), None, "home"),
    ],
)
def test_direct_types_choose_pxs_destination(rtl_type, here, rally, landing, expected):
    plan = RETURN_TYPES[rtl_type](ReturnContext(here, HOME, rally, landing, ITEMS, 2, False))
    assert plan.kind == "direct" and plan.name == expected
    if expected == "current position":
        assert plan.destination == here


def test_mission_types_choose_pxs_path():
    """Type 2: forward from the current item to the landing (entered from the mission), else from the closest
    item; without a landing, the mission reversed from the closest item, then home. Type 4: forward when fewer
    items lie ahead of the current one than behind it (PX4's reverseIsFurther), else reversed."""
    fwd = RETURN_TYPES[2](ReturnContext((29.0, 10.0, -5.0), HOME, (), LANDING, ITEMS, 2, True))
    assert fwd.kind == "mission" and fwd.destination == LANDING[1]
    assert fwd.path == ((30.0, 30.0, -5.0), (0.0, 30.0, -5.0))
    from_hold = RETURN_TYPES[2](ReturnContext((1.0, 29.0, -5.0), HOME, (), LANDING, ITEMS, 0, False))
    assert from_hold.path == ((0.0, 30.0, -5.0),)  # the closest item
    rev = RETURN_TYPES[2](ReturnContext((29.0, 10.0, -5.0), HOME, (), None, ITEMS, 2, True))
    assert rev.kind == "reverse" and rev.destination == HOME
    assert rev.path == ((30.0, 0.0, -5.0), (0.0, 0.0, -5.0))  # closest: item 1, then back to the takeoff
    assert RETURN_TYPES[2](ReturnContext((29.0, 10.0, -5.0), HOME)).kind == "direct"  # no mission: home
    assert RETURN_TYPES[4](ReturnContext((29.0, 10.0, -5.0), HOME, (), LANDING, ITEMS, 2, True)).kind == "reverse"
    assert RETURN_TYPES[4](ReturnContext((15.0, 30.0, -5.0), HOME, (), LANDING, ITEMS, 3, True)).kind == "mission"


def test_avoidance_path_rounds_an_exclusion_and_keeps_the_margin():
    """A 20 x 20 m exclusion square across the straight line: the path goes round one of its corners, 2 m out."""
    square = ((-10.0, 10.0), (10.0, 10.0), (10.0, 30.0), (-10.0, 30.0))
    zones = (Zone(False, 0, vertices=square),)
    path = avoidance_path(zones, (0.0, 0.0), (0.0, 40.0), 2.0)
    assert path is not None and len(path) == 2
    assert all(abs(abs(n) - 12.0) < 1e-9 for n, _ in path) and {e for _, e in path} == {8.0, 32.0}
    fence = Fence(zones)
    legs = [(0.0, 0.0)] + path + [(0.0, 40.0)]
    assert all(fence.path_breach((*a, 0.0), (*b, 0.0)) is None for a, b in zip(legs, legs[1:]))
    assert avoidance_path(zones, (0.0, 0.0), (20.0, 0.0), 2.0) == []  # clear: straight
    assert offset_polygon(square, 2.0, True)[0] == pytest.approx((-12.0, 8.0))


# ------------------------------------------------------------------ flights through the flight stack
class Track:
    """Called before every plant step: the path flown (every 0.1 s), the peak tilt (test_no_flip's Watch),
    and the fence breaches of the truth."""

    def __init__(self, fence: Fence | None = None):
        self.watch, self.fence = Watch(), fence
        self.points: list[tuple] = []
        self.breaches: list[tuple] = []
        self._n = 0

    def __call__(self, v) -> None:
        self.watch(v)
        self._n += 1
        if self._n % 25 == 0:
            p = v.plant.state.position
            self.points.append((v.plant.time, p))
            if self.fence is not None and self.fence.breach(p) is not None:
                self.breaches.append(p)

    def passed(self, n: float, e: float, within: float = 1.0) -> bool:
        return any(math.hypot(p[0] - n, p[1] - e) < within for _, p in self.points)


def _configure(v, rtl_type: int, mission=None, rally=(), **params):
    """``v`` (its origin set) with RTL_TYPE, ``params``, the mission and the rally points (NED, m) stored."""
    link = Link(None, vehicle=v)
    v.params.set("RTL_TYPE", rtl_type)
    for name, value in params.items():
        v.params.set(name, value)
    if mission:
        link.upload(mission)
    if rally:
        c = v.commander
        rows = []
        for n, e in rally:
            lat, lon, _ = ned_to_geodetic(c.origin, n, e, 0.0)
            rows.append(
                (FRAME_GLOBAL_RELATIVE_ALT_INT, RALLY_POINT, 0, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), 0.0)
            )
        link.upload(rows, mission_type=RALLY)
    return v


def _link(airframe, rtl_type: int, mission=None, rally=(), **params) -> Link:
    link = Link(airframe)
    link.v.run(0.3)  # the origin (the rally points' reference) set
    _configure(link.v, rtl_type, mission, rally, **params)
    return link


@pytest.fixture(scope="module")
def hovering_at(airframe):
    """``hovering_at(n, e, d)``: a copy of Link's vehicle (RTL_RETURN_ALT 5 m) taken off over home and held at
    (n, e, d), flown there once for the module. A test stores its RTL_TYPE, Return parameters, mission and
    rally points on its copy (_configure): Return reads them when it plans, so the flight there is the same."""
    over_home = Link(airframe).v
    over_home.run(0.3)  # the origin set
    over_home.run(0.3)
    c = over_home.commander
    assert c.arm().ok and c.nav_commands.takeoff().ok
    over_home.run(5.0)
    held = {}

    def at(n: float, e: float, d: float = -5.0):
        if (n, e, d) not in held:
            v = copy.deepcopy(over_home)
            assert v.commander.nav_commands.reposition((n, e, d), None, None).ok
            end = v.plant.time + 40.0
            while math.dist(v.plant.state.position, (n, e, d)) > 0.2 and v.plant.time < end:
                v.run(0.5)
            assert math.dist(v.plant.state.position, (n, e, d)) < 0.2
            held[(n, e, d)] = v
        return copy.deepcopy(held[(n, e, d)])

    return at


def _return(v, track: Track, seconds: float = 200.0):
    c = v.commander
    assert c.set_mode(Mode.RTL).ok
    end = v.plant.time + seconds
    while c.armed and v.plant.time < end:
        v.run(0.5, track)
    assert not c.armed, v.texts()[-6:]
    assert track.watch.tilt < v.params["MPC_TILTMAX_AIR"], track.watch.summary()
    return v.plant.state.position


@pytest.mark.parametrize(
    "rtl_type, start, landed_at, text",
    [
        (0, (5.0, 30.0), (0.0, 0.0), "Landing at home"),  # home: type 0 never takes the mission landing
        (1, (5.0, 5.0), (0.0, 40.0), "Landing at mission landing"),  # the landing, though home is closer
        (3, (5.0, 5.0), (0.0, 0.0), "Landing at home"),
        (3, (5.0, 30.0), (0.0, 40.0), "Landing at mission landing"),  # the closer of the two
    ],
)
def test_direct_returns_land_where_px4_lands(hovering_at, rtl_type, start, landed_at, text):
    """The square mission stored (not flown), the vehicle held at ``start``, Return: it lands at home or at the
    mission's landing, 40 m east, as RTL_TYPE says."""
    v = _configure(hovering_at(*start), rtl_type, SQUARE)
    p = _return(v, Track())
    assert math.hypot(p[0] - landed_at[0], p[1] - landed_at[1]) < 0.3, p
    assert text in v.texts()


@pytest.mark.parametrize(
    "rally, landed_at, text",
    [(((-20.0, 0.0),), (-20.0, 0.0), "Landing at rally point 0"), ((), (7.0, 3.0), "Landing at current position")],
)
def test_rally_only_return_ignores_home(hovering_at, rally, landed_at, text):
    """RTL_TYPE 5 over home (7 m north, 3 m east): to the rally point 20 m south though home is closer; without
    one it lands where it is."""
    v = _configure(hovering_at(7.0, 3.0), 5, rally=rally)
    p = _return(v, Track())
    assert math.hypot(p[0] - landed_at[0], p[1] - landed_at[1]) < 0.3, p
    assert text in v.texts()


@pytest.mark.parametrize("rtl_type, landed_at", [(6, (0.0, 8.0)), (0, (0.0, 0.0))])
def test_type_6_without_battery_time_takes_the_closest_rally_point_near_home(hovering_at, rtl_type, landed_at):
    """A rally point 8 m east of home, the vehicle 10 m east: type 6 (no time remaining from this battery) lands
    at the rally point, which type 0 leaves to home (within PX4's 10 m of it)."""
    v = _configure(hovering_at(0.0, 10.0), rtl_type, rally=((0.0, 8.0),))
    p = _return(v, Track())
    assert math.hypot(p[0] - landed_at[0], p[1] - landed_at[1]) < 0.3, p


def _mission_until(link: Link, current: int, seconds: float = 120.0):
    """Fly the uploaded mission until item ``current`` is the one flown to."""
    v = link.v
    v.run(0.3)
    assert v.commander.arm().ok and v.commander.set_mode(Mode.MISSION).ok
    end = v.plant.time + seconds
    while v.commander.mission.store.current < current and v.plant.time < end:
        v.run(0.1)
    assert v.commander.mission.store.current == current
    return v


@pytest.fixture(scope="module")
def square_at_item_2(airframe):
    """The square mission flown until item 2 is the one flown to (RTL_TYPE 0: a test sets its own on its copy;
    Return reads it when it plans)."""
    return _mission_until(_link(airframe, 0, SQUARE), 2)


def _flown_on(v, current: int, seconds: float = 120.0):
    """``v``'s mission flown on until item ``current`` is the one flown to (_mission_until's loop)."""
    end = v.plant.time + seconds
    while v.commander.mission.store.current < current and v.plant.time < end:
        v.run(0.1)
    assert v.commander.mission.store.current == current
    return v


def test_mission_path_return_flies_the_rest_of_the_mission_to_its_landing(square_at_item_2):
    """RTL_TYPE 2, Return while flying to item 2: items 2 and 3 at their 5 m, then the landing 40 m east
    (not home, not straight there)."""
    v = copy.deepcopy(square_at_item_2)
    v.params.set("RTL_TYPE", 2)
    track = Track()
    p = _return(v, track)
    assert math.hypot(p[0], p[1] - 40.0) < 0.3, p
    assert track.passed(30.0, 30.0) and track.passed(0.0, 30.0)
    assert max(-q[2] for _, q in track.points) < 5.5  # at the items' height: no climb to RTL_RETURN_ALT
    assert "Returning along the mission to mission landing" in v.texts()


def test_mission_path_return_without_a_landing_flies_it_backwards_home(airframe):
    """RTL_TYPE 2, the mission without a landing, Return on the way to item 2: back through item 1 and the
    takeoff point, then home."""
    v = _mission_until(_link(airframe, 2, SQUARE_NO_LANDING), 2)
    track = Track()
    t0 = v.plant.time
    p = _return(v, track)
    assert math.hypot(p[0], p[1]) < 0.3, p
    at_1 = min(t for t, q in track.points if math.hypot(q[0] - 30.0, q[1]) < 1.0)
    assert t0 < at_1 and not track.passed(30.0, 30.0, within=5.0)  # backwards: item 2 never reached
    assert "Returning along the mission in reverse to home" in v.texts()


@pytest.mark.parametrize("current, landed_at", [(3, (0.0, 40.0)), (2, (0.0, 0.0))])
def test_type_4_takes_the_shorter_way_by_item_count(square_at_item_2, current, landed_at):
    """RTL_TYPE 4: from item 3 one item is left to the landing (item 4), three behind: forward; from item 2,
    two each way: reversed home (PX4: forward only when strictly fewer ahead)."""
    v = copy.deepcopy(square_at_item_2)
    v.params.set("RTL_TYPE", 4)
    _flown_on(v, current)
    p = _return(v, Track())
    assert math.hypot(p[0] - landed_at[0], p[1] - landed_at[1]) < 0.3, p


def test_cone_lowers_the_return_altitude_near_home(hovering_at):
    """6 m from home at 2 m: Return climbs to 6 m (the 45-degree cone), not RTL_RETURN_ALT's 30 m; with
    RTL_CONE_ANG 0 it climbs to 30 m."""
    for cone, top in ((45, 6.0), (0, 30.0)):
        v = _configure(hovering_at(6.0, 0.0, -2.0), 0, RTL_RETURN_ALT=30.0, RTL_CONE_ANG=cone)
        track = Track()
        _return(v, track)
        assert max(-q[2] for _, q in track.points) == pytest.approx(top, abs=0.2)


def test_descend_alt_and_land_delay(hovering_at):
    """RTL_RETURN_ALT 12, RTL_DESCEND_ALT 4, RTL_LAND_DELAY 3: out at 12 m, down to 4 m over home, 3 s there,
    then the landing. RTL_LAND_DELAY -1: it stays at 4 m ('Return: completed, loitering')."""
    v = _configure(hovering_at(20.0, 0.0), 0, RTL_RETURN_ALT=12.0, RTL_DESCEND_ALT=4.0, RTL_LAND_DELAY=3.0)
    track = Track()
    _return(v, track)
    assert max(-q[2] for _, q in track.points) == pytest.approx(12.0, abs=0.2)
    at_4 = [t for t, q in track.points if abs(q[2] + 4.0) < 0.05 and math.hypot(q[0], q[1]) < 0.2]
    # the wait, plus the reference's last approach from 5 cm to its arrival (1 cm: setpoint_shaper.py): 1.4 s
    assert 3.0 <= at_4[-1] - at_4[0] < 5.0
    v = _configure(hovering_at(20.0, 0.0), 0, RTL_RETURN_ALT=12.0, RTL_DESCEND_ALT=4.0, RTL_LAND_DELAY=-1.0)
    assert v.commander.set_mode(Mode.RTL).ok
    v.run(60.0)
    assert v.commander.armed and v.plant.state.position == pytest.approx((0.0, 0.0, -4.0), abs=0.1)
    assert "Return: completed, loitering" in v.texts()


# ------------------------------------------------------------------ PX4's geofence obstruction test
# test/mavsdk_tests/multicopter_mission_geofence_avoid.plan (PX4-Autopilot): its fence and mission
EXCLUSION = [(47.3991036, 8.5368519), (47.3985883, 8.5434353), (47.3967667, 8.5442537), (47.3968827, 8.5417818)]
INCLUSION = [
    (47.39999163985872, 8.535047740378417),
    (47.39994510029728, 8.545445143543049),
    (47.39274987948735, 8.551976999573185),
    (47.39365751759516, 8.53812458836515),
]
CIRCLE = (47.395306422855064, 8.54286777893347, 111.05361447891983)
PLAN = [
    (47.3977508, 8.5456074),
    (47.396545599479346, 8.544490781870365),
    (47.39635128979426, 8.53915466175144),
    (47.39446602392638, 8.540564444881795),
]


def _e7(x: float) -> int:
    return round(x * 1e7)


@pytest.fixture(scope="module")
def at_item_3(airframe):
    """PX4's plan flown to item 3 (flying to it from item 2), Return not yet commanded. The tests fly on from a
    copy: GF_AVOID_NODES, set on one, is read only when Return plans its path (rtl.py's fence_detour)."""
    g, r = FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT
    mission = [(r, NAV_TAKEOFF, 0, 0, 0, math.nan, _e7(PLAN[0][0]), _e7(PLAN[0][1]), 20.0)]
    mission += [(r, NAV_WAYPOINT, 0, 0, 0, math.nan, _e7(lat), _e7(lon), 20.0) for lat, lon in PLAN[1:]]
    mission += [(FRAME_MISSION, NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0)]
    fence = [(g, FENCE_CIRCLE_EXCLUSION, CIRCLE[2], 0, 0, 0, _e7(CIRCLE[0]), _e7(CIRCLE[1]), 0.0)]
    fence += [(g, FENCE_POLYGON_VERTEX_EXCLUSION, 4, 0, 0, 0, _e7(lat), _e7(lon), 0.0) for lat, lon in EXCLUSION]
    fence += [(g, FENCE_POLYGON_VERTEX_INCLUSION, 4, 0, 0, 0, _e7(lat), _e7(lon), 0.0) for lat, lon in INCLUSION]
    link = _link(airframe, 0, mission, GF_ACTION=1, RTL_RETURN_ALT=30.0, MPC_XY_CRUISE=5.0)
    link.upload(fence, mission_type=FENCE)
    return _mission_until(link, 3, seconds=400.0)


def _obstruction_flight(at_item_3, **params):
    """Return from a copy of ``at_item_3`` with ``params`` set; (vehicle, truth fence, track, landed)."""
    v = copy.deepcopy(at_item_3)
    for name, value in params.items():
        v.params.set(name, value)
    c = v.commander
    truth = Fence(c.current_fence().zones)
    assert truth.path_breach(v.plant.state.position, c.home) is not None  # the straight line home crosses it
    track = Track(truth)
    return v, truth, track, _return(v, track, seconds=400.0)


def test_return_direct_with_geofence_obstruction(at_item_3):
    """PX4's test: GF_ACTION 1, RTL_TYPE 0, Return when the mission reaches item 3, from where the straight line
    home crosses the exclusion polygon: the return goes round the polygon's corner 2 NAV_ACC_RAD out (PX4's
    RTL_DIRECT planner: neither a climb nor the mission's path), the truth never breaches a fence, it lands at
    home."""
    v, truth, track, p = _obstruction_flight(at_item_3)
    c = v.commander
    assert track.breaches == [], track.breaches[:3]
    assert math.hypot(p[0] - c.home[0], p[1] - c.home[1]) < 0.5, p
    assert "Return: avoiding geofence" in v.texts()
    corner = truth.exclusions[1].vertices[2]  # (47.3967667, 8.5442537): the corner it goes round
    assert track.passed(corner[0] - 2.0, corner[1] + 2.0, within=2.0)
    assert min(truth.margin(q) for _, q in track.points) > 1.0  # never nearer the fence than that
    assert max(-q[2] for _, q in track.points) < 30.5  # at RTL_RETURN_ALT: no climb over the fence


def test_geofence_avoidance_off_flies_straight_through(at_item_3):
    """GF_AVOID_NODES 0 (PX4: avoidance off, Return flies directly): the same return crosses the exclusion
    polygon, which the test above shows the planner avoids."""
    v, truth, track, p = _obstruction_flight(at_item_3, GF_AVOID_NODES=0)
    assert track.breaches and math.hypot(p[0], p[1]) < 0.5
    assert "Return: avoiding geofence" not in v.texts()


# ------------------------------------------------------------------ no-flip: Return entered at speed
@pytest.fixture(scope="module")
def going_north_at_speed(hovering_at):
    """Held 30 m east of home, RTL_RETURN_ALT 12, RTL_DESCEND_ALT 6, MPC_XY_CRUISE 5, then a goto 40 m north
    at MPC_XY_VEL_MAX (5 m/s) just commanded. The tests fly on from a copy with their RTL_TYPE and mission:
    RTL_TYPE is read when Return plans (rtl.py's plan_return), the mission only by Mission and Return."""
    v = _configure(hovering_at(0.0, 30.0), 0, RTL_RETURN_ALT=12.0, RTL_DESCEND_ALT=6.0, MPC_XY_CRUISE=5.0)
    assert v.commander.nav_commands.reposition((40.0, 30.0, -5.0), None, 5.0).ok
    return v


@pytest.mark.parametrize(
    "rtl_type, mission",
    [(0, None), (2, SQUARE), (2, SQUARE_NO_LANDING), (5, None)],
    ids=["direct-descend", "mission-forward", "mission-reverse", "rally-only-here"],
)
@pytest.mark.parametrize("after", [0.5, 2.0, 4.0])
def test_return_entered_at_speed_keeps_the_vehicle_upright(going_north_at_speed, rtl_type, mission, after):
    """A goto 40 m north at MPC_XY_VEL_MAX (5 m/s), Return ``after`` s into it (accelerating, at full speed): each
    return path (the direct one with a descent to RTL_DESCEND_ALT, forward and reversed along the mission, the
    landing in place) flown from there within MPC_TILTMAX_AIR, to its landing."""
    v = copy.deepcopy(going_north_at_speed)
    v.params.set("RTL_TYPE", rtl_type)
    if mission:
        Link(None, vehicle=v).upload(mission)
    track = Track()
    v.run(after, track)
    _return(v, track, seconds=300.0)
    assert track.watch.tilt < v.params["MPC_TILTMAX_AIR"], track.watch.summary()
    assert not any("Failure detector" in text for text in v.texts())


def test_flight_checks_planned_return_climbs_as_the_autopilot_does():
    """The mission flight check's planned path (trisitl/flight_checks.py) climbs at a RETURN_TO_LAUNCH item as
    Return does: 6 m from home at 3 m, to the cone's 6 m, not RTL_RETURN_ALT's 30 m (30 m from 40 m away)."""
    from gcs_scripts.mission_files import CMD_NAV_RETURN_TO_LAUNCH, CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT, FRAME_LOCAL_NED
    from gcs_scripts.mission_files import MissionItem as FileItem
    from trisitl.flight_checks import planned_path

    home = (47.397742, 8.545594, 488.0)
    for north, top in ((6.0, 6.0), (40.0, 30.0)):
        items = [
            FileItem(0, FRAME_LOCAL_NED, CMD_NAV_TAKEOFF, z=-3.0),
            FileItem(1, FRAME_LOCAL_NED, CMD_NAV_WAYPOINT, x=north, y=0.0, z=-3.0),
            FileItem(2, FRAME_LOCAL_NED, CMD_NAV_RETURN_TO_LAUNCH),
        ]
        path = planned_path(items, home, rtl_return_alt=30.0)
        climb = next(p for p in path.points if p.label.endswith("(climb)"))
        assert climb.ned == pytest.approx((north, 0.0, -top))
