"""The vehicle side of the mission protocol, in process (the wire is tested in
test_missions_gcs.py), and mission execution on the in-process vehicle."""

import math

import pytest

from autopilot.missions.mission import (
    DO_CHANGE_SPEED,
    DO_JUMP,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_LOCAL_NED,
    FRAME_MISSION,
    NAV_LAND,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    MissionStore,
    SmoothLeg,
)
from autopilot.mavlink.mission_protocol import RETRY_S, TIMEOUT_S, MissionProtocol
from autopilot.system.events import MissionItemReached
from conftest import NOTES_LATERAL_SS
from autopilot.system.modes import LandedState, Mode
from trisitl.headless import SimulatedVehicle
from trisitl_foundation.mavlink_io import mavlink

GCS = (255, 190)


def _msg(cls, *args, sender=GCS):
    m = cls(*args)
    m._header = mavlink.MAVLink_header(m.id, srcSystem=sender[0], srcComponent=sender[1])
    return m


def local_items():
    return [
        (FRAME_LOCAL_NED, NAV_TAKEOFF, 0, 0, 0, math.nan, 0.0, 0.0, -3.0),
        (FRAME_LOCAL_NED, NAV_WAYPOINT, 0, 0.5, 0, math.nan, 4.0, 0.0, -3.0),
        (FRAME_MISSION, DO_CHANGE_SPEED, 1, 1.5, -1, 0, 0, 0, 0),
        (FRAME_LOCAL_NED, NAV_WAYPOINT, 0, 0.5, 0, 90.0, 4.0, 3.0, -4.0),
        (FRAME_MISSION, NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0),
    ]


class Link:
    """The mission protocol of a new vehicle (RTL_RETURN_ALT 5 m), or of ``vehicle``: its messages out and
    texts collected."""

    def __init__(self, airframe, tmp_path=None, vehicle=None):
        store = MissionStore(tmp_path / "mission.json" if tmp_path else None)
        self.v = vehicle or SimulatedVehicle(airframe, param_overrides={"RTL_RETURN_ALT": 5.0}, mission_store=store)
        self.out = []
        self.texts = []
        self.p = MissionProtocol(
            self.v.commander, lambda ctx, m: self.out.append(m), lambda ctx, s, t: self.texts.append(t)
        )

    def take(self, name):
        got = [m for m in self.out if m.get_type() == name]
        self.out = [m for m in self.out if m.get_type() != name]
        return got

    def fly(self, rows):
        """Upload ``rows``, arm and start the mission; the vehicle."""
        self.upload(rows)
        v = self.v
        v.run(0.3)
        assert v.commander.arm().ok and v.commander.set_mode(Mode.MISSION).ok
        return v

    def upload(self, rows, stop_after=None, mission_type=0):
        self.p.on_count(_msg(mavlink.MAVLink_mission_count_message, 1, 1, len(rows), mission_type), None)
        for seq, row in enumerate(rows):
            req = self.take("MISSION_REQUEST_INT")
            if not req:
                break
            assert req[-1].seq == seq and req[-1].mission_type == mission_type
            if stop_after is not None and seq >= stop_after:
                return
            frame, cmd, p1, p2, p3, p4, x, y, z = row
            # MISSION_ITEM_INT: global x/y in degE7, local x/y in metres * 1e4, MAV_FRAME_MISSION's as they are
            x, y = (int(x), int(y)) if frame in (5, 6, 0, 3, 2) else (int(round(x * 1e4)), int(round(y * 1e4)))
            self.p.on_item(
                _msg(
                    mavlink.MAVLink_mission_item_int_message,
                    1,
                    1,
                    seq,
                    frame,
                    cmd,
                    int(seq == 0),
                    1,
                    p1,
                    p2,
                    p3,
                    p4,
                    x,
                    y,
                    z,
                    mission_type,
                ),
                None,
                legacy=False,
            )

    def download(self, mission_type=0, sender=GCS):
        self.p.on_request_list(
            _msg(mavlink.MAVLink_mission_request_list_message, 1, 1, mission_type, sender=sender), None
        )
        count = self.take("MISSION_COUNT")[-1].count
        items = []
        for seq in range(count):
            self.p.on_request(
                _msg(mavlink.MAVLink_mission_request_int_message, 1, 1, seq, mission_type), None, legacy=False
            )
            items.append(self.take("MISSION_ITEM_INT")[-1])
        return items


@pytest.fixture
def link(airframe, tmp_path):
    return Link(airframe, tmp_path)


def test_upload_download_round_trip(link):
    link.upload(local_items())
    ack = link.take("MISSION_ACK")
    assert [a.type for a in ack] == [mavlink.MAV_MISSION_ACCEPTED] and ack[0].target_system == GCS[0]
    got = link.download()
    assert [
        (m.frame, m.command, m.param1, m.param2, m.param4 if math.isfinite(m.param4) else "nan", m.x, m.y, m.z)
        for m in got
    ] == [
        (
            r[0],
            r[1],
            r[2],
            r[3],
            r[5] if math.isfinite(r[5]) else "nan",
            int(round(r[6] * 1e4)),
            int(round(r[7] * 1e4)),
            r[8],
        )
        for r in local_items()
    ]
    assert [m.seq for m in got] == list(range(5)) and got[0].current == 1


def test_interrupted_and_refused_uploads_keep_the_old_mission(link):
    link.upload(local_items())
    link.take("MISSION_ACK")
    old = link.download()
    # interrupted after 2 items: the vehicle re-requests every RETRY_S, then gives up after PX4's 5 s
    # of silence (plant clock), keeping the old mission, and says so
    link.upload(local_items(), stop_after=2)
    link.texts.clear()
    dt = 0.125  # exact in binary: 40 steps are 5 s
    for _ in range(int(round(TIMEOUT_S / dt)) - 1):
        link.v.commander.time += dt
        link.p.tick()
    assert link.take("MISSION_ACK") == []  # 4.875 s: still waiting
    link.v.commander.time += dt
    link.p.tick()
    assert [a.type for a in link.take("MISSION_ACK")] == [mavlink.MAV_MISSION_OPERATION_CANCELLED]
    assert [r.seq for r in link.take("MISSION_REQUEST_INT")] == [2] * int(TIMEOUT_S // RETRY_S)  # re-requests
    assert any("abandoned" in t and "previous mission kept" in t for t in link.texts), link.texts
    assert [m.command for m in link.download()] == [m.command for m in old]
    # an unsupported item (DO_DIGICAM_CONTROL) is refused and named
    rows = local_items()
    rows[1] = (FRAME_MISSION, mavlink.MAV_CMD_DO_DIGICAM_CONTROL, 0, 0, 0, 0, 0, 0, 0)
    link.upload(rows)
    assert [a.type for a in link.take("MISSION_ACK")] == [mavlink.MAV_MISSION_UNSUPPORTED]
    assert any("item 1" in t and str(mavlink.MAV_CMD_DO_DIGICAM_CONTROL) in t for t in link.texts)
    assert [m.command for m in link.download()] == [m.command for m in old]
    # an item out of sequence ends the upload with INVALID_SEQUENCE
    link.p.on_count(_msg(mavlink.MAVLink_mission_count_message, 1, 1, 3, 0), None)
    link.p.on_item(
        _msg(mavlink.MAVLink_mission_item_int_message, 1, 1, 2, 1, NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 10000, 10000, -3, 0),
        None,
        legacy=False,
    )
    assert [a.type for a in link.take("MISSION_ACK")] == [mavlink.MAV_MISSION_INVALID_SEQUENCE]
    # non-finite altitude, latitude out of range
    rows = local_items()
    rows[1] = (FRAME_LOCAL_NED, NAV_WAYPOINT, 0, 0, 0, 0, 1.0, 1.0, math.nan)
    link.upload(rows)
    assert [a.type for a in link.take("MISSION_ACK")] == [mavlink.MAV_MISSION_INVALID_PARAM7]
    rows[1] = (FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_WAYPOINT, 0, 0, 0, 0, 95e7, 8e7, 10.0)
    link.upload(rows)
    assert [a.type for a in link.take("MISSION_ACK")] == [mavlink.MAV_MISSION_INVALID_PARAM5_X]
    assert [m.command for m in link.download()] == [m.command for m in old]


def test_an_unknown_mission_type_is_refused_honestly(link):
    link.upload(local_items(), mission_type=7)
    assert [a.type for a in link.take("MISSION_ACK")] == [mavlink.MAV_MISSION_UNSUPPORTED]
    link.p.on_request_list(_msg(mavlink.MAVLink_mission_request_list_message, 1, 1, 7), None)
    assert link.take("MISSION_ACK")[0].type == mavlink.MAV_MISSION_UNSUPPORTED


def test_legacy_float_items_are_accepted_and_answered_in_kind(link):
    link.p.on_count(_msg(mavlink.MAVLink_mission_count_message, 1, 1, 1, 0), None)
    link.take("MISSION_REQUEST_INT")
    link.p.on_item(
        _msg(
            mavlink.MAVLink_mission_item_message,
            1,
            1,
            0,
            FRAME_GLOBAL_RELATIVE_ALT_INT - 3,
            NAV_WAYPOINT,
            1,
            1,
            0,
            0,
            0,
            math.nan,
            47.3978,
            8.5457,
            10.0,
        ),
        None,
        legacy=True,
    )
    assert link.take("MISSION_ACK")[0].type == mavlink.MAV_MISSION_ACCEPTED
    link.p.on_request(_msg(mavlink.MAVLink_mission_request_message, 1, 1, 0, 0), None, legacy=True)
    item = link.take("MISSION_ITEM")[0]
    assert item.x == pytest.approx(47.3978, abs=1e-7) and item.y == pytest.approx(8.5457, abs=1e-7)
    assert link.download()[0].x == 473978000


def test_count_zero_and_clear_all_empty_the_mission(link):
    link.upload(local_items())
    link.p.on_clear_all(_msg(mavlink.MAVLink_mission_clear_all_message, 1, 1, 0), None)
    assert link.take("MISSION_ACK")[-1].type == mavlink.MAV_MISSION_ACCEPTED
    assert link.download() == []


def test_mission_persists(airframe, tmp_path):
    a = Link(airframe, tmp_path)
    a.upload(local_items())
    b = Link(airframe, tmp_path)
    assert [m.command for m in b.download()] == [r[1] for r in local_items()]


def test_smooth_leg_is_jerk_limited_and_arrives():
    leg = SmoothLeg((0, 0, 0), (10, 0, 0), 3.0, 2.0, 4.0)
    prev_a, worst_jerk = 0.0, 0.0
    t, dt = 0.0, 0.001
    while t <= leg.duration + 0.01:
        p, v, a = leg.sample_full(t)
        assert 0.0 <= v[0] <= 3.0 + 1e-9 and abs(a[0]) <= 2.0 + 1e-9
        worst_jerk = max(worst_jerk, abs(a[0] - prev_a) / dt)
        prev_a = a[0]
        t += dt
    assert p == (10, 0, 0) and worst_jerk <= 4.0 + 1e-6
    short = SmoothLeg((0, 0, 0), (0.2, 0, 0), 3.0, 2.0, 4.0)  # too short to reach the limits
    assert short.sample_full(short.duration)[0] == (0.2, 0, 0) and short.v < 3.0


def test_four_waypoint_mission_with_rtl_flies_and_lands_at_home(airframe):
    link = Link(airframe)
    link.upload(local_items())
    v = link.v
    v.run(0.3)
    assert v.commander.set_mode(Mode.MISSION).ok  # disarmed: mode set, starts on arming
    assert v.commander.arm().ok
    reached = []
    seen_events = [0]

    def each(s):  # where the vehicle was when each MISSION_ITEM_REACHED went out
        reached.extend(
            (ev.seq, s.plant.state.position)
            for _, ev in s.events[seen_events[0] :]
            if isinstance(ev, MissionItemReached)
        )
        seen_events[0] = len(s.events)

    v.run(80.0, each)
    assert [r[0] for r in reached] == [0, 1, 2, 3, 4]
    assert math.dist(reached[1][1], (4.0, 0.0, -3.0)) < 0.5  # within the acceptance radius param2
    assert math.dist(reached[3][1], (4.0, 3.0, -4.0)) < 0.5
    assert v.plant.on_ground and not v.commander.armed and v.commander.landed is LandedState.ON_GROUND
    assert math.hypot(*v.plant.state.position[:2]) < 1.0
    assert v.commander.plans.mission_state() == "complete"


def test_hold_pauses_and_mission_resumes(airframe):
    link = Link(airframe)
    v = link.fly(local_items())
    for _ in range(100):  # the takeoff done: on the leg to item 1 (flown through toward item 3)
        if v.commander.mission.store.current == 1:
            break
        v.run(0.1)
    v.run(1.0)
    assert v.commander.mission.store.current == 1
    v.commander.set_mode(Mode.HOLD)
    v.run(3.0)
    here = v.plant.state.position
    v.run(2.0)
    assert math.dist(here, v.plant.state.position) < 0.1  # holding
    assert v.commander.plans.mission_state() == "paused"
    v.commander.set_mode(Mode.MISSION)
    v.run(60.0)
    assert not v.commander.armed and v.commander.plans.mission_state() == "complete"


def test_do_jump_repeats(airframe):
    link = Link(airframe)
    rows = [
        (FRAME_LOCAL_NED, NAV_TAKEOFF, 0, 0, 0, math.nan, 0.0, 0.0, -3.0),
        (FRAME_LOCAL_NED, NAV_WAYPOINT, 0, 0.5, 0, math.nan, 2.0, 0.0, -3.0),
        (FRAME_LOCAL_NED, NAV_WAYPOINT, 0, 0.5, 0, math.nan, 0.0, 0.0, -3.0),
        (FRAME_MISSION, DO_JUMP, 1, 2, 0, 0, 0, 0, 0),
        (FRAME_LOCAL_NED, NAV_LAND, 0, 0, 0, math.nan, 0.0, 0.0, 0.0),
    ]
    v = link.fly(rows)
    v.run(60.0)
    seen = [ev.seq for _, ev in v.events if isinstance(ev, MissionItemReached)]
    assert seen == [0, 1, 2, 3, 1, 2, 3, 1, 2, 3, 4]
    assert not v.commander.armed


def test_enum_numbers_match_mavlink():
    import autopilot.missions.mission as M

    for name in (
        "UNSUPPORTED_FRAME",
        "UNSUPPORTED",
        "INVALID_PARAM1",
        "INVALID_PARAM2",
        "INVALID_PARAM5_X",
        "INVALID_PARAM6_Y",
        "INVALID_PARAM7",
    ):
        assert getattr(M, "MISSION_" + name) == getattr(mavlink, "MAV_MISSION_" + name), name
    for name in (
        "NAV_WAYPOINT",
        "NAV_LOITER_UNLIM",
        "NAV_LOITER_TIME",
        "NAV_RETURN_TO_LAUNCH",
        "NAV_LAND",
        "NAV_TAKEOFF",
        "DO_JUMP",
        "DO_CHANGE_SPEED",
    ):
        assert getattr(M, name) == getattr(mavlink, "MAV_CMD_" + name), name
    for name in ("GLOBAL", "LOCAL_NED", "MISSION", "GLOBAL_RELATIVE_ALT", "GLOBAL_INT", "GLOBAL_RELATIVE_ALT_INT"):
        assert getattr(M, "FRAME_" + name) == getattr(mavlink, "MAV_FRAME_" + name), name


def test_linear_reference_restarts_the_leg_after_a_hold(airframe):
    """With the paper's reference a hold at a waypoint must not make the next leg jump ahead."""
    link = Link(airframe)
    link.v.params.set("TRI_MIS_REF", 1)
    rows = [
        (FRAME_LOCAL_NED, NAV_TAKEOFF, 0, 0, 0, math.nan, 0.0, 0.0, -3.0),
        (FRAME_LOCAL_NED, NAV_WAYPOINT, 2.0, 0.5, 0, math.nan, 0.0, 0.0, -3.0),  # hold 2 s
        (FRAME_MISSION, DO_CHANGE_SPEED, 1, 0.5, -1, 0, 0, 0, 0),
        (FRAME_LOCAL_NED, NAV_WAYPOINT, 0, 0.5, 0, math.nan, 2.0, 0.0, -3.0),
        (FRAME_LOCAL_NED, NAV_WAYPOINT, 0, 0.5, 0, math.nan, 2.0, 2.0, -3.0),
        (FRAME_LOCAL_NED, NAV_LAND, 0, 0, 0, math.nan, 0.0, 0.0, 0.0),
    ]
    v = link.fly(rows)
    refs = []
    v.run(
        20.0,
        lambda s: (
            refs.append(s.commander.reference.position)
            if s.commander.reference is not None and s.commander.mission.store.current in (3, 4)
            else None
        ),
    )
    steps = [math.dist(a, b) for a, b in zip(refs, refs[1:])]
    assert max(steps) < 0.5 * 0.004 * 1.01  # never faster than the leg speed: no jump
    assert refs[0] == pytest.approx((0.0, 0.0, -3.0), abs=1e-6)


def test_a_mission_started_on_the_ground_without_a_takeoff_climbs_first(airframe):
    """MAVSDK's mission example: waypoints only, arm, start on the ground. PX4 (MIS_TKO_LAND_REQ 0)
    climbs straight up to the first item's altitude (at least MIS_TAKEOFF_ALT), then flies the items,
    and holds at the last one when no landing ends the mission."""
    link = Link(airframe)
    rows = [
        (FRAME_LOCAL_NED, NAV_WAYPOINT, 0, 0.5, 0, math.nan, 4.0, 0.0, -4.0),
        (FRAME_LOCAL_NED, NAV_WAYPOINT, 0, 0.5, 0, math.nan, 4.0, 3.0, -4.0),
    ]
    link.upload(rows)
    v = link.v
    v.run(0.3)
    assert v.commander.arm().ok and v.commander.set_mode(Mode.MISSION).ok
    drift = []
    v.run(
        4.0,
        lambda s: drift.append(math.hypot(*s.plant.state.position[:2])) if s.plant.state.position[2] > -3.5 else None,
    )
    # straight up while below the item's altitude: within the hover's own sideways offset (the tilted
    # tail thrust, g sin(delta) / k_x = 0.049 m, docs/flight-model.md) and 2 cm of climb transient
    assert max(drift) < NOTES_LATERAL_SS + 0.02
    assert "Mission: climbing to 4.0 m above home before item 0" in v.texts()
    v.run(20.0)
    reached = [ev.seq for _, ev in v.events if isinstance(ev, MissionItemReached)]
    assert reached == [0, 1]  # the climb is not an item
    assert v.commander.mode is Mode.HOLD and v.commander.armed and "Mission finished, holding" in v.texts()
    assert math.dist(v.plant.state.position, (4.0, 3.0, -4.0)) < 0.1


def test_a_low_first_waypoint_climbs_to_mis_takeoff_alt(airframe):
    link = Link(airframe)
    link.upload([(FRAME_LOCAL_NED, NAV_WAYPOINT, 0, 0.5, 0, math.nan, 2.0, 0.0, -1.0)])
    v = link.v
    v.run(0.3)
    assert v.commander.arm().ok and v.commander.set_mode(Mode.MISSION).ok
    top = []
    v.run(6.0, lambda s: top.append(-s.plant.state.position[2]))
    assert max(top) == pytest.approx(2.5, abs=0.1)  # MIS_TAKEOFF_ALT, then down to the item's 1 m
    assert "Mission: climbing to 2.5 m above home before item 0" in v.texts()
