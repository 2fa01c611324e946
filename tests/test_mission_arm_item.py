"""MAV_CMD_COMPONENT_ARM_DISARM as a mission item (PX4 runs it from a mission; its test tooling ends
missions with one), on the in-process vehicle: a disarm in the air is refused as the command is, a
disarm after the landing disarms at once (COM_DISARM_LAND off, so the item is what does it)."""

import math

from autopilot.system.events import MissionItemReached
from autopilot.missions.mission import (
    COMPONENT_ARM_DISARM,
    FRAME_LOCAL_NED,
    FRAME_MISSION,
    NAV_LAND,
    NAV_TAKEOFF,
    MissionItem,
    validate_item,
)
from autopilot.system.modes import LandedState, Mode
from test_mission_protocol import Link


def test_a_disarm_item_is_refused_in_the_air_and_disarms_on_the_ground(airframe):
    link = Link(airframe)
    link.v.commander.params.set("COM_DISARM_LAND", -1.0)  # no auto-disarm: only the item disarms
    link.upload(
        [
            (FRAME_LOCAL_NED, NAV_TAKEOFF, 0, 0, 0, math.nan, 0.0, 0.0, -1.0),
            (FRAME_MISSION, COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0),  # in the air: refused, the mission goes on
            (FRAME_LOCAL_NED, NAV_LAND, 0, 0, 0, math.nan, 0.0, 0.0, 0.0),
            (FRAME_MISSION, COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0),
        ]
    )
    v = link.v
    v.run(0.3)
    assert v.commander.arm().ok and v.commander.set_mode(Mode.MISSION).ok
    for _ in range(40):  # until the last item has disarmed it (about 8 s), at most 20 s
        v.run(0.5)
        if not v.commander.armed:
            break
    assert [ev.seq for _, ev in v.events if isinstance(ev, MissionItemReached)] == [0, 1, 2, 3]
    assert any("Mission: Disarming denied: not landed" in t for t in v.texts())
    assert not v.commander.armed and v.commander.landed is LandedState.ON_GROUND and v.plant.on_ground
    assert any("Disarmed (mission item)" in t for t in v.texts())


def test_the_item_is_validated():
    item = MissionItem(0, FRAME_MISSION, COMPONENT_ARM_DISARM, 0, 1, 0.5, 0, 0, 0, 0, 0, 0)
    assert validate_item(item)[1].endswith("param1 must be 0 or 1")
    assert validate_item(item.__class__(**{**item.__dict__, "param1": 1.0})) is None
