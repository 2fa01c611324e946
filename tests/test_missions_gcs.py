"""Ground-station missions: file formats, the client protocol, and flights.

- Offline: ``.plan`` / ``QGC WPL 110`` round trips and errors
  (``gcs_scripts/mission_files.py``); the client protocol
  (``gcs_scripts/mission.py``) against a scripted vehicle on loopback UDP
  (resends, legacy MISSION_REQUEST, NACKs); the paper mission and its score
  (``gcs_scripts/fly_paper.py``).
- Against ``trisitl run --speed max`` (SitlPair): each starts by uploading a
  one-item mission, and fails there if the vehicle does not answer
  MISSION_COUNT with MISSION_REQUEST_INT or refuses the item.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")

from gcs_scripts import fly_paper  # noqa: E402
from gcs_scripts.mission import MissionClient, MissionError, fly, result_name  # noqa: E402
from gcs_scripts.mission_files import (  # noqa: E402
    CMD_DO_CHANGE_SPEED,
    CMD_DO_JUMP,
    CMD_NAV_LAND,
    CMD_NAV_LOITER_TIME,
    CMD_NAV_RETURN_TO_LAUNCH,
    CMD_NAV_TAKEOFF,
    CMD_NAV_WAYPOINT,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_LOCAL_NED,
    FRAME_MISSION,
    INT32_MAX,
    Mission,
    MissionFileError,
    MissionItem,
    format_plan,
    format_wpl,
    items_equal,
    parse_plan,
    parse_wpl,
    read_mission,
    write_mission,
)
from gcs_scripts.vehicle import Vehicle, mavlink, mavutil  # noqa: E402
from trisitl_foundation.geodesy import ned_to_geodetic  # noqa: E402
from trisitl_foundation.paper_trajectory import PAPER_WAYPOINTS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
HOME = (47.397742, 8.545594, 488.0)  # PX4's SITL home, trisitl's default
DIGICAM = mavlink.MAV_CMD_DO_DIGICAM_CONTROL  # 203: a command the vehicle does not fly


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["MAVLINK20"] = "1"
    return env


def _e7(n: float, e: float, home=HOME) -> tuple[int, int]:
    lat, lon, _ = ned_to_geodetic(home, n, e, 0.0)
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def sample_items(home=HOME) -> list[MissionItem]:
    """Every kind of item the formats must carry: global, relative, local, DO_ items, NaN, DO_JUMP."""
    R = FRAME_GLOBAL_RELATIVE_ALT_INT
    return [
        MissionItem(0, R, CMD_NAV_TAKEOFF, 1, 1, 0.0, 0.0, 0.0, math.nan, *_e7(0, 0, home), 4.0),
        MissionItem(1, FRAME_MISSION, CMD_DO_CHANGE_SPEED, 0, 1, 1.0, 1.5, -1.0, 0.0, 0.0, 0.0, 0.0),
        MissionItem(2, R, CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.3, 0.0, 90.0, *_e7(3, 0, home), 4.5),
        MissionItem(
            3, FRAME_GLOBAL_RELATIVE_ALT, CMD_NAV_WAYPOINT, 0, 1, 1.5, 0.3, 0.0, math.nan, *_e7(3, 3, home), 5.0
        ),
        MissionItem(4, FRAME_GLOBAL, CMD_NAV_LOITER_TIME, 0, 1, 2.0, 0.0, 0.0, 0.0, *_e7(0, 3, home), home[2] + 4.25),
        MissionItem(5, FRAME_LOCAL_NED, CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.25, 0.0, 0.0, 1.2345, -0.5, -4.0),
        MissionItem(6, FRAME_MISSION, CMD_DO_JUMP, 0, 1, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        MissionItem(7, FRAME_MISSION, CMD_NAV_RETURN_TO_LAUNCH, 0, 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    ]


# ================================================================== file formats
@pytest.mark.parametrize("suffix", [".plan", ".waypoints"])
def test_round_trip(tmp_path, suffix):
    items = sample_items()
    path = write_mission(tmp_path / f"m{suffix}", Mission(items, HOME))
    back = read_mission(path)
    assert items_equal(back.items, items), "\n".join(it.describe() for it in back.items)
    assert back.home == pytest.approx(HOME)
    again = write_mission(tmp_path / f"again{suffix}", back)
    assert again.read_text() == path.read_text()  # stable: the second write is byte-identical


def test_plan_conventions():
    text = format_plan(Mission(sample_items(), HOME))
    doc = json.loads(text)
    assert doc["fileType"] == "Plan" and doc["mission"]["plannedHomePosition"] == list(HOME)
    items = doc["mission"]["items"]
    assert [i["doJumpId"] for i in items] == list(range(1, 9))
    assert items[0]["params"][3] is None  # NaN yaw is null, as QGroundControl writes it
    assert items[0]["params"][4] == pytest.approx(HOME[0], abs=1e-7)
    assert items[6]["command"] == CMD_DO_JUMP and items[6]["params"][0] == 3  # target seq 2 = doJumpId 3
    assert all(i["type"] == "SimpleItem" and isinstance(i["autoContinue"], bool) for i in items)


def test_wpl_conventions():
    text = format_wpl(Mission(sample_items(), HOME))
    lines = text.splitlines()
    assert lines[0] == "QGC WPL 110"
    home = lines[1].split("\t")
    assert home[:4] == ["0", "1", "0", "16"] and float(home[8]) == pytest.approx(HOME[0])
    assert len(lines) == 2 + 8
    jump = lines[2 + 6].split("\t")
    assert jump[0] == "7" and jump[3] == str(CMD_DO_JUMP) and jump[4] == "3"  # file index of seq 2
    assert all(len(line.split("\t")) == 12 for line in lines[1:])


def test_reads_a_qgroundcontrol_plan(tmp_path):
    """A plan as QGroundControl 4 writes it (extra keys, frame 3, nulls, doJumpIds not 1..n)."""
    doc = {
        "fileType": "Plan",
        "groundStation": "QGroundControl",
        "version": 1,
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "cruiseSpeed": 15,
            "firmwareType": 12,
            "hoverSpeed": 5,
            "vehicleType": 2,
            "version": 2,
            "globalPlanAltitudeMode": 1,
            "plannedHomePosition": [47.3977419, 8.5455938, 488.1],
            "items": [
                {
                    "AMSLAltAboveTerrain": None,
                    "Altitude": 10,
                    "AltitudeMode": 1,
                    "autoContinue": True,
                    "command": 22,
                    "doJumpId": 10,
                    "frame": 3,
                    "params": [0, 0, 0, None, 47.3977, 8.5456, 10],
                    "type": "SimpleItem",
                },
                {
                    "autoContinue": True,
                    "command": 16,
                    "doJumpId": 11,
                    "frame": 3,
                    "params": [0, 0, 0, None, 47.3980, 8.5460, 10],
                    "type": "SimpleItem",
                },
                {
                    "autoContinue": True,
                    "command": 177,
                    "doJumpId": 12,
                    "frame": 2,
                    "params": [11, 2, 0, 0, 0, 0, 0],
                    "type": "SimpleItem",
                },
                {
                    "autoContinue": True,
                    "command": 20,
                    "doJumpId": 13,
                    "frame": 2,
                    "params": [0, 0, 0, 0, 0, 0, 0],
                    "type": "SimpleItem",
                },
            ],
        },
    }
    p = tmp_path / "qgc.plan"
    p.write_text(json.dumps(doc))
    m = read_mission(p)
    assert m.home == (47.3977419, 8.5455938, 488.1)
    assert [it.command for it in m.items] == [22, 16, 177, 20]
    assert (m.items[0].x, m.items[0].y, m.items[0].z) == (473977000, 85456000, 10.0)
    assert math.isnan(m.items[0].param4) and m.items[0].current == 1 and m.items[1].current == 0
    assert m.items[2].param1 == 1.0  # doJumpId 11 is seq 1
    assert m.items[3].frame == FRAME_MISSION


def test_examples_square_plan():
    m = read_mission(ROOT / "examples" / "square.plan")
    cmds = [it.command for it in m.items]
    assert cmds[0] == CMD_NAV_TAKEOFF and cmds[-1] == CMD_NAV_RETURN_TO_LAUNCH
    assert cmds.count(CMD_NAV_WAYPOINT) == 4
    assert m.home == pytest.approx(HOME)


def _plan_with(item_or_items) -> str:
    items = (
        item_or_items
        if isinstance(item_or_items, list)
        else [
            {
                "type": "SimpleItem",
                "command": 16,
                "frame": 3,
                "autoContinue": True,
                "params": [0, 0, 0, 0, 47.4, 8.5, 5],
            },
            item_or_items,
        ]
    )
    return json.dumps({"fileType": "Plan", "mission": {"items": items, "plannedHomePosition": list(HOME)}})


GOOD = {"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": True, "params": [0, 0, 0, 0, 47.4, 8.5, 5]}


@pytest.mark.parametrize(
    "text, where, words",
    [
        ('{"fileType": "Plan", "mission": {"items": [}', "line 1", "invalid JSON"),
        ('{\n "fileType": "Plan",\n "mission": {\n  "items": [1,,]}}', "line 4", "invalid JSON"),
        ('{"fileType": "Fence", "mission": {"items": []}}', "fileType", "Plan"),
        ('{"fileType": "Plan"}', "mission", "missing"),
        (_plan_with({"type": "ComplexItem", "complexItemType": "survey"}), "item 1", "ComplexItem 'survey'"),
        (_plan_with({**GOOD, "params": [0, 0, 0]}), "item 1", "7 numbers"),
        (_plan_with({**GOOD, "params": [0, 0, 0, "x", 47.4, 8.5, 5]}), "item 1", "params[3]"),
        (_plan_with({**GOOD, "command": "16"}), "item 1", "'command' must be an integer"),
        (_plan_with({**GOOD, "frame": 3.5}), "item 1", "'frame' must be an integer"),
        (_plan_with({**GOOD, "params": [0, 0, 0, 0, 91.0, 8.5, 5]}), "item 1", "latitude 91.0 out of range"),
        (_plan_with({**GOOD, "autoContinue": 1}), "item 1", "autoContinue"),
        (_plan_with({**GOOD, "type": "Waypoint"}), "item 1", "unknown item type"),
        (
            _plan_with(
                [
                    {**GOOD, "doJumpId": 1},
                    {**GOOD, "command": 177, "frame": 2, "doJumpId": 2, "params": [7, 1, 0, 0, 0, 0, 0]},
                ]
            ),
            "item 1",
            "doJumpId 7",
        ),
    ],
)
def test_malformed_plan(tmp_path, text, where, words):
    _assert_refused(tmp_path / "bad.plan", text, where, words)


def _assert_refused(path, text, where, words):
    """Reading ``text`` from ``path`` fails with a message naming the file, the place and the problem."""
    path.write_text(text)
    with pytest.raises(MissionFileError) as info:
        read_mission(path)
    msg = str(info.value)
    assert msg.startswith(str(path) + ": ") and where in msg and words in msg, msg


WPL_HOME = "0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488\t1"
WPL_WP = "\t0\t3\t16\t0\t0\t0\t0\t47.3978\t8.5456\t5\t1"


@pytest.mark.parametrize(
    "text, where, words",
    [
        ("QGC WPL 100\n" + WPL_HOME + "\n", "line 1", "QGC WPL 110"),
        ("QGC WPL 110\n" + WPL_HOME + "\n1\t0\t3\t16\t0\t0\n", "line 3", "12 tab-separated fields"),
        ("QGC WPL 110\n" + WPL_HOME + "\n1" + WPL_WP + "\n3" + WPL_WP + "\n", "line 4", "index 3, expected 2"),
        ("QGC WPL 110\n" + WPL_HOME + "\n1\t0\t3\t16\tabc\t0\t0\t0\t47.3\t8.5\t5\t1\n", "line 3", "p1 'abc'"),
        ("QGC WPL 110\n" + WPL_HOME + "\n1\t0\t3\t16\t0\t0\t0\t0\t47.3\t190\t5\t1\n", "line 3", "longitude"),
        ("QGC WPL 110\n" + WPL_HOME + "\n1\t0\t2\t177\t5\t1\t0\t0\t0\t0\t0\t1\n", "line 3", "DO_JUMP target"),
        ("QGC WPL 110\n" + WPL_HOME + "\n1\t2\t3\t16\t0\t0\t0\t0\t47.3\t8.5\t5\t1\n", "line 3", "current"),
    ],
)
def test_malformed_wpl(tmp_path, text, where, words):
    _assert_refused(tmp_path / "bad.waypoints", text, where, words)


def test_wpl_home_line_is_not_an_item():
    m = parse_wpl("QGC WPL 110\n" + WPL_HOME + "\n1" + WPL_WP + "\n2\t0\t2\t177\t1\t3\t0\t0\t0\t0\t0\t1\n")
    assert m.home == (47.397742, 8.545594, 488.0)
    assert [it.seq for it in m.items] == [0, 1] and m.items[0].current == 1
    assert m.items[1].param1 == 0.0  # file index 1 -> seq 0
    assert m.items[0].x == 473978000


def test_unknown_file_kind(tmp_path):
    p = tmp_path / "x.txt"
    p.write_text("hello\n")
    with pytest.raises(MissionFileError, match="neither"):
        read_mission(p)
    with pytest.raises(MissionFileError, match="No such file|not found|No such"):
        read_mission(tmp_path / "missing.plan")


def test_nan_coordinates_and_wire_encoding():
    it = parse_plan(_plan_with([{**GOOD, "params": [0, 0, 0, 0, None, None, 5]}])).items[0]
    assert (it.x, it.y) == (INT32_MAX, INT32_MAX)
    assert json.loads(format_plan(Mission([it], HOME)))["mission"]["items"][0]["params"][4:6] == [None, None]
    local = MissionItem(0, FRAME_LOCAL_NED, CMD_NAV_WAYPOINT, x=1.23456, y=-2.0, z=-3.0)
    assert local.wire_x_y() == (12346, -20000)  # MISSION_ITEM_INT: local metres * 1e4 (MAVLink spec)


def test_cli_malformed_file_exits_2(tmp_path):
    bad = tmp_path / "bad.plan"
    bad.write_text(_plan_with({"type": "ComplexItem", "complexItemType": "CorridorScan"}))
    for cmd in (["upload", str(bad)], ["fly", str(bad)]):
        r = subprocess.run(
            [sys.executable, "-m", "gcs_scripts.mission", *cmd, "--url", "udpin:127.0.0.1:0", "--timeout", "2"],
            cwd=ROOT,
            env=_env(),
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 2, r.stderr
        assert str(bad) in r.stderr and "item 1" in r.stderr and "ComplexItem" in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1


# =================================================== the protocol, scripted vehicle
class FakeVehicle(threading.Thread):
    """A scripted PX4-style mission server on loopback (pymavlink), with faults on request."""

    def __init__(
        self,
        port: int,
        legacy: bool = False,
        ignore_counts: int = 0,
        lose_request: int | None = None,
        refuse_command: int | None = None,
        stop_at: int | None = None,
    ):
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        self.legacy, self.ignore_counts, self.lose_request = legacy, ignore_counts, lose_request
        self.refuse_command, self.stop_at = refuse_command, stop_at
        self.mission: list = []
        self.current = 0
        self.incoming: list | None = None
        self.counts_seen = 0
        self.received: list[str] = []
        self._halt = threading.Event()

    def run(self):
        mav = self.conn.mav
        next_hb = 0.0
        while not self._halt.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.1
                mav.heartbeat_send(
                    mavlink.MAV_TYPE_TRICOPTER,
                    mavlink.MAV_AUTOPILOT_PX4,
                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    0,
                    mavlink.MAV_STATE_STANDBY,
                )
                mav.mission_current_send(self.current, len(self.mission), 0, 0)
            m = self.conn.recv_match(blocking=True, timeout=0.02)
            if m is None or m.get_type() == "BAD_DATA":
                continue
            self._handle(m)

    def _request(self, seq):
        src = (self.partner[0], self.partner[1])
        if self.legacy:
            self.conn.mav.mission_request_send(*src, seq)
        else:
            self.conn.mav.mission_request_int_send(*src, seq)

    def _handle(self, m):
        t = m.get_type()
        self.received.append(t)
        mav = self.conn.mav
        src = (m.get_srcSystem(), m.get_srcComponent())
        if t == "MISSION_COUNT":
            self.counts_seen += 1
            if self.counts_seen <= self.ignore_counts:
                return
            self.partner = src
            self.incoming = [None] * m.count
            if m.count == 0:
                self.mission = []
                mav.mission_ack_send(*src, mavlink.MAV_MISSION_ACCEPTED)
                return
            self._request(0)
        elif t == "MISSION_ITEM_INT" and self.incoming is not None:
            seq = m.seq
            if self.refuse_command is not None and m.command == self.refuse_command:
                self.incoming = None
                mav.mission_ack_send(*src, mavlink.MAV_MISSION_UNSUPPORTED)
                return
            first_time = self.incoming[seq] is None
            self.incoming[seq] = m
            nxt = seq + 1
            if self.stop_at is not None and nxt >= self.stop_at:
                return  # goes silent mid-transfer
            if nxt < len(self.incoming):
                if first_time and self.lose_request == nxt:
                    self.lose_request = None  # "lost": asked for again only when the client resends
                    return
                self._request(nxt)
            else:
                self.mission = self.incoming
                self.incoming = None
                mav.mission_ack_send(*src, mavlink.MAV_MISSION_ACCEPTED)
        elif t == "MISSION_REQUEST_LIST":
            mav.mission_count_send(*src, len(self.mission))
        elif t == "MISSION_REQUEST_INT":
            it = self.mission[m.seq]
            mav.mission_item_int_send(
                *src,
                it.seq,
                it.frame,
                it.command,
                it.current,
                it.autocontinue,
                it.param1,
                it.param2,
                it.param3,
                it.param4,
                it.x,
                it.y,
                it.z,
            )
        elif t == "MISSION_CLEAR_ALL":
            self.mission = []
            mav.mission_ack_send(*src, mavlink.MAV_MISSION_ACCEPTED)
        elif t == "MISSION_SET_CURRENT":
            if m.seq < len(self.mission):
                self.current = m.seq
                mav.mission_current_send(self.current, len(self.mission), 0, 0)
        elif t == "MISSION_ACK":
            pass

    def stop(self):
        self._halt.set()
        self.join(2)
        self.conn.close()


@pytest.fixture
def fake(request):
    port = free_udp_port()
    v = Vehicle(f"udpin:127.0.0.1:{port}", timeout=5)
    made = []

    def make(**kw):
        fv = FakeVehicle(port, **kw)
        fv.start()
        made.append(fv)
        v.connect(5)
        return fv, MissionClient(v, item_timeout=0.3, retries=4)

    yield make
    for fv in made:
        fv.stop()
    v.close()


@pytest.mark.sitl  # UDP to a scripted vehicle
@pytest.mark.parametrize(
    "kw",
    [{}, {"legacy": True}, {"ignore_counts": 2}, {"lose_request": 3}],
    ids=["plain", "legacy-MISSION_REQUEST", "lost-COUNT", "lost-request"],
)
def test_protocol_round_trip_scripted(fake, kw):
    fv, client = fake(**kw)
    items = sample_items()
    client.upload(items)
    assert len(fv.mission) == len(items) and all(m.get_type() == "MISSION_ITEM_INT" for m in fv.mission)
    back = client.download()
    assert items_equal(back, [it.as_wire() for it in items])
    if kw.get("legacy"):
        assert client.saw_legacy_request and not client.saw_request_int
    if kw.get("ignore_counts"):
        assert fv.counts_seen == 3
    client.set_current(3)
    client.clear()
    assert client.download() == []


@pytest.mark.sitl  # UDP to a scripted vehicle
def test_protocol_nack_names_the_result(fake):
    fv, client = fake(refuse_command=DIGICAM)
    items = sample_items()[:3] + [MissionItem(3, FRAME_MISSION, DIGICAM, 0, 1, 0, 0, 0, 0, 0.0, 0.0, 0.0)]
    with pytest.raises(MissionError) as info:
        client.upload(items)
    assert info.value.result == mavlink.MAV_MISSION_UNSUPPORTED
    assert "MAV_MISSION_UNSUPPORTED" in str(info.value)
    assert result_name(mavlink.MAV_MISSION_INVALID_SEQUENCE) == "MAV_MISSION_INVALID_SEQUENCE"


@pytest.mark.sitl  # UDP to a scripted vehicle
def test_protocol_silent_vehicle_times_out(fake):
    fv, client = fake(stop_at=2)
    t0 = time.monotonic()
    with pytest.raises(MissionError, match="no answer"):
        client.upload(sample_items()[:4])
    assert time.monotonic() - t0 < 0.3 * 6 + 1.5


@pytest.mark.sitl  # UDP to a scripted vehicle
def test_cli_against_scripted_vehicle(tmp_path):
    port = free_udp_port()
    fv = FakeVehicle(port)
    url = f"udpin:127.0.0.1:{port}"
    fv.start()
    try:

        def cli(*a):
            return subprocess.run(
                [sys.executable, "-m", "gcs_scripts.mission", *a, "--url", url, "--timeout", "20"],
                cwd=ROOT,
                env=_env(),
                capture_output=True,
                text=True,
                timeout=60,
            )

        r = cli("upload", str(ROOT / "examples" / "square.plan"))
        assert r.returncode == 0, r.stderr
        out = tmp_path / "down.plan"
        r = cli("download", "--out", str(out))
        assert r.returncode == 0, r.stderr
        assert items_equal(
            read_mission(out).items, [it.as_wire() for it in read_mission(ROOT / "examples" / "square.plan").items]
        )
        r = cli("clear")
        assert r.returncode == 0 and fv.mission == []
    finally:
        fv.stop()


# ======================================================= the paper mission, offline
def test_paper_mission_shape():
    items, corners = fly_paper.paper_mission(HOME, yaw_deg=0.0, offset=3.0, settle=5.0, hold=10.0, acceptance=0.25)
    cmds = [it.command for it in items]
    assert cmds[:2] == [CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT] and cmds[-1] == CMD_NAV_LAND
    assert cmds[2:-1] == [CMD_DO_CHANGE_SPEED, CMD_NAV_WAYPOINT] * (len(PAPER_WAYPOINTS) - 1)
    assert [it.seq for it in items] == list(range(len(items))) and items[0].current == 1
    wps = [it for it in items if it.command == CMD_NAV_WAYPOINT]
    assert all(it.frame == FRAME_GLOBAL_RELATIVE_ALT_INT and it.param2 == 0.25 for it in wps)
    assert [it.param1 for it in wps] == [5.0] + [0.0] * 5 + [10.0]
    assert [it.z for it in wps] == [3.0 - d for _, _, _, d in PAPER_WAYPOINTS]
    for k, sp in enumerate(it for it in items if it.command == CMD_DO_CHANGE_SPEED):
        (_, *a), (_, *b) = PAPER_WAYPOINTS[k], PAPER_WAYPOINTS[k + 1]
        assert sp.param2 == pytest.approx(math.dist(a, b) / 5.0, abs=2e-3)
        assert sp.frame == FRAME_MISSION
    for (t, n, e, d), (tc, nc, ec, dc) in zip(PAPER_WAYPOINTS, corners):
        assert tc == t and dc == d - 3.0
        assert abs(nc - n) < 0.006 and abs(ec - e) < 0.006  # degE7 rounding


def test_paper_score_matches_the_headless_definition():
    corners = [(t, n, e, d - 3.0) for t, n, e, d in PAPER_WAYPOINTS]
    ts = [i / 50.0 for i in range(0, 2001)]
    exact = [(t, *fly_paper.interpolate(corners, t)) for t in ts]
    assert fly_paper.rms_error(exact, corners, 7.0, 40.0) == (0.0, 1651)
    shifted = [(t, x + 0.03, y, z - 0.04) for t, x, y, z in exact]
    rms, n = fly_paper.rms_error(shifted, corners, 7.0, 40.0)
    assert rms == pytest.approx(0.05) and n == 1651
    assert fly_paper.interpolate(corners, 2.5) == pytest.approx((1.0, 0.0, -3.5))
    assert fly_paper.interpolate(corners, 35.0) == corners[-1][1:]


def test_paper_recorder_dates_the_start_from_the_target():
    items, corners = fly_paper.paper_mission(HOME)
    rec = fly_paper.Recorder(items, corners, first_wp_seq=1)
    p0 = (0.1, -0.2, -3.0)

    class M:
        def __init__(self, t, **kw):
            self._t, self.__dict__ = t, {**kw, "_t": t}

        def get_type(self):
            return self._t

    rec.feed(M("MISSION_CURRENT", seq=1))
    rec.feed(M("POSITION_TARGET_LOCAL_NED", time_boot_ms=10000, x=p0[0], y=p0[1], z=p0[2], vx=0, vy=0, vz=0))
    u = [c / rec.leg1_len for c in rec.leg1]
    s = 0.05  # 50 mm along the leg at 12.345 s
    rec.feed(M("MISSION_CURRENT", seq=3))
    rec.feed(
        M(
            "POSITION_TARGET_LOCAL_NED",
            time_boot_ms=12345,
            x=p0[0] + u[0] * s,
            y=p0[1] + u[1] * s,
            z=p0[2] + u[2] * s,
            vx=u[0] * rec.v1,
            vy=u[1] * rec.v1,
            vz=u[2] * rec.v1,
        )
    )
    assert rec.t0_source == "POSITION_TARGET_LOCAL_NED"
    assert rec.t0 == pytest.approx(12.345 - s / rec.v1)


def test_paper_start_fit_from_the_first_corner():
    """The vehicle's linear reference, updated at 60 Hz and sampled at 50 Hz: start and first point recovered."""
    items, corners = fly_paper.paper_mission(HOME)
    p0, t0 = (0.013, -0.007, -3.0), 100.0 + 1 / 480
    ref = [(t - corners[0][0] + t0, n + p0[0], e + p0[1], d - corners[0][3] + p0[2]) for t, n, e, d in corners]
    target = []
    for i in range(int(12 * 50)):
        t = 99.0 + i / 50.0 + (0.004 if i % 3 == 0 else 0.0)  # jittered sample times
        tick = t0 + math.floor((t - t0) * 60.0) / 60.0 if t >= t0 else t  # last control step
        p = fly_paper.interpolate(ref, tick)
        k = max(0, min(len(ref) - 2, int((tick - t0) // 5.0))) if tick >= t0 else None
        if k is None:
            vel = (0.0, 0.0, 0.0)
        else:
            (ta, *a), (tb, *b) = ref[k], ref[k + 1]
            vel = tuple((b[j] - a[j]) / (tb - ta) for j in range(3))
        target.append((t, *p, *vel))
    fit = fly_paper.fit_start(target, corners)
    assert fit is not None
    assert fit[0] == pytest.approx(t0, abs=1 / 240 + 1e-6)
    assert fit[1] == pytest.approx(p0, abs=1e-6)


# ===================================================== flights: trisitl run --speed max
from trisitl.testing import free_instance, free_udp_port  # noqa: E402


def pick_instance() -> int:
    return free_instance(150, 199)


def _start_pair(tmp: Path, **kw):
    from tests.sitl_helpers import SitlPair

    pair = SitlPair(tmp, instance=pick_instance(), **kw)
    pair.start(timeout=30)
    return pair


def _require_missions(pair) -> None:
    """Fail unless the vehicle answers MISSION_COUNT with MISSION_REQUEST_INT and takes a one-item mission
    (the caller stops ``pair``)."""
    client = MissionClient(pair.vehicle, item_timeout=1.0, retries=2)
    home = pair.vehicle.last["HOME_POSITION"]
    probe = [
        MissionItem(
            0, FRAME_GLOBAL_RELATIVE_ALT_INT, CMD_NAV_WAYPOINT, 1, 1, 0, 0.5, 0, 0, home.latitude, home.longitude, 3.0
        )
    ]
    try:
        client.upload(probe)
        client.clear()
    except MissionError as exc:
        answered = "after MISSION_REQUEST_INT" if client.saw_request_int else "no MISSION_REQUEST_INT for MISSION_COUNT"
        pytest.fail(f"the vehicle's mission protocol fails a one-item upload ({answered}): {exc}")
    assert client.saw_request_int, "the vehicle took the mission without asking for items by MISSION_REQUEST_INT"


def home_items(v: Vehicle, n_ned, alt: float, takeoff: bool = True, end=CMD_NAV_RETURN_TO_LAUNCH):
    home = v.last["HOME_POSITION"]
    geo = (home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3)
    R = FRAME_GLOBAL_RELATIVE_ALT_INT
    items = []
    if takeoff:
        items.append(MissionItem(0, R, CMD_NAV_TAKEOFF, 1, 1, 0, 0, 0, math.nan, home.latitude, home.longitude, alt))
    for n, e in n_ned:
        items.append(MissionItem(len(items), R, CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.3, 0.0, math.nan, *_e7(n, e, geo), alt))
    if end == CMD_NAV_RETURN_TO_LAUNCH:
        items.append(MissionItem(len(items), FRAME_MISSION, end, 0, 1, 0, 0, 0, 0, 0.0, 0.0, 0.0))
    elif end == CMD_NAV_LAND:
        items.append(MissionItem(len(items), R, end, 0, 1, 0, 0, 0, math.nan, home.latitude, home.longitude, 0.0))
    return items


@pytest.fixture(scope="module")
def sitl(tmp_path_factory):
    # the transfers' timeouts run on the plant's clock (5 s without an item abandons an upload): at 4x a
    # busy machine (CI's parallel workers) still gives this script over a second of wall time to answer
    pair = _start_pair(tmp_path_factory.mktemp("missions"), speed="4")
    try:
        _require_missions(pair)
        yield pair
    finally:
        pair.stop()


@pytest.mark.sitl
def test_sitl_upload_download_identical(sitl):
    v = sitl.vehicle
    client = MissionClient(v)
    items = home_items(v, [(2, 0), (2, 2), (0, 2)], 4.0) + [
        MissionItem(0, FRAME_MISSION, CMD_DO_CHANGE_SPEED, 0, 1, 1.0, 1.5, -1.0, 0.0, 0.0, 0.0, 0.0),
        MissionItem(
            0,
            FRAME_GLOBAL_RELATIVE_ALT_INT,
            CMD_NAV_LOITER_TIME,
            0,
            1,
            2.0,
            0,
            0,
            0,
            v.last["HOME_POSITION"].latitude,
            v.last["HOME_POSITION"].longitude,
            5.5,
        ),
        MissionItem(0, FRAME_LOCAL_NED, CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.25, 0.0, 0.0, 1.5, -0.5, -4.0),
        MissionItem(0, FRAME_MISSION, CMD_DO_JUMP, 0, 1, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        MissionItem(
            0,
            FRAME_GLOBAL_RELATIVE_ALT_INT,
            CMD_NAV_LAND,
            0,
            1,
            0,
            0,
            0,
            0,
            v.last["HOME_POSITION"].latitude,
            v.last["HOME_POSITION"].longitude,
            0.0,
        ),
    ]
    items = [MissionItem(**{**it.__dict__, "seq": i}) for i, it in enumerate(items)]
    client.upload(items)
    assert client.saw_request_int
    back = client.download()
    want = [it.as_wire() for it in items]
    assert items_equal(back, want), "\n".join(f"{a.describe()}\n{b.describe()}" for a, b in zip(want, back))


@pytest.mark.sitl
def test_sitl_clear(sitl):
    client = MissionClient(sitl.vehicle)
    client.upload(home_items(sitl.vehicle, [(1, 0)], 3.0))
    assert len(client.download()) == 3
    client.clear()
    assert client.download() == []


@pytest.mark.sitl
def test_sitl_set_current(sitl):
    v = sitl.vehicle
    client = MissionClient(v)
    items = home_items(v, [(1, 0), (1, 1), (0, 1)], 3.0)
    client.upload(items)
    client.set_current(2)
    assert client.current().seq == 2
    # a downloaded item's "current" flag is the vehicle's current item (PX4): it moved to item 2
    want = [MissionItem(**{**it.as_wire().__dict__, "current": int(it.seq == 2)}) for it in items]
    assert items_equal(client.download(), want)
    with pytest.raises(MissionError):
        MissionClient(v, item_timeout=0.5, retries=2).set_current(len(items) + 5)
    assert client.current().seq == 2


@pytest.mark.sitl
def test_sitl_interrupted_upload_keeps_the_old_mission(sitl):
    v = sitl.vehicle
    client = MissionClient(v)
    old = home_items(v, [(1, 0), (1, 1)], 3.0)  # 4 items
    client.upload(old)
    new = home_items(v, [(3, 0), (3, 3)], 6.0)  # 4 other items
    client.send_count(len(new))
    answered = []
    deadline = time.monotonic() + 10
    while len(answered) < 2 and time.monotonic() < deadline:
        m = v.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST"], 1.0)
        if m is not None and m.seq not in answered:
            client.send_item(new[m.seq])
            answered.append(m.seq)
    assert answered == [0, 1]
    # stop answering: the vehicle must give up on its own (its protocol timeout) and keep what it had
    end = v.recv("MISSION_ACK", 15.0, lambda m: m.type != mavlink.MAV_MISSION_ACCEPTED)
    deadline = time.monotonic() + 15
    while True:
        try:
            back = client.download()
            break
        except MissionError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)
    assert items_equal(back, [it.as_wire() for it in old]), (end, [b.describe() for b in back])


@pytest.mark.sitl
def test_sitl_unsupported_item_refused(sitl):
    v = sitl.vehicle
    client = MissionClient(v)
    old = home_items(v, [(1, 0)], 3.0)
    client.upload(old)
    bad = home_items(v, [(2, 0)], 3.0, end=None)
    bad.append(MissionItem(len(bad), FRAME_MISSION, DIGICAM, 0, 1, 0, 0, 0, 0, 0.0, 0.0, 0.0))
    with pytest.raises(MissionError) as info:
        client.upload(bad)
    assert info.value.result == mavlink.MAV_MISSION_UNSUPPORTED, result_name(info.value.result)
    assert items_equal(client.download(), [it.as_wire() for it in old])


@pytest.mark.sitl
def test_sitl_fly_square_with_rtl(tmp_path):
    pair = _start_pair(tmp_path, params={"RTL_RETURN_ALT": 4})
    try:
        _require_missions(pair)
        v = pair.vehicle
        items = home_items(v, [(4, 0), (4, 4), (0, 4), (0, 0)], 3.0)
        lines = []
        t0 = time.monotonic()
        res = fly(MissionClient(v), items, timeout=90, say=lines.append)
        wall = time.monotonic() - t0
        assert res.ok, f"{res.reason}\n" + "\n".join(lines[-30:])
        assert res.reached == list(range(len(items))), res.reached
        assert res.in_order
        assert res.distance_from_home_m is not None and res.distance_from_home_m < 1.0, res.distance_from_home_m
        assert not v.armed
        print(f"square mission: {wall:.1f} s wall, landed {res.distance_from_home_m:.2f} m from home")
    finally:
        pair.stop()


@pytest.mark.sitl
def test_sitl_fly_paper_json(tmp_path):
    pair = _start_pair(tmp_path, preset="paper")
    try:
        _require_missions(pair)
        url = pair.url
        pair.vehicle.close()  # free the port for the tool
        pair.vehicle = None
        out = tmp_path / "paper.json"
        t0 = time.monotonic()
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "gcs_scripts.fly_paper",
                "--ki",
                "1.2",
                "--json",
                str(out),
                "--url",
                url,
                "--timeout",
                "90",
            ],
            cwd=ROOT,
            env=_env(),
            capture_output=True,
            text=True,
            timeout=120,
        )
        wall = time.monotonic() - t0
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
        data = json.loads(out.read_text())
        rms = data["rms_position_error_after_7s_m"]
        headless = json.loads((ROOT / "docs" / "figures" / "paper" / "metrics.json").read_text())
        want = headless["trajectory_ki1.2"]["rms_position_error_after_7s_m"]
        # the mission over MAVLink tracks as `trisitl paper` does (the wire's quantisation of the truth and the
        # fitted start time are all that differ): within 10 % of the committed headless metric
        assert data["ok"] and abs(rms - want) <= 0.10 * want, (rms, want)
        assert data["k_i"] == 1.2 and data["samples"] > 300
        assert len(data["flown"]["t"]) == len(data["reference"]["t"]) > 0
        print(
            f"fly-paper k_i=1.2: rms_position_error_after_7s_m={rms:.4f} m "
            f"(tracking {data.get('rms_tracking_error_after_7s_m')}, t0 from {data['t0_source']}), {wall:.1f} s wall"
        )
    finally:
        pair.stop()


@pytest.mark.sitl
def test_sitl_mission_persists_across_an_autopilot_restart(tmp_path):
    state = tmp_path / "state"
    pair = _start_pair(tmp_path / "a", state_dir=state)
    try:
        v = pair.vehicle
        items = home_items(v, [(3, 0), (3, 3)], 4.0)
        MissionClient(v).upload(items)
        want = [it.as_wire() for it in items]
        plans = {t: _plan_items(v, t) for t in (mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY)}
        for t, plan in plans.items():  # the fence and rally points persist too (fence.json, rally.json)
            MissionClient(v, mission_type=t).upload(plan)
    finally:
        pair.stop()
    pair = _start_pair(tmp_path / "b", state_dir=state)  # a new autopilot process, the same state folder
    try:
        back = MissionClient(pair.vehicle).download()
        assert items_equal(back, want)
        for t, plan in plans.items():
            assert items_equal(MissionClient(pair.vehicle, mission_type=t).download(), [it.as_wire() for it in plan])
        cur = pair.vehicle.wait("MISSION_CURRENT", timeout=10)
        assert cur.total == len(items)
    finally:
        pair.stop()


def _plan_items(v: Vehicle, mission_type: int) -> list[MissionItem]:
    """A small plan of each type around home: a mission, a fence (a 3-vertex inclusion polygon and
    an exclusion circle), two rally points."""
    home = v.last["HOME_POSITION"]
    geo = (home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3)
    R = FRAME_GLOBAL_RELATIVE_ALT_INT
    if mission_type == mavlink.MAV_MISSION_TYPE_MISSION:
        return home_items(v, [(2, 0)], 3.0)
    if mission_type == mavlink.MAV_MISSION_TYPE_FENCE:
        vertices = [(50, -50), (50, 50), (-50, 0)]
        items = [
            MissionItem(
                i, R, mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 0, 1, 3.0, 0, 0, 0, *_e7(n, e, geo), 0.0
            )
            for i, (n, e) in enumerate(vertices)
        ]
        return items + [
            MissionItem(3, R, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 0, 1, 5.0, 0, 0, 0, *_e7(10, 10, geo), 0.0)
        ]
    return [
        MissionItem(i, R, mavlink.MAV_CMD_NAV_RALLY_POINT, 0, 1, 0, 0, 0, 0, *_e7(n, e, geo), 10.0)
        for i, (n, e) in enumerate([(20, 0), (0, -20)])
    ]


@pytest.mark.sitl
@pytest.mark.parametrize(
    "mission_type",
    [mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY],
    ids=["mission", "fence", "rally"],
)
def test_sitl_each_mission_type_uploads_downloads_and_clears(sitl, mission_type):
    """pymavlink, as QGroundControl moves plans: each type with its own count, items and acks; a
    clear of one type leaves the others."""
    v = sitl.vehicle
    others = [t for t in (0, 1, 2) if t != mission_type]
    for t in others:  # something of every other type on the vehicle
        MissionClient(v, mission_type=t).upload(_plan_items(v, t))
    client = MissionClient(v, mission_type=mission_type)
    items = _plan_items(v, mission_type)
    client.upload(items)
    back = client.download()
    assert items_equal(back, [it.as_wire() for it in items])
    client.clear()
    assert client.download() == []
    for t in others:
        assert len(MissionClient(v, mission_type=t).download()) == len(_plan_items(v, t))
        MissionClient(v, mission_type=t).clear()
