"""Missions fly through waypoints as PX4 flies them (in-process, SimulatedVehicle, the plant's truth).

PX4's multicopter auto trajectory (FlightTaskAuto / PositionSmoothing, TrajectoryConstraints'
``computeMaxSpeedInWaypoint``) carries its speed through a waypoint with no hold time and slows only
as the angle to the next leg needs: ``v = sqrt(MPC_XY_TRAJ_P * MPC_ACC_HOR * R * tan(alpha / 2))``, alpha
the angle at the waypoint between the legs (180 deg straight on: no limit; 90 deg for a right-angle
corner, tan 45 deg = 1), R the acceptance radius. It stops where the next setpoint is not given: a hold
time, the last item, a loiter item, before a landing.

- PX4's MAVSDK test ``test_straight_mission`` (five collinear waypoints 20 m apart, fly-through, started on
  the ground): more than 4 m/s all the way to item 2. The vehicle used to come to rest at each waypoint
  (0.00 m/s there on the old code); at MPC_XY_CRUISE 5 m/s (PX4's default; this vehicle's is 3) it now
  holds 5.00 m/s.
- A right-angle corner: the slowest speed through it is PX4's corner speed (1.0 m/s with this vehicle's
  MPC_ACC_HOR 2, NAV_ACC_RAD 1, MPC_XY_TRAJ_P 0.5; 1.73 m/s with PX4's MPC_ACC_HOR 3, NAV_ACC_RAD 2), and the
  path passes the corner within the acceptance radius.
- Stops where PX4 stops; DO_CHANGE_SPEED items and commands still set the speed.
"""

from __future__ import annotations

import math

import pytest

from autopilot.motion_planning.auto_trajectory import (
    VelocitySmoother,
    WaypointLimits,
    WaypointVelocity,
    corner_speed,
    max_speed_in_turn,
)
from autopilot.system.events import MissionItemReached
from autopilot.missions.mission import (
    DO_CHANGE_SPEED,
    DO_SET_ACTUATOR,
    FRAME_LOCAL_NED,
    FRAME_MISSION,
    NAV_LAND,
    NAV_WAYPOINT,
    MissionItem,
    MissionStore,
)
from autopilot.system.modes import Mode
from trisitl.headless import SimulatedVehicle

ALT = -10.0  # m NED: 10 m above the ground
LEG = 20.0  # m: PX4's MissionOptions leg_length_m
PX4_CRUISE = {"MPC_XY_CRUISE": 5.0}  # PX4's MPC_XY_CRUISE default (this vehicle's is 3 m/s)
CORNER_TOL = 0.15  # fraction of the corner speed: the truth's lag behind the planned velocity
CORNER_DIP = 0.7  # the least fraction of the corner speed flown while the velocity turns


def store_of(rows) -> MissionStore:
    """``rows``: (command, x, y, z, param1) in LOCAL_NED (DO items: frame MISSION, param2 the speed)."""
    store = MissionStore()
    items = []
    for i, (cmd, x, y, z, p1) in enumerate(rows):
        if cmd == DO_CHANGE_SPEED:
            items.append(MissionItem(i, FRAME_MISSION, cmd, int(i == 0), 1, 1.0, x, -1.0, 0.0, 0.0, 0.0, 0.0))
        elif cmd == DO_SET_ACTUATOR:  # x: Actuator Set 1's value, the others untouched (NaN), set index 0
            nan = math.nan
            items.append(MissionItem(i, FRAME_MISSION, cmd, int(i == 0), 1, x, nan, nan, nan, nan, nan, 0.0))
        else:
            items.append(MissionItem(i, FRAME_LOCAL_NED, cmd, int(i == 0), 1, p1, 0.0, 0.0, math.nan, x, y, z))
    store.replace(items)
    return store


def waypoints(points, hold=None) -> list:
    hold = hold or {}
    return [(NAV_WAYPOINT, x, y, ALT, hold.get(i, 0.0)) for i, (x, y) in enumerate(points)]


AFTER_COMPLETE = 2.0  # s flown on once the mission is complete (it is complete at rest on its last waypoint)


class Flight:
    """The mission flown from the ground (no takeoff item: the vehicle climbs to item 0 first, as PX4's
    test mission is flown), the truth sampled every step: (time, current item, position, horizontal speed).
    ``seconds`` at most; with ``until_complete`` it ends AFTER_COMPLETE s after the mission is complete (the
    flight after that only holds at the last waypoint)."""

    def __init__(self, airframe, rows, params=None, seconds: float = 60.0, each=None, until_complete: bool = False):
        self.v = v = SimulatedVehicle(airframe, param_overrides=params or {}, mission_store=store_of(rows))
        v.run(0.2)
        assert v.commander.set_mode(Mode.MISSION).ok and v.commander.arm().ok
        self.rows = []

        def sample(v):
            st = v.plant.state
            self.rows.append((v.time, v.commander.mission.store.current, st.position, math.hypot(*st.velocity[:2])))
            if each is not None:
                each(v)

        if until_complete:
            end = v.plant.time + seconds
            while v.commander.plans.mission_state() != "complete" and v.plant.time < end - 1e-9:
                v.run(0.1, sample)
            v.run(min(AFTER_COMPLETE, end - v.plant.time), sample)
        else:
            v.run(seconds, sample)
        self.reached = [(t, ev.seq) for t, ev in v.events if isinstance(ev, MissionItemReached)]

    def speeds_to(self, seq: int) -> list[float]:
        """The truth's horizontal speeds while ``seq`` was the current item (MISSION_CURRENT)."""
        return [s for _, cur, _, s in self.rows if cur == seq]

    def near(self, point, radius: float) -> list[tuple]:
        return [r for r in self.rows if math.dist(r[2][:2], point) < radius]


STRAIGHT = [(i * LEG, 0.0) for i in range(5)]


@pytest.fixture(scope="module")
def straight(airframe):
    return Flight(airframe, waypoints(STRAIGHT), PX4_CRUISE, seconds=45.0, until_complete=True)


def test_straight_mission_keeps_its_speed_to_item_2_as_px4s_test_straight_mission(straight):
    """PX4's check_mission_item_speed_above(2, 4.0): every speed while item 2 is current above 4 m/s
    (0.00 m/s on the old code, which stopped at item 1)."""
    speeds = straight.speeds_to(2)
    assert speeds and min(speeds) > 4.0, (min(speeds), max(speeds))
    assert min(straight.speeds_to(3)) > 4.0  # and on through item 2 to item 3
    assert max(s for _, _, _, s in straight.rows) < PX4_CRUISE["MPC_XY_CRUISE"] + 0.1


def test_straight_mission_reports_every_item_and_stops_at_the_last(straight):
    assert [seq for _, seq in straight.reached] == [0, 1, 2, 3, 4]  # MISSION_ITEM_REACHED per item, in order
    v = straight.v
    assert v.commander.mode is Mode.HOLD and v.commander.plans.mission_state() == "complete"
    assert math.dist(v.plant.state.position, (4 * LEG, 0.0, ALT)) < 0.05  # at rest on the last waypoint
    assert math.hypot(*v.plant.state.velocity) < 0.05
    for t, seq in straight.reached:  # each reached inside the acceptance radius (NAV_ACC_RAD)
        p = next(r[2] for r in straight.rows if r[0] >= t - 1e-9)
        assert math.dist(p, (STRAIGHT[seq][0], STRAIGHT[seq][1], ALT)) <= v.params["NAV_ACC_RAD"] + 0.05, seq


def test_a_hold_time_stops_at_its_waypoint(airframe):
    """param1 > 0: PX4 gives no next setpoint and the vehicle stops there."""
    f = Flight(airframe, waypoints(STRAIGHT[:4], hold={2: 1.0}), PX4_CRUISE, seconds=40.0, until_complete=True)
    assert [seq for _, seq in f.reached] == [0, 1, 2, 3]
    assert min(r[3] for r in f.near(STRAIGHT[2], 0.5)) < 0.05  # at rest on item 2
    assert min(r[3] for r in f.near(STRAIGHT[1], 1.0)) > 4.0  # through item 1 at speed


def test_a_waypoint_before_a_landing_is_a_stop(airframe):
    rows = waypoints(STRAIGHT[:3]) + [(NAV_LAND, 2 * LEG, 0.0, 0.0, 0.0)]
    f = Flight(airframe, rows, PX4_CRUISE, seconds=65.0)
    assert min(r[3] for r in f.near(STRAIGHT[2], 0.5)) < 0.05
    assert min(r[3] for r in f.near(STRAIGHT[1], 1.0)) > 4.0  # but item 1 flown through
    assert not f.v.commander.armed and f.v.plant.on_ground


def test_a_do_change_speed_item_is_flown_through_at_its_speed(airframe):
    """PX4 passes over DO items for the next setpoint: the waypoint before one is flown through, and the
    legs after it at its speed."""
    rows = (
        waypoints(STRAIGHT[:2])
        + [(DO_CHANGE_SPEED, 4.0, 0.0, 0.0, 0.0)]
        + [(NAV_WAYPOINT, x, y, ALT, 0.0) for x, y in STRAIGHT[2:]]
    )
    f = Flight(airframe, rows, PX4_CRUISE, seconds=45.0, until_complete=True)
    assert [seq for _, seq in f.reached] == [0, 1, 2, 3, 4, 5]
    speeds = f.speeds_to(4)  # the leg to the fourth waypoint (item 4), after the DO_CHANGE_SPEED
    assert 3.9 < min(speeds) <= max(speeds) < 4.1, (min(speeds), max(speeds))
    assert min(f.speeds_to(3)) > 3.9  # never stopped at item 1 nor at item 3


def test_a_do_set_actuator_item_is_passed_over_for_the_next_waypoint(airframe):
    """PX4's next setpoint is the next item with a position (MissionBase::getNextPositionItems): a
    DO_SET_ACTUATOR between two waypoints leaves the first flown through."""
    rows = (
        waypoints(STRAIGHT[:2])
        + [(DO_SET_ACTUATOR, 0.5, 0.0, 0.0, 0.0)]
        + [(NAV_WAYPOINT, x, y, ALT, 0.0) for x, y in STRAIGHT[2:4]]
    )
    f = Flight(airframe, rows, PX4_CRUISE, seconds=40.0, until_complete=True)
    assert [seq for _, seq in f.reached] == [0, 1, 2, 3, 4]
    assert min(r[3] for r in f.near(STRAIGHT[1], 1.0)) > 4.0  # through item 1 at speed
    assert min(f.speeds_to(3)) > 4.0


def test_do_change_speed_in_flight_on_a_leg_flown_through(airframe):
    """MAV_CMD_DO_CHANGE_SPEED while a waypoint is flown through: the rest of the flight at the new speed."""
    changed = []

    def change(v):
        if not changed and v.commander.mission.store.current == 2:
            assert v.commander.nav_commands.change_speed(2.0).ok
            changed.append(v.plant.time)

    f = Flight(airframe, waypoints(STRAIGHT), PX4_CRUISE, seconds=55.0, each=change, until_complete=True)
    assert changed
    speeds = f.speeds_to(3)
    assert 1.95 < min(speeds) <= max(speeds) < 2.05, (min(speeds), max(speeds))
    assert [seq for _, seq in f.reached] == [0, 1, 2, 3, 4]


# ------------------------------------------------------------------ corners
def test_px4_corner_speed_formula():
    """computeMaxSpeedInWaypoint with MPC_XY_TRAJ_P x MPC_ACC_HOR: 90 deg -> sqrt(0.5 * 2 * 1 * 1) = 1 m/s
    (this vehicle's defaults); straight on: the cruise speed; back on itself: zero."""
    lim = WaypointLimits(5.0, 2.0, 2.0, 4.0, 2.0, 1.0, 1.0, 0.5)
    start, corner = (0.0, 0.0, 0.0), (20.0, 0.0, 0.0)
    assert corner_speed(start, corner, (20.0, 20.0, 0.0), 5.0, lim) == pytest.approx(1.0)
    assert corner_speed(start, corner, (40.0, 0.0, 0.0), 5.0, lim) == pytest.approx(5.0)
    assert corner_speed(start, corner, (0.0, 0.0, 0.0), 5.0, lim) == pytest.approx(0.0, abs=1e-3)
    assert corner_speed(start, corner, None, 5.0, lim) == 0.0  # no next waypoint: a stop
    assert max_speed_in_turn(math.radians(120.0), 3.0 * 0.5, 2.0) == pytest.approx(
        math.sqrt(3.0 * math.tan(math.radians(60)))
    )


def corner_points(turn_deg: float) -> list[tuple[float, float]]:
    """Item 0 at home, item 1 LEG m north, item 2 LEG m on after turning ``turn_deg`` to the right."""
    h = math.radians(turn_deg)
    return [(0.0, 0.0), (LEG, 0.0), (LEG + LEG * math.cos(h), LEG * math.sin(h))]


@pytest.mark.parametrize(
    "params",
    [{}, {"MPC_ACC_HOR": 3.0, "NAV_ACC_RAD": 2.0, "MPC_XY_CRUISE": 5.0}],
    ids=["this-vehicle's-defaults", "px4-defaults"],
)
def test_right_angle_corner_is_flown_at_px4s_corner_speed_inside_the_acceptance_radius(airframe, params):
    f = Flight(airframe, waypoints(corner_points(90.0)), params, seconds=40.0, until_complete=True)
    p = f.v.params
    v_corner = math.sqrt(p["MPC_XY_TRAJ_P"] * p["MPC_ACC_HOR"] * p["NAV_ACC_RAD"] * math.tan(math.radians(45.0)))
    t_reached = next(t for t, seq in f.reached if seq == 1)
    at_reach = next(r[3] for r in f.rows if r[0] >= t_reached - 1e-9)
    slowest = min(r[3] for r in f.near((LEG, 0.0), 3.0))
    print(
        f"corner speed {v_corner:.3f} m/s (PX4's formula), the truth at the item reached {at_reach:.3f}, "
        f"slowest {slowest:.3f}"
    )
    assert slowest < at_reach < 1.5 * v_corner  # entering the acceptance radius, still slowing to the corner speed
    # the velocity turns through the corner as a vector: its size dips below the corner speed there
    assert CORNER_DIP * v_corner < slowest < (1.0 + CORNER_TOL) * v_corner, (slowest, v_corner)
    closest = min(math.dist(r[2][:2], (LEG, 0.0)) for r in f.rows)
    assert closest < p["NAV_ACC_RAD"], closest  # the corner is cut inside the acceptance radius
    assert max(r[2][0] for r in f.rows) < LEG + 0.25 * p["NAV_ACC_RAD"]  # and barely overshot
    assert [seq for _, seq in f.reached] == [0, 1, 2]


def test_a_hold_time_at_a_corner_stops_there(airframe):
    """The flight stops at a corner only where PX4 stops: with a hold time."""
    f = Flight(airframe, waypoints(corner_points(90.0), hold={1: 0.5}), None, seconds=40.0, until_complete=True)
    assert min(r[3] for r in f.near((LEG, 0.0), 0.5)) < 0.05


def test_speed_through_a_corner_falls_with_its_angle(airframe):
    """Sharper turns, slower corners (tan(alpha / 2)); a shallow one keeps most of the cruise speed."""
    slowest = {}
    for turn in (30.0, 90.0, 150.0):
        f = Flight(airframe, waypoints(corner_points(turn)), PX4_CRUISE, seconds=30.0, until_complete=True)
        slowest[turn] = min(r[3] for r in f.near((LEG, 0.0), 3.0))
    assert slowest[30.0] > slowest[90.0] > slowest[150.0] > 0.1, slowest
    p = f.v.params
    alpha = math.radians(180.0 - 30.0)
    v30 = math.sqrt(p["MPC_XY_TRAJ_P"] * p["MPC_ACC_HOR"] * p["NAV_ACC_RAD"] * math.tan(alpha / 2.0))
    assert CORNER_DIP * v30 < slowest[30.0] < (1.0 + CORNER_TOL) * v30, (slowest, v30)


@pytest.mark.parametrize("acc, jerk, speed", [(2.0, 4.0, 3.0), (5.0, 4.0, 10.0), (10.0, 50.0, 15.0)])
def test_a_stop_entered_at_speed_is_braked_to_without_passing_it(acc, jerk, speed):
    """Pure: PX4's speed law (zero at the waypoint) through the VelocitySmoother from ``speed`` m/s, 20 m
    out: never past the waypoint, at rest on it (the SetpointTracker's velocity loop used here first
    passed it by 1.4 m at MPC_ACC_HOR 5 and circled back)."""
    sm = VelocitySmoother(((0.0, 0.0, 0.0), (speed, 0.0, 0.0), (0.0, 0.0, 0.0)))
    sm.set_limits(15.0, 2.0, 1.0, acc, 2.0, jerk)
    lim = WaypointLimits(speed, acc, 2.0, jerk, 2.0, 1.0, 1.0, 0.5)
    planner, target, dt = WaypointVelocity(speed), (20.0, 0.0, 0.0), 0.004
    furthest = 0.0
    for _ in range(int(60.0 / dt)):
        p, v, a = sm.follow(dt, planner.velocity(sm.p, sm.v, (0.0, 0.0, 0.0), target, None, lim))
        furthest = max(furthest, p[0])
    assert furthest < target[0] + 0.01, furthest
    assert math.dist(p, target) < 0.01 and math.hypot(*v) < 0.01
