"""PX4's mission feasibility check (autopilot/missions/mission_feasibility.py, docs/missions.md), in process:
uploads through the vehicle's mission protocol (MissionProtocol, no sockets), the checks' STATUSTEXTs
in PX4's words, MISSION_ACK ACCEPTED for what the protocol can store (PX4's), and Mission mode refused
for an infeasible mission; and fence uploads PX4 takes (a circle of radius 0: stored, left out of the
fence because home is not in it, as PX4's geofence does)."""

from __future__ import annotations

import math

import pytest

from autopilot.system.command_result import Result
from autopilot.missions.fence_rally import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_VERTEX_INCLUSION,
)
from autopilot.missions.mission import FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_WAYPOINT
from autopilot.missions.mission_feasibility import EARTH_RADIUS, check, great_circle
from autopilot.missions.geofence import Fence
from autopilot.system.modes import Mode
from test_mission_protocol import Link  # noqa: E402  (the in-process protocol driver)
from trisitl_foundation.geodesy import ned_to_geodetic
from trisitl_foundation.mavlink_io import mavlink

FENCE = mavlink.MAV_MISSION_TYPE_FENCE
SQUARE = ((-40.0, -40.0), (40.0, -40.0), (40.0, 40.0), (-40.0, 40.0))


@pytest.fixture
def link(airframe, tmp_path):
    lk = Link(airframe, tmp_path)
    lk.v.run(0.3)  # a position and a home
    return lk


def wp(origin, n, e, alt=5.0, frame=FRAME_GLOBAL_RELATIVE_ALT_INT):
    lat, lon, _ = ned_to_geodetic(origin, n, e, 0.0)
    return (frame, NAV_WAYPOINT, 0, 0.5, 0, math.nan, int(round(lat * 1e7)), int(round(lon * 1e7)), alt)


def fence_rows(origin, zones):
    """(command, [(n, e), ...]) polygons and (command, (n, e), radius) circles as upload rows."""
    rows = []
    for z in zones:
        pts, p1 = (z[1], float(len(z[1]))) if z[0] == FENCE_POLYGON_VERTEX_INCLUSION else ([z[1]], z[2])
        for n, e in pts:
            lat, lon, _ = ned_to_geodetic(origin, n, e, 0.0)
            rows.append((FRAME_GLOBAL_INT, z[0], p1, 0, 0, 0, int(round(lat * 1e7)), int(round(lon * 1e7)), 0.0))
    return rows


def acked(link, mission_type=0):
    return [(a.type, a.mission_type) for a in link.take("MISSION_ACK")] == [
        (mavlink.MAV_MISSION_ACCEPTED, mission_type)
    ]


def criticals(link):
    """The critical STATUSTEXTs said so far (a control step drains the vehicle's events)."""
    link.v.run(0.004)
    return [text for _, sev, text in link.v.statustexts() if sev == mavlink.MAV_SEVERITY_CRITICAL]


def test_first_waypoint_5000_km_away_warns_as_px4_and_the_vehicle_bounds_refuse_it(link):
    """PX4 (since its "Rework 1st waypoint check"): the upload is accepted, "First waypoint too far away:
    <d>m, <MIS_DIST_1WP> max" said (d: its great-circle distance from home), the mission stays valid.
    This vehicle's own bound (10 km from home, docs/safety.md) then refuses Mission mode, item named."""
    c = link.v.commander
    lat0, lon0, _ = ned_to_geodetic(c.origin, *c.home)
    south = math.degrees(5.0e6 / EARTH_RADIUS)  # 5,000 km due south along the meridian, on PX4's sphere
    link.upload(
        [
            (
                FRAME_GLOBAL_RELATIVE_ALT_INT,
                NAV_WAYPOINT,
                0,
                0.5,
                0,
                math.nan,
                int(round((lat0 - south) * 1e7)),
                int(round(lon0 * 1e7)),
                5.0,
            )
        ]
    )
    assert acked(link)
    (text,) = [t for t in criticals(link) if t.startswith("First waypoint too far away: ")]
    assert text in (
        "First waypoint too far away: 4999999m, 10000 max",
        "First waypoint too far away: 5000000m, 10000 max",
    )
    assert c.arm().ok
    r = c.set_mode(Mode.MISSION)
    assert (
        r.result is Result.DENIED
        and r.reason.startswith("Mission denied: item 0 NAV_WAYPOINT: ")
        and r.reason.endswith("km from home, beyond 10 km")
    )
    assert c.mode is Mode.HOLD and len(link.download()) == 1  # stored as uploaded, as PX4 keeps it


def test_mis_dist_1wp_only_warns_the_mission_still_flies(link):
    c = link.v.commander
    link.v.params.set("MIS_DIST_1WP", 20.0)
    row = wp(c.origin, 30.0, 0.0)
    lat0, lon0, _ = ned_to_geodetic(c.origin, *c.home)
    d = int(great_circle(lat0, lon0, row[6] * 1e-7, row[7] * 1e-7))
    assert 29 <= d <= 30
    link.upload([row])
    assert acked(link) and f"First waypoint too far away: {d}m, 20 max" in criticals(link)
    assert c.arm().ok and c.set_mode(Mode.MISSION).ok


def test_a_billion_metres_up_over_gf_max_ver_dist_is_px4s_geofence_violation(link):
    c = link.v.commander
    link.v.params.set("GF_MAX_VER_DIST", 50.0)
    link.upload([wp(c.origin, 5.0, 0.0, alt=1e9)])
    assert acked(link) and "Geofence violation for waypoint 1" in criticals(link)
    # over the fence's height but within this vehicle's 500 m: refused by PX4's check, the item counted from 1
    link.upload([wp(c.origin, 5.0, 0.0), wp(c.origin, 5.0, 5.0, alt=60.0)])
    assert acked(link) and "Geofence violation for waypoint 2" in criticals(link)
    assert c.arm().ok
    r = c.set_mode(Mode.MISSION)
    assert (r.result, r.reason) == (
        Result.DENIED,
        "Mission denied: Geofence violation for waypoint 2 (above GF_MAX_VER_DIST 50 m)",
    )
    assert c.mode is Mode.HOLD


def test_legs_crossing_an_exclusion_or_leaving_an_inclusion_fence_are_refused(link):
    c = link.v.commander
    link.upload(
        fence_rows(c.origin, [(FENCE_POLYGON_VERTEX_INCLUSION, SQUARE), (FENCE_CIRCLE_EXCLUSION, (20.0, 10.0), 4.0)]),
        mission_type=FENCE,
    )
    assert acked(link, FENCE)
    # both ends clear of the circle, the leg between them through it: waypoint 3's path (1-based, PX4's count)
    link.upload([wp(c.origin, 5.0, 0.0), wp(c.origin, 20.0, 0.0), wp(c.origin, 20.0, 20.0)])
    assert acked(link) and "Geofence breach on path to waypoint 3" in criticals(link)
    assert c.arm().ok
    r = c.set_mode(Mode.MISSION)
    assert r.reason == "Mission denied: Geofence breach on path to waypoint 3 (inside exclusion circle (fence item 4))"
    # a later waypoint outside the inclusion polygon: the leg to it leaves it
    link.upload([wp(c.origin, 5.0, 0.0), wp(c.origin, 60.0, 0.0)])
    assert acked(link) and "Geofence breach on path to waypoint 2" in criticals(link)
    assert c.set_mode(Mode.MISSION).reason == (
        "Mission denied: Geofence breach on path to waypoint 2 (outside inclusion polygon (fence item 0))"
    )
    assert c.mode is Mode.HOLD and len(link.download()) == 2  # PX4 keeps it stored, not valid


def test_a_feasible_mission_is_accepted_and_flies_and_a_new_fence_checks_it_again(link):
    c = link.v.commander
    link.upload([wp(c.origin, 5.0, 0.0), wp(c.origin, 5.0, 5.0)])
    assert acked(link) and criticals(link) == []
    assert c.arm().ok and c.set_mode(Mode.MISSION).ok
    assert c.set_mode(Mode.HOLD).ok
    # a fence uploaded after the mission: PX4 checks the stored mission again (its geofence changed)
    link.upload(fence_rows(c.origin, [(FENCE_CIRCLE_INCLUSION, (0.0, 0.0), 6.0)]), mission_type=FENCE)
    assert acked(link, FENCE) and "Geofence breach on path to waypoint 2" in criticals(link)
    assert c.set_mode(Mode.MISSION).result is Result.DENIED


def test_the_previous_mission_stays_after_a_refused_upload_and_a_refused_start(link):
    """What is already accepted is not lost: an upload the protocol refuses leaves the previous mission
    (and it still flies); a refused start leaves the mode and the stored mission as they were."""
    c = link.v.commander
    good = [wp(c.origin, 5.0, 0.0), wp(c.origin, 5.0, 5.0)]
    link.upload(good)
    assert acked(link)
    bad = [wp(c.origin, 5.0, 0.0), (FRAME_GLOBAL_INT, NAV_WAYPOINT, 0, 0.5, 0, math.nan, 95 * 10**7, 0, 5.0)]
    link.upload(bad)
    assert [a.type for a in link.take("MISSION_ACK")] == [mavlink.MAV_MISSION_INVALID_PARAM5_X]
    assert [(m.x, m.y) for m in link.download()] == [(r[6], r[7]) for r in good]
    assert c.arm().ok and c.set_mode(Mode.MISSION).ok


def test_check_is_pure_and_waits_for_home():
    origin = (47.4, 8.5, 500.0)
    lat, lon, _ = ned_to_geodetic(origin, 20000.0, 0.0, 0.0)
    from autopilot.missions.mission import MissionItem

    item = MissionItem(
        0, FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_WAYPOINT, 1, 1, 0, 0, 0, 0, int(lat * 1e7), int(lon * 1e7), 5
    )
    assert check([item], origin, None, Fence(), 10000.0) == []  # no home: PX4 waits
    (f,) = check([item], origin, (0.0, 0.0, 0.0), Fence(), 10000.0)
    d = int(f.text.split(": ")[1].split("m,")[0])  # 20 km on the ellipsoid, on PX4's sphere within 0.5 %
    assert not f.fatal and abs(d - 20000) < 100 and f.text.endswith("m, 10000 max")
    assert check([item], origin, (0.0, 0.0, 0.0), Fence(), 0.0) == []  # MIS_DIST_1WP 0: off


# =============================================================== fences
def test_mavsdk_geofence_example_upload_is_taken_and_its_empty_circle_ignored(link):
    """What MAVSDK's geofence example sends (a 4-vertex inclusion polygon around home and an inclusion
    circle of radius 0 at latitude 0, longitude 0): PX4 stores every item (MISSION_ACK ACCEPTED) and its
    geofence leaves the circle out, saying "Geofence invalid, doesn't contain Home position"."""
    c = link.v.commander
    poly = fence_rows(
        c.origin, [(FENCE_POLYGON_VERTEX_INCLUSION, ((-11.0, -8.0), (11.0, -8.0), (11.0, 8.0), (-11.0, 8.0)))]
    )
    circle = (FRAME_GLOBAL_INT, FENCE_CIRCLE_INCLUSION, 0.0, 0, 0, 0, 0, 0, 0.0)
    link.upload(poly + [circle], mission_type=FENCE)
    assert acked(link, FENCE)
    assert "Geofence invalid, doesn't contain Home position: inclusion circle (fence item 4) ignored" in criticals(link)
    assert len(link.download(FENCE)) == 5  # stored as sent, downloaded back
    fence = c.current_fence()
    assert [(z.inclusion, len(z.vertices)) for z in fence.zones] == [(True, 4)]
    assert fence.breach((0.0, 0.0, -3.0)) is None and fence.breach((15.0, 0.0, -3.0)) is not None


def test_a_mission_stored_before_home_is_checked_once_home_is_set(airframe):
    """PX4 checks a mission it could not check (no home yet: after a restart, the stored mission) as soon
    as home is valid; the findings are said then."""
    from autopilot.missions.mission import MissionItem, MissionStore
    from trisitl.headless import SimulatedVehicle

    store = MissionStore()
    origin_guess = (47.397742, 8.545594, 488.0)  # the SITL home; the check measures from the real one
    lat, lon, _ = ned_to_geodetic(origin_guess, 300.0, 0.0, 0.0)
    store.replace(
        [
            MissionItem(
                0,
                FRAME_GLOBAL_RELATIVE_ALT_INT,
                NAV_WAYPOINT,
                1,
                1,
                0,
                0.5,
                0,
                math.nan,
                int(round(lat * 1e7)),
                int(round(lon * 1e7)),
                5.0,
            )
        ]
    )
    v = SimulatedVehicle(airframe, param_overrides={"MIS_DIST_1WP": 100.0}, mission_store=store)
    v.run(0.3)
    texts = v.texts()
    assert "Home position set" in texts
    (warn,) = [t for t in texts if t.startswith("First waypoint too far away: ")]
    assert texts.index(warn) > texts.index("Home position set") and warn.endswith("m, 100 max")


def test_do_set_mode_to_mission_with_an_infeasible_mission_is_temporarily_rejected_as_px4(link):
    """PX4's commander answers every refused DO_SET_MODE / SET_MODE with TEMPORARILY_REJECTED (its
    user mode intention denied), whatever the reason; the reason is still said."""
    from autopilot.mavlink.commands import MAV_RESULT, set_px4_mode

    c = link.v.commander
    link.v.params.set("GF_MAX_VER_DIST", 50.0)
    link.upload([wp(c.origin, 5.0, 0.0, alt=60.0)])
    assert acked(link) and c.arm().ok
    r = set_px4_mode(c, 4, 4)  # PX4 custom mode AUTO / MISSION
    assert MAV_RESULT[r.result] == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert r.reason == "Mission denied: Geofence violation for waypoint 1 (above GF_MAX_VER_DIST 50 m)"
    assert c.mode is Mode.HOLD
    assert MAV_RESULT[set_px4_mode(c, 4, 3).result] == mavlink.MAV_RESULT_ACCEPTED  # AUTO / LOITER (Hold)
    assert set_px4_mode(c, 9, 0).result is Result.UNSUPPORTED  # no such PX4 main mode here
