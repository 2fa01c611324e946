"""Fence and rally mission types (in-process protocol, as tests/test_mission_protocol.py), the
mission protocol's edges (a download during an upload), and RTL to the closest rally point
(RTL_TYPE 0) flown on SimulatedVehicle (the other return types: tests/test_return_types.py)."""

from __future__ import annotations

import math

import pytest

from autopilot.missions.fence_rally import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_VERTEX_EXCLUSION,
    FENCE_POLYGON_VERTEX_INCLUSION,
    RALLY_POINT,
    rally_ned,
)
from autopilot.mavlink.status_messages import CAPABILITIES
from autopilot.missions.mission import (
    FRAME_GLOBAL_INT,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_LOCAL_NED,
    NAV_WAYPOINT,
    MissionItem,
)
from autopilot.system.modes import Mode
from autopilot.navigator.return_types import ReturnContext, direct_home_or_rally
from autopilot.system.params import ParamError
from test_mission_protocol import GCS, Link, _msg, local_items
from trisitl_foundation.geodesy import ned_to_geodetic
from trisitl_foundation.mavlink_io import mavlink

FENCE, RALLY, ALL = mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY, mavlink.MAV_MISSION_TYPE_ALL
LAT, LON = 473977420, 85455940  # degE7
OTHER = (250, 191)  # a second ground station


def fence_rows():
    """A 4-vertex inclusion polygon, a 3-vertex exclusion polygon, an inclusion and an exclusion circle."""
    g = FRAME_GLOBAL_INT
    rows = [
        (g, FENCE_POLYGON_VERTEX_INCLUSION, 4, 0, 0, 0, LAT + dx, LON + dy, 0.0)
        for dx, dy in ((0, 0), (2000, 0), (2000, 2000), (0, 2000))
    ]
    rows += [
        (g, FENCE_POLYGON_VERTEX_EXCLUSION, 3, 0, 0, 0, LAT + dx, LON + dy, 0.0)
        for dx, dy in ((500, 500), (700, 500), (600, 700))
    ]
    rows += [
        (g, FENCE_CIRCLE_INCLUSION, 300.0, 0, 0, 0, LAT, LON, 0.0),
        (g, FENCE_CIRCLE_EXCLUSION, 5.0, 0, 0, 0, LAT + 100, LON + 100, 0.0),
    ]
    return rows


def rally_rows():
    return [
        (FRAME_GLOBAL_RELATIVE_ALT_INT, RALLY_POINT, 0, 0, 0, 0, LAT + 300, LON, 10.0),
        (FRAME_GLOBAL_INT, RALLY_POINT, 0, 0, 0, 0, LAT, LON + 300, 500.0),
    ]


@pytest.fixture
def link(airframe, tmp_path):
    return Link(airframe, tmp_path)


def _acks(link):
    return [(a.type, a.mission_type) for a in link.take("MISSION_ACK")]


def _rows_of(items):
    return [(m.frame, m.command, m.param1, m.x, m.y, m.z) for m in items]


def test_three_types_upload_download_clear_each_with_its_own_store(link):
    link.upload(local_items())
    link.upload(fence_rows(), mission_type=FENCE)
    link.upload(rally_rows(), mission_type=RALLY)
    assert _acks(link) == [(0, 0), (0, FENCE), (0, RALLY)]
    fence, rally = link.download(FENCE), link.download(RALLY)
    assert [m.mission_type for m in fence + rally] == [FENCE] * 9 + [RALLY] * 2
    assert _rows_of(fence) == [(r[0], r[1], r[2], r[6], r[7], r[8]) for r in fence_rows()]
    assert _rows_of(rally) == [(r[0], r[1], r[2], r[6], r[7], r[8]) for r in rally_rows()]
    assert len(link.download()) == len(local_items())  # the mission untouched by the others
    # clear one type: only that one
    link.p.on_clear_all(_msg(mavlink.MAVLink_mission_clear_all_message, 1, 1, RALLY), None)
    assert _acks(link) == [(0, RALLY)]
    assert link.download(RALLY) == [] and len(link.download(FENCE)) == 9 and len(link.download()) == 5
    # MISSION_CLEAR_ALL of type ALL: all three
    link.p.on_clear_all(_msg(mavlink.MAVLink_mission_clear_all_message, 1, 1, ALL), None)
    assert _acks(link) == [(0, ALL)]
    assert link.download(FENCE) == [] and link.download() == [] and link.download(RALLY) == []


def test_fence_and_rally_persist_through_the_node_stores(tmp_path):
    from autopilot.missions.fence_rally import validate_fence, validate_rally
    from autopilot.missions.mission import MissionStore

    items = [
        MissionItem(i, r[0], r[1], 0, 1, r[2], r[3], r[4], r[5], r[6], r[7], r[8]) for i, r in enumerate(fence_rows())
    ]
    MissionStore(tmp_path / "fence.json", validate=validate_fence).replace(items)
    again = MissionStore(tmp_path / "fence.json", validate=validate_fence)
    assert again.items == items and again.load_warning == ""
    # a fence file is no valid rally list: refused at load, with a warning (not flown on)
    (tmp_path / "rally.json").write_bytes((tmp_path / "fence.json").read_bytes())
    bad = MissionStore(tmp_path / "rally.json", validate=validate_rally)
    assert bad.items == [] and "invalid" in bad.load_warning


@pytest.mark.parametrize(
    "rows, mission_type, result, words",
    [
        (
            [(FRAME_GLOBAL_INT, FENCE_POLYGON_VERTEX_INCLUSION, 4, 0, 0, 0, LAT, LON, 0)] * 3,
            FENCE,
            mavlink.MAV_MISSION_INVALID_PARAM1,
            "a polygon of 4 vertices",
        ),
        (
            [(FRAME_GLOBAL_INT, FENCE_POLYGON_VERTEX_INCLUSION, 2, 0, 0, 0, LAT, LON, 0)] * 2,
            FENCE,
            mavlink.MAV_MISSION_ERROR,
            "too few vertices",
        ),  # PX4's code
        (
            [(FRAME_GLOBAL_INT, FENCE_POLYGON_VERTEX_INCLUSION, 3, 0, 0, 0, LAT, LON, 0)] * 2
            + [(FRAME_GLOBAL_INT, FENCE_POLYGON_VERTEX_EXCLUSION, 3, 0, 0, 0, LAT, LON, 0)],
            FENCE,
            mavlink.MAV_MISSION_INVALID_PARAM1,
            "consecutive",
        ),
        (
            [(FRAME_GLOBAL_INT, FENCE_CIRCLE_INCLUSION, -5.0, 0, 0, 0, LAT, LON, 0)],
            FENCE,
            mavlink.MAV_MISSION_INVALID_PARAM1,
            "radius",
        ),
        (
            [(FRAME_GLOBAL_INT, FENCE_CIRCLE_EXCLUSION, math.nan, 0, 0, 0, LAT, LON, 0)],
            FENCE,
            mavlink.MAV_MISSION_INVALID_PARAM1,
            "radius",
        ),
        (
            [(FRAME_LOCAL_NED, FENCE_CIRCLE_INCLUSION, 10.0, 0, 0, 0, 1.0, 2.0, 0)],
            FENCE,
            mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
            "frame",
        ),
        (
            [(FRAME_GLOBAL_INT, FENCE_CIRCLE_INCLUSION, 10.0, 0, 0, 0, 95 * 10**7, LON, 0)],
            FENCE,
            mavlink.MAV_MISSION_INVALID_PARAM5_X,
            "latitude",
        ),
        (
            [(FRAME_GLOBAL_INT, NAV_WAYPOINT, 0, 0, 0, 0, LAT, LON, 10)],
            FENCE,
            mavlink.MAV_MISSION_UNSUPPORTED,
            "not a fence item",
        ),
        (
            [(FRAME_GLOBAL_INT, FENCE_CIRCLE_INCLUSION, 10.0, 0, 0, 0, LAT, LON, 0)],
            RALLY,
            mavlink.MAV_MISSION_UNSUPPORTED,
            "not NAV_RALLY_POINT",
        ),
        (
            [(FRAME_GLOBAL_INT, RALLY_POINT, 0, 0, 0, 0, LAT, 181 * 10**7, 10)],
            RALLY,
            mavlink.MAV_MISSION_INVALID_PARAM6_Y,
            "longitude",
        ),
        (
            [(FRAME_GLOBAL_INT, RALLY_POINT, 0, 0, 0, 0, LAT, LON, math.nan)],
            RALLY,
            mavlink.MAV_MISSION_INVALID_PARAM7,
            "altitude",
        ),
        (
            [(FRAME_LOCAL_NED, RALLY_POINT, 0, 0, 0, 0, 1.0, 1.0, -5.0)],
            RALLY,
            mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
            "frame",
        ),
    ],
    ids=[
        "polygon short",
        "polygon of 2",
        "polygon kinds mixed",
        "circle radius negative",
        "circle radius NaN",
        "fence local frame",
        "fence latitude",
        "waypoint in fence",
        "circle in rally",
        "rally longitude",
        "rally altitude NaN",
        "rally local frame",
    ],
)
def test_bad_fence_and_rally_items_are_refused_with_their_code(link, rows, mission_type, result, words):
    link.upload(fence_rows() if mission_type == FENCE else rally_rows(), mission_type=mission_type)
    link.take("MISSION_ACK")
    link.texts.clear()
    link.upload(rows, mission_type=mission_type)
    assert _acks(link) == [(result, mission_type)]
    assert any(words in t for t in link.texts), link.texts
    assert len(link.download(mission_type)) == (9 if mission_type == FENCE else 2)  # the old one kept


def test_capabilities_and_rtl_type():
    assert CAPABILITIES & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    assert CAPABILITIES & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    from autopilot.system.params import ParamStore

    p = ParamStore(1.0)
    assert p.get_int("RTL_TYPE") == 0
    for value in range(7):  # PX4's RTL_TYPE values 0-6, all accepted
        p.set("RTL_TYPE", value)
        assert p.get_int("RTL_TYPE") == value
    for bad in (-1, 7, 2.5):  # not one of PX4's values: refused, the old value kept
        with pytest.raises(ParamError):
            p.set("RTL_TYPE", bad)
    assert p.get_int("RTL_TYPE") == 6


def test_download_during_an_upload_has_one_clear_outcome(link):
    link.upload(local_items())
    link.take("MISSION_ACK")
    # another ground station asks for the mission while this one uploads: refused, said, the upload goes on
    link.upload(local_items(), stop_after=2)
    link.texts.clear()
    link.p.on_request_list(_msg(mavlink.MAVLink_mission_request_list_message, 1, 1, 0, sender=OTHER), None)
    assert link.take("MISSION_COUNT") == []
    acks = link.take("MISSION_ACK")
    assert [(a.type, a.target_system) for a in acks] == [(mavlink.MAV_MISSION_DENIED, OTHER[0])]
    assert any("upload is in progress" in t for t in link.texts)
    assert link.p._upload is not None
    # the uploader itself asks for a download: its upload is abandoned (said, acked), the old mission served
    link.texts.clear()
    got = link.download()
    assert [(a.type, a.target_system) for a in link.take("MISSION_ACK")] == [
        (mavlink.MAV_MISSION_OPERATION_CANCELLED, GCS[0])
    ]
    assert any("abandoned" in t for t in link.texts) and link.p._upload is None
    assert [m.command for m in got] == [r[1] for r in local_items()]


def test_return_destination_is_the_closest_of_home_and_rally_points():
    origin = (47.3977420, 8.5455940, 488.0)
    home = (0.0, 0.0, 0.0)
    lat, lon, _ = ned_to_geodetic(origin, 30.0, 0.0, 0.0)
    rally = MissionItem(
        0, FRAME_GLOBAL_RELATIVE_ALT_INT, RALLY_POINT, 0, 1, 0, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), 10.0
    )
    points = (rally_ned(rally, origin, home),)
    plan = direct_home_or_rally(ReturnContext((25.0, 0.0, -5.0), home, points))
    assert plan.index == 0 and plan.destination == pytest.approx((30.0, 0.0, -10.0), abs=0.02)
    assert direct_home_or_rally(ReturnContext((10.0, 0.0, -5.0), home, points)).name == "home"  # home closer
    assert direct_home_or_rally(ReturnContext((25.0, 0.0, -5.0), home)).destination == home


def test_rtl_lands_at_the_closest_rally_point(airframe):
    """Goto 12 m north, RTL: the rally point 15 m north, 3 m east is closer than home; it lands there."""
    link = Link(airframe)
    v = link.v
    v.run(0.3)
    c = v.commander
    lat, lon, _ = ned_to_geodetic(c.origin, 15.0, 3.0, 0.0)
    link.upload(
        [(FRAME_GLOBAL_RELATIVE_ALT_INT, RALLY_POINT, 0, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), 5.0)],
        mission_type=RALLY,
    )
    assert _acks(link) == [(0, RALLY)]
    assert c.arm().ok and c.nav_commands.takeoff().ok
    v.run(5.0)
    assert c.nav_commands.reposition((12.0, 0.0, -3.0), None, None).ok
    while v.plant.state.position[0] < 11.5 and v.plant.time < 20.0:
        v.run(0.5)
    assert c.set_mode(Mode.RTL).ok
    end = v.plant.time + 40.0
    while c.armed and v.plant.time < end:
        v.run(0.5)
    assert not c.armed, v.texts()[-5:]
    p = v.plant.state.position
    assert math.hypot(p[0] - 15.0, p[1] - 3.0) < 0.3, p
    assert "Returning to rally point 0" in v.texts() and "Landing at rally point 0" in v.texts()
