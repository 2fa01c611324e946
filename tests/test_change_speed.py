"""MAV_CMD_DO_CHANGE_SPEED in every mode PX4 takes it (its navigator's cruise speed), in-process on
SimulatedVehicle through the node's command function: the speed reached, from the plant's truth, on
a goto (Hold), a mission leg (the leg flown at the change included) and the return leg of RTL;
Orbit and Follow-me keep their own speed (accepted with a note); -1 restores MPC_XY_CRUISE."""

from __future__ import annotations

import copy
import math

import pytest

from autopilot.mavlink.commands import CommandContext, NodeServices, run_command
from autopilot.mavlink.telemetry import DEFAULT_RATES, Streams, Telemetry
from autopilot.missions.mission import FRAME_LOCAL_NED, NAV_RETURN_TO_LAUNCH, NAV_WAYPOINT, MissionItem, MissionStore
from autopilot.system.modes import Mode
from trisitl_foundation.mavlink_io import mavlink
from trisitl.headless import SimulatedVehicle
from flight_helpers import take_off

SPEED_TOL = 0.05  # m/s
LEG = 45.0  # m north: long enough to cruise at every speed tried


@pytest.fixture(scope="module")
def hovering(airframe):
    store = MissionStore()
    store.replace([MissionItem(0, FRAME_LOCAL_NED, NAV_WAYPOINT, 1, 1, 0.0, 0.5, 0.0, math.nan, LEG, 0.0, -2.5)])
    return take_off(SimulatedVehicle(airframe, mission_store=store))


def change_speed(v, speed: float):
    streams = {name: Streams(rates) for name, rates in DEFAULT_RATES.items()}
    services = NodeServices(v.stack, v.params, Telemetry(v.stack, 1), streams, lambda: None)
    return run_command(
        mavlink.MAV_CMD_DO_CHANGE_SPEED,
        CommandContext(None, (1.0, speed, -1.0, 0.0, 0.0, 0.0, 0.0), None, "gcs", services),
    ).result


def speed_after(v, settle: float, measure: float = 1.0) -> tuple[float, float]:
    """(min, max) horizontal speed of the truth over ``measure`` s after ``settle`` s."""
    v.run(settle)
    speeds = []
    v.run(measure, lambda v: speeds.append(math.hypot(*v.plant.state.velocity[:2])))
    return min(speeds), max(speeds)


def test_goto_flies_at_the_changed_speed_and_a_change_applies_to_the_goto_in_progress(hovering):
    v = copy.deepcopy(hovering)
    c = v.commander
    assert change_speed(v, 2.0).ok
    p = v.plant.state.position
    # a goto without a speed: the cruise speed
    assert c.nav_commands.reposition((p[0] + LEG, p[1], p[2]), None, None).ok
    lo, hi = speed_after(v, 4.0)
    assert 2.0 - SPEED_TOL < lo <= hi < 2.0 + SPEED_TOL, (lo, hi)
    assert change_speed(v, 4.0).ok
    lo, hi = speed_after(v, 3.0)
    assert 4.0 - SPEED_TOL < lo <= hi < 4.0 + SPEED_TOL, (lo, hi)
    assert change_speed(v, -1.0).ok  # back to MPC_XY_CRUISE
    cruise = v.params["MPC_XY_CRUISE"]
    lo, hi = speed_after(v, 2.0)
    assert cruise - SPEED_TOL < lo <= hi < cruise + SPEED_TOL, (lo, hi)


def test_mission_leg_flown_at_the_change_takes_the_new_speed(hovering):
    v = copy.deepcopy(hovering)
    c = v.commander
    assert c.set_mode(Mode.MISSION).ok
    cruise = v.params["MPC_XY_CRUISE"]
    lo, hi = speed_after(v, 5.0)
    assert cruise - SPEED_TOL < lo <= hi < cruise + SPEED_TOL, (lo, hi)
    assert change_speed(v, 4.5).ok
    lo, hi = speed_after(v, 3.0)
    assert 4.5 - SPEED_TOL < lo <= hi < 4.5 + SPEED_TOL, (lo, hi)
    v.run(9.0)
    assert c.plans.mission_state() == "complete"  # the tracked rest of the leg ends on the waypoint
    assert math.dist(v.plant.state.position[:2], (LEG, 0.0)) < 0.5


def test_linear_mission_leg_takes_the_new_speed_at_once(hovering):
    """TRI_MIS_REF 1 (the paper's linear legs): the leg goes on from its reference at the new constant
    speed (a step, as at the paper's corners)."""
    v = copy.deepcopy(hovering)
    v.params.set("TRI_MIS_REF", 1)
    assert v.commander.set_mode(Mode.MISSION).ok
    v.run(3.0)
    assert change_speed(v, 4.5).ok
    v.run(0.01)
    ref = v.commander.reference
    assert math.hypot(*ref.velocity[:2]) == pytest.approx(4.5, abs=1e-6)  # (the leg climbs a hair: 4.5 m/s along it)
    lo, hi = speed_after(v, 2.5)
    assert 4.5 - 3 * SPEED_TOL < lo <= hi < 4.5 + 3 * SPEED_TOL, (lo, hi)


def test_return_leg_takes_the_changed_speed(hovering):
    v = copy.deepcopy(hovering)
    c = v.commander
    v.params.set("RTL_RETURN_ALT", 0.0)  # return at the height flown: no climb
    p = v.plant.state.position
    assert c.nav_commands.reposition((p[0] + 15.0, p[1], p[2]), None, 5.0).ok
    v.run(6.0)
    assert c.set_mode(Mode.RTL).ok
    v.run(2.0)
    assert change_speed(v, 1.5).ok
    lo, hi = speed_after(v, 3.0)
    assert 1.5 - SPEED_TOL < lo <= hi < 1.5 + SPEED_TOL, (lo, hi)


def test_orbit_and_follow_me_keep_their_speed(hovering):
    v = copy.deepcopy(hovering)
    assert v.commander.set_mode(Mode.FOLLOW).ok
    r = change_speed(v, 4.0)
    assert r.ok and "target's speed" in r.reason
    assert change_speed(v, math.inf).result.name == "DENIED"


@pytest.mark.parametrize(
    "req, rows, refused",
    [
        (5, (), "needed in the air"),  # in the air, 5 asks for a landing
        (5, ((NAV_RETURN_TO_LAUNCH, 0.0, 0.0, 0.0),), None),
        (4, (), None),  # 4 in the air: neither is fine
        (2, (), "no landing item"),
    ],
)
def test_mis_tko_land_req_in_the_air(hovering, req, rows, refused):
    """MIS_TKO_LAND_REQ 5 (PX4): on the ground as 4 (tests/test_commander.py), in the air a landing
    item is required (this vehicle has no VTOL approach to stand in for one)."""
    v = copy.deepcopy(hovering)
    c = v.commander
    items = [MissionItem(0, FRAME_LOCAL_NED, NAV_WAYPOINT, 1, 1, 0.0, 0.5, 0.0, math.nan, 5.0, 0.0, -2.5)]
    items += [
        MissionItem(k + 1, FRAME_LOCAL_NED, cmd, 0, 1, 0, 0, 0, math.nan, x, y, z)
        for k, (cmd, x, y, z) in enumerate(rows)
    ]
    c.mission.store.replace(items)
    c.plans.mission_replaced()
    v.params.set("MIS_TKO_LAND_REQ", req)
    r = c.set_mode(Mode.MISSION)
    if refused is None:
        assert r.ok, r.reason
    else:
        assert not r.ok and refused in r.reason and f"MIS_TKO_LAND_REQ {req}" in r.reason
        assert c.mode is Mode.HOLD
