"""Bounded commands (autopilot/control/command_limits.py, docs/safety.md), in-process.

Each case reproduces what the old vehicle accepted: NAV_TAKEOFF to 1e9 m,
-1e9 m or 0 m AMSL, waypoints 1e9 m up or 5,000 km away, a DO_JUMP loop that
spun once per control step and rewrote the mission file at every item.
"""

import copy
import math

import pytest

from autopilot.control.command_limits import MAX_DISTANCE, MAX_HEIGHT
from autopilot.system.command_result import Result
from autopilot.system.events import MissionItemReached
from autopilot.missions.mission import (
    DO_JUMP,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_LOCAL_NED,
    FRAME_MISSION,
    MISSION_INVALID_PARAM1,
    NAV_LAND,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    MissionItem,
    MissionStore,
    validate_mission,
)
from autopilot.system.modes import Mode
from trisitl.headless import SimulatedVehicle


def items(rows):
    return [
        MissionItem(seq, frame, cmd, int(seq == 0), 1, p1, p2, p3, p4, x, y, z)
        for seq, (frame, cmd, p1, p2, p3, p4, x, y, z) in enumerate(rows)
    ]


@pytest.fixture
def flying(hover_snapshot):
    v = copy.deepcopy(hover_snapshot)  # the session's take-off (conftest.py)
    assert v.commander.mode is Mode.HOLD
    return v


def test_a_takeoff_altitude_far_above_home_is_refused(airframe):
    v = SimulatedVehicle(airframe)
    v.run(0.2)
    assert v.commander.arm().ok
    r = v.commander.nav_commands.takeoff(1e9)
    assert r.result is Result.DENIED and "Takeoff denied" in r.reason and "above home, beyond 500 m" in r.reason
    assert v.commander.mode is Mode.HOLD  # nothing changed


@pytest.mark.parametrize("alt", [-1e9, 0.0, 3.0])
def test_a_takeoff_altitude_not_above_home_takes_off_to_mis_takeoff_alt(airframe, alt):
    """0 m or 3 m AMSL (MAVProxy's `takeoff 3` sends 3 in param7, which PX4 reads as AMSL): PX4 takes
    off to its minimum takeoff altitude; so does this vehicle, and says why."""
    v = SimulatedVehicle(airframe)
    v.run(0.2)
    assert v.commander.arm().ok
    assert v.commander.nav_commands.takeoff(alt).ok
    v.run(6.0)
    assert any("below home; taking off to MIS_TAKEOFF_ALT" in text for text in v.texts())
    assert v.commander.mode is Mode.HOLD
    assert v.plant.state.position[2] == pytest.approx(-v.params["MIS_TAKEOFF_ALT"], abs=0.05)


def test_takeoff_to_an_altitude_within_bounds_flies_there(airframe):
    v = SimulatedVehicle(airframe)
    v.run(0.2)
    origin_alt = v.commander.origin[2]
    assert v.commander.arm().ok and v.commander.nav_commands.takeoff(origin_alt + 4.0).ok
    v.run(8.0)
    assert v.plant.state.position[2] == pytest.approx(-4.0, abs=0.05)


def test_reposition_beyond_the_bounds_is_refused(flying):
    c = flying.commander
    far = c.nav_commands.reposition((5e6, 0.0, -10.0), None, None)
    high = c.nav_commands.reposition((0.0, 0.0, -(MAX_HEIGHT + 1.0)), None, None)
    assert far.result is Result.DENIED and "km from home" in far.reason
    assert high.result is Result.DENIED and "above home" in high.reason
    assert c.nav_commands.reposition((MAX_DISTANCE - 1.0, 0.0, -10.0), None, None).ok


def _mission_vehicle(airframe, rows, tmp_path=None):
    store = MissionStore(tmp_path / "mission.json" if tmp_path else None)
    store.replace(items(rows))
    v = SimulatedVehicle(airframe, mission_store=store)
    v.run(0.2)
    assert v.commander.arm().ok
    return v


@pytest.mark.parametrize(
    "x, y, z, words",
    [
        (0.0, 0.0, -1e9, "above home"),  # a waypoint 1e9 m up
        (5e6, 0.0, -10.0, "km from home"),  # 5,000 km away
    ],
)
def test_a_mission_with_a_waypoint_out_of_bounds_is_refused_at_start(airframe, x, y, z, words):
    rows = [
        (FRAME_LOCAL_NED, NAV_TAKEOFF, 0, 0, 0, math.nan, 0.0, 0.0, -3.0),
        (FRAME_LOCAL_NED, NAV_WAYPOINT, 0, 0.5, 0, math.nan, x, y, z),
        (FRAME_LOCAL_NED, NAV_LAND, 0, 0, 0, math.nan, 0.0, 0.0, 0.0),
    ]
    v = _mission_vehicle(airframe, rows)
    r = v.commander.set_mode(Mode.MISSION)
    assert r.result is Result.DENIED and "item 1 NAV_WAYPOINT" in r.reason and words in r.reason, r


def test_a_relative_altitude_takeoff_item_of_1e9_m_is_refused(airframe):
    lat, lon = int(47.397742 * 1e7), int(8.545594 * 1e7)
    rows = [(FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_TAKEOFF, 0, 0, 0, math.nan, lat, lon, 1e9)]
    v = _mission_vehicle(airframe, rows)
    r = v.commander.set_mode(Mode.MISSION)
    assert r.result is Result.DENIED and "NAV_TAKEOFF" in r.reason


def test_a_do_jump_loop_that_flies_nothing_is_refused_at_upload():
    rows = [
        (FRAME_LOCAL_NED, NAV_TAKEOFF, 0, 0, 0, math.nan, 0.0, 0.0, -3.0),
        (FRAME_MISSION, DO_JUMP, 0, -1, 0, 0, 0, 0, 0),
    ]  # back to the takeoff, forever
    bad = validate_mission(items(rows))
    assert bad is not None and bad[0] == MISSION_INVALID_PARAM1 and "flies no waypoint" in bad[1]
    rows[1] = (FRAME_MISSION, DO_JUMP, 0, 0, 0, 0, 0, 0, 0)  # repeat 0: never jumps, harmless
    assert validate_mission(items(rows)) is None


def test_a_loop_the_upload_check_cannot_see_stops_instead_of_spinning(airframe, tmp_path):
    """A loop over a waypoint where the vehicle already is (5 m acceptance radius, no hold):
    upload cannot tell, each pass takes one control step. The runtime guard ends the mission;
    the mission file is not rewritten at every item."""
    rows = [
        (FRAME_LOCAL_NED, NAV_TAKEOFF, 0, 0, 0, math.nan, 0.0, 0.0, -3.0),
        (FRAME_LOCAL_NED, NAV_WAYPOINT, 0, 5.0, 0, math.nan, 0.0, 0.0, -3.0),
        (FRAME_MISSION, DO_JUMP, 1, -1, 0, 0, 0, 0, 0),
        (FRAME_LOCAL_NED, NAV_LAND, 0, 0, 0, math.nan, 0.0, 0.0, 0.0),
    ]
    v = _mission_vehicle(airframe, rows, tmp_path)
    writes = []
    save = v.commander.mission.store.save
    v.commander.mission.store.save = lambda: (writes.append(v.time), save())
    assert v.commander.set_mode(Mode.MISSION).ok
    v.run(10.0)
    reached = [ev.seq for _, ev in v.events if isinstance(ev, MissionItemReached)]
    assert "Mission stopped: DO_JUMP loop flies nothing, holding" in v.texts()
    assert v.commander.mode is Mode.HOLD and v.commander.armed
    assert len(reached) < 100  # the old vehicle sent 490 a second
    assert len(writes) <= 12  # at most one write per second of flight, plus the final one


def test_a_mission_speed_above_the_limits_is_flown_at_the_limits(airframe):
    """DO_CHANGE_SPEED 20 m/s and a steep climbing leg: the legs fly at MPC_XY_VEL_MAX horizontally
    and MPC_Z_VEL_MAX_UP vertically, not at 20 m/s."""
    from autopilot.missions.mission import DO_CHANGE_SPEED

    rows = [
        (FRAME_LOCAL_NED, NAV_TAKEOFF, 0, 0, 0, math.nan, 0.0, 0.0, -3.0),
        (FRAME_MISSION, DO_CHANGE_SPEED, 1, 20.0, -1, 0, 0, 0, 0),
        (FRAME_LOCAL_NED, NAV_WAYPOINT, 0, 0.5, 0, math.nan, 60.0, 0.0, -3.0),
        (FRAME_LOCAL_NED, NAV_WAYPOINT, 0, 0.5, 0, math.nan, 62.0, 0.0, -23.0),
    ]
    v = _mission_vehicle(airframe, rows)
    assert v.commander.set_mode(Mode.MISSION).ok
    speeds = []
    v.run(45.0, lambda s: speeds.append(s.plant.state.velocity))
    assert v.commander.plans.mission_state() == "complete"
    p = v.params
    assert max(math.hypot(vx, vy) for vx, vy, _ in speeds) <= p["MPC_XY_VEL_MAX"] + 0.3
    assert max(-vz for _, _, vz in speeds) <= p["MPC_Z_VEL_MAX_UP"] + 0.3
    assert max(math.hypot(vx, vy) for vx, vy, _ in speeds) > p["MPC_XY_VEL_MAX"] - 0.3  # and it did go that fast
