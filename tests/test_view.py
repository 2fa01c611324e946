"""The 3-D view without a browser (docs/view.md): the plant's truth datagram and its wall-clock pacing, what
the page's snapshot holds of a vehicle (its items in the scene, a fleet's offsets), the replay of a flight
log (slider, speed, pause), the viewer's server: the page and three.js served from the package, the
current state to a page the moment it connects, and the truth datagrams of a plant reaching it; the
viewer's MAVLink tap (the streams it asks for at wall rates) and the autopilot's view link it talks to."""

from __future__ import annotations

import asyncio
import io
import json
import math
import socket
import struct
import threading
import time
import urllib.request

import pytest

from gcs_scripts.vehicle import mavlink
from trisitl_foundation.airframe import load_airframe
from trisitl_foundation.geodesy import ned_to_geodetic
from trisitl_foundation.hil import DEFAULT_HOME
from trisitl_foundation.px4_modes import custom_mode
from trisitl_foundation.view_wire import VIEW_RATE_HZ, ViewPublisher, decode, encode, geometry_of
from trisitl.view import replay
from trisitl.view.replay import Player, ReplayError, log_events, tlog_events
from trisitl.view.server import STATIC, ViewServer
from trisitl.view.state import FENCE, MISSION, RALLY, Fleet

GEOM = geometry_of(load_airframe(None))
R = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def _truth(sysid=1, t=0.0, x=(0.0, 0.0, 0.0), tail=0.05, home=DEFAULT_HOME, wall=None, speed=1.0) -> dict:
    return decode(
        encode(
            sysid,
            sysid - 1,
            t,
            int(t * 250),
            speed,
            x,
            (0.0, 0.0, 0.0),
            (1.0, 0.0, 0.0, 0.0),
            (6000.0, 4300.0, 4300.0),
            tail,
            False,
            GEOM,
            (16.5, 0.99),
            home,
        )
    ) | ({} if wall is None else {"wall": wall})


def _item(seq, n, e, alt, command=mavlink.MAV_CMD_NAV_WAYPOINT, mission_type=MISSION, param1=0.0, home=DEFAULT_HOME):
    lat, lon, _ = ned_to_geodetic(home, n, e, 0.0)
    return mavlink.MAVLink_mission_item_int_message(
        1, 1, seq, R, command, 0, 1, param1, 0, 0, 0, int(round(lat * 1e7)), int(round(lon * 1e7)), alt, mission_type
    )


# ------------------------------------------------------------------ the truth datagram
def test_truth_datagram_round_trip_and_max_speed_sent_as_zero():
    d = decode(
        encode(
            7,
            6,
            12.3456789,
            3086,
            math.inf,
            (1.0, -2.0, -3.5),
            (0.1, 0.2, 0.3),
            (0.9, 0.1, 0.2, 0.3),
            (5000.0, 4000.0, 4100.0),
            -0.1234567,
            True,
            GEOM,
            None,
            DEFAULT_HOME,
        )
    )
    assert d["sysid"] == 7 and d["instance"] == 6 and d["step"] == 3086
    assert d["t"] == pytest.approx(12.345679, abs=1e-6)
    assert d["speed"] == 0.0  # max
    assert d["x"] == [1.0, -2.0, -3.5] and d["tail"] == pytest.approx(-0.12346)
    assert d["ground"] is True and d["battery"] is None and d["geom"] == GEOM
    assert decode(b"not json") is None and decode(b'{"sysid": "x"}') is None and decode(b"[1]") is None


def _hostile_datagrams(good: bytes) -> list[bytes]:
    """A good truth datagram broken every way a stray or hostile sender on the port could: each key
    missing or of another kind, numbers not finite, lists of the wrong length, not JSON, deep nesting."""
    obj = json.loads(good)
    bad = [b"", b"{", b"\xff\xfe", good[: len(good) // 2], b"[" * 100000, b"null", b'"x"', b"1e999"]
    wrong = ("1", None, [], {}, True, math.nan, math.inf, [1.0], [[1.0, 2.0, 3.0]], -1)
    for key in list(obj) + ["geom.l1", "geom.name", "battery"]:
        for value in wrong + ("missing",):
            o = json.loads(good)
            where, k = (o["geom"], key.split(".")[1]) if key.startswith("geom.") else (o, key)
            if value == "missing":
                where.pop(k, None)
            else:
                where[k] = value
            if decode(json.dumps(o).encode()) is not None:  # (a value of the key's own kind: -1 as an instance)
                continue
            bad.append(json.dumps(o).encode())
    bad.append(json.dumps({**obj, "sysid": 0}).encode())
    bad.append(json.dumps({**obj, "sysid": 256}).encode())
    return bad


class _Datagrams:
    """A socket whose recv hands out ``datagrams``, then would block."""

    def __init__(self, datagrams):
        self.datagrams = list(datagrams)

    def recv(self, _n):
        if not self.datagrams:
            raise BlockingIOError
        return self.datagrams.pop(0)


def test_hostile_truth_datagrams_are_ignored_and_the_view_keeps_its_vehicles():
    from trisitl.view.server import TruthPort

    good = encode(3, 2, 1.5, 375, 1.0, (1.0, 2.0, -3.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                  (5000.0, 5000.0, 5000.0), 0.05, False, GEOM, (12.1, 0.9), DEFAULT_HOME)  # fmt: skip
    hostile = _hostile_datagrams(good)
    assert len(hostile) > 150
    refused = [d for d in hostile if decode(d) is None]
    assert refused == hostile, [d[:80] for d in hostile if decode(d) is not None][:3]
    port = TruthPort.__new__(TruthPort)
    port.sock = _Datagrams([good, *hostile, good])
    fleet = Fleet()
    assert port.drain(fleet) == 2  # the two good ones, nothing of the rest
    assert list(fleet.vehicles) == [3]
    assert fleet.vehicles[3].truth["x"] == [1.0, 2.0, -3.0]
    fleet.snapshot()  # the page's view of it is whole


def test_geometry_is_the_airframes_arms():
    af = load_airframe(None)
    g = geometry_of(af)
    assert (g["l1"], g["l2"], g["l3"]) == (af.l1, af.l2, af.l3)
    assert g["servo_max"] == af.actuators.servo_angle_max and g["rpm_max"] == af.actuators.rotor_speed_max


def test_publisher_is_paced_by_the_wall_clock_at_30_hz_and_never_bursts_after_a_gap():
    pub = ViewPublisher(9, rate_hz=VIEW_RATE_HZ)  # port 9 (discard): nobody listens, as usual
    try:
        # a plant stepping every 0.1 ms of wall time (far faster than real time) for 2 s of wall time
        due = [k for k in range(20000) if pub.due(k * 1e-4)]
        assert len(due) == pytest.approx(2.0 * VIEW_RATE_HZ, abs=1)
        gaps = [(b - a) * 1e-4 for a, b in zip(due, due[1:])]
        assert min(gaps) == pytest.approx(1.0 / VIEW_RATE_HZ, abs=2e-4)
        # the same at a step every 40 ms (slower than the rate): one a step, no catching up
        pub2 = ViewPublisher(9)
        assert sum(pub2.due(k * 0.04) for k in range(50)) == 50
        # after a 5 s stall: one datagram, then the rate again (no burst of the 150 missed)
        t = 2.0 + 5.0
        assert pub.due(t) and not pub.due(t + 1e-3)
        pub.send(b"{}")  # never raises with nobody listening
        assert pub.sent + pub.dropped == 1
        pub2.close()
    finally:
        pub.close()
    with pytest.raises(ValueError):
        ViewPublisher(0)


# ------------------------------------------------------------------ the page's snapshot
def test_snapshot_of_a_vehicle_with_mission_fence_and_rally_in_its_frame():
    fleet = Fleet()
    fleet.on_truth(_truth(x=(1.0, 2.0, -3.0)))
    v = fleet.vehicle(1)
    home = mavlink.MAVLink_home_position_message(
        int(DEFAULT_HOME[0] * 1e7),
        int(DEFAULT_HOME[1] * 1e7),
        int(DEFAULT_HOME[2] * 1e3),
        0.0,
        0.0,
        0.0,
        [1, 0, 0, 0],
        0,
        0,
        0,
    )
    v.on_message(home)
    v.on_message(mavlink.MAVLink_local_position_ned_message(0, 1.1, 2.0, -3.0, 0, 0, 0))
    v.on_message(mavlink.MAVLink_heartbeat_message(2, 12, 128 | 1, custom_mode("AUTO_MISSION"), 4, 3))
    v.set_items(MISSION, [_item(0, 0, 0, 5.0, mavlink.MAV_CMD_NAV_TAKEOFF), _item(1, 12.0, 0.0, 5.0)])
    v.set_items(FENCE, [_item(0, 30.0, -4.0, 0.0, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, FENCE, param1=40.0)])
    v.set_items(RALLY, [_item(0, -4.0, 16.0, 10.0, mavlink.MAV_CMD_NAV_RALLY_POINT, RALLY)])
    s = fleet.snapshot()["vehicles"][0]
    assert s["mode"] == "AUTO_MISSION" and s["armed"] is True
    assert s["truth"]["x"] == [1.0, 2.0, -3.0] and s["offset"] == [0.0, 0.0, 0.0]
    assert s["estimate_error"] == pytest.approx(0.1, abs=1e-9)  # truth against estimate
    wp = s["mission"][1]["x"]  # 12 m north, 5 m above home (relative altitude): NED (12, 0, -5)
    assert wp == pytest.approx([12.0, 0.0, -5.0], abs=0.01)
    circle = s["fence"][0]
    assert circle["kind"] == "circle" and circle["radius"] == 40.0 and circle["inclusion"] is True
    assert circle["x"][:2] == pytest.approx([30.0, -4.0], abs=0.01)
    assert s["rally"][0]["x"] == pytest.approx([-4.0, 16.0, -10.0], abs=0.01)
    json.dumps(fleet.snapshot())  # what the page gets is JSON


def test_fleet_vehicles_are_drawn_from_their_own_homes_in_the_lowest_system_ids_frame():
    fleet = Fleet()
    for k in reversed(range(4)):  # trisitl run --count 4: homes 5 m apart eastward; the last heard first
        fleet.on_truth(_truth(sysid=k + 1, home=ned_to_geodetic(DEFAULT_HOME, 0.0, 5.0 * k, 0.0)))
    offsets = [v["offset"] for v in fleet.snapshot()["vehicles"]]
    assert [o[1] for o in offsets] == pytest.approx([0.0, 5.0, 10.0, 15.0], abs=0.01)
    assert [o[0] for o in offsets] == pytest.approx([0.0] * 4, abs=0.01)


def test_speed_factor_is_simulated_over_wall_seconds():
    fleet = Fleet()
    for k in range(61):  # 2 wall seconds at 30 datagrams a second of a pair running 7.5 times real time
        fleet.on_truth(_truth(t=7.5 * k / 30.0, wall=1000.0 + k / 30.0, speed=math.inf))
    s = fleet.snapshot()["vehicles"][0]
    assert s["speed_factor"] == pytest.approx(7.5, rel=1e-3)
    assert s["truth"]["speed"] == 0.0  # the pacing: max


# ------------------------------------------------------------------ replays
def write_tlog(path, sysid=1, seconds=10.0):
    """A flight's .tlog as the autopilot writes it: a climb to 5 m at 1 m/s, HEARTBEATs, a mission upload."""
    mav = mavlink.MAVLink(None, sysid, 1)
    gcs = mavlink.MAVLink(None, 255, 190)
    t0 = 1_700_000_000_000_000
    with open(path, "wb") as f:

        def put(t, msg, m=mav):
            f.write(struct.pack(">Q", t0 + int(t * 1e6)) + msg.pack(m))

        put(
            0.0,
            mavlink.MAVLink_home_position_message(
                int(DEFAULT_HOME[0] * 1e7),
                int(DEFAULT_HOME[1] * 1e7),
                int(DEFAULT_HOME[2] * 1e3),
                0,
                0,
                0,
                [1, 0, 0, 0],
                0,
                0,
                0,
            ),
        )
        put(0.05, _item(0, 12.0, 0.0, 5.0), gcs)  # the ground station's upload
        for k in range(int(seconds * 10) + 1):
            t = k / 10.0
            armed = 128 if t >= 1.0 else 0
            put(t, mavlink.MAVLink_heartbeat_message(2, 12, armed | 1, custom_mode("AUTO_TAKEOFF"), 4, 3))
            z = -min(max(t - 1.0, 0.0), 5.0)
            put(t, mavlink.MAVLink_local_position_ned_message(int(t * 1e3), 0.0, 0.0, z, 0, 0, 0))
            put(t, mavlink.MAVLink_attitude_quaternion_message(int(t * 1e3), 1.0, 0.0, 0.0, 0.0, 0, 0, 0))
            put(t, mavlink.MAVLink_named_value_float_message(int(t * 1e3), b"TAIL", 0.04))
            put(t, mavlink.MAVLink_debug_vect_message(b"RPM", int(t * 1e6), 6000.0, 4300.0, 4300.0))


def test_tlog_replay_draws_the_estimate_and_the_slider_speed_and_pause_steer_it(tmp_path):
    log = tmp_path / "flight.tlog"
    write_tlog(log)
    events = log_events(log)
    assert len(events) == len(tlog_events(log))
    fleet = Fleet(GEOM)
    p = Player(fleet, events, speed=2.0)
    assert p.duration == pytest.approx(10.0, abs=1e-3)
    p.advance(100.0)
    p.advance(102.0)  # 2 wall seconds at x2: 4 s into the flight, 3 s of climb
    s = fleet.snapshot()
    assert s["replay"]["t"] == pytest.approx(4.0, abs=1e-6) and s["replay"]["speed"] == 2.0
    v = s["vehicles"][0]
    assert v["truth"]["source"] == "estimate" and v["truth"]["x"][2] == pytest.approx(-3.0, abs=0.11)
    assert v["truth"]["tail"] == pytest.approx(0.04) and v["truth"]["rpm"] == [6000.0, 4300.0, 4300.0]
    assert v["armed"] is True and v["mode"] == "AUTO_TAKEOFF"
    assert v["mission"][0]["x"] == pytest.approx([12.0, 0.0, -5.0], abs=0.01)  # the uploaded item
    p.command({"seek": 0.5})  # the slider back: the vehicle anew, on the ground, disarmed
    v = fleet.snapshot()["vehicles"][0]
    assert v["truth"]["x"][2] == pytest.approx(0.0) and v["armed"] is False
    p.command({"paused": True})
    p.advance(110.0)
    assert fleet.replay["t"] == pytest.approx(0.5) and fleet.replay["paused"] is True
    p.command({"toggle": True, "speed": 0.5})
    p.advance(112.0)  # 2 wall seconds at x0.5
    assert fleet.replay["t"] == pytest.approx(1.5) and fleet.replay["speed"] == 0.5
    p.command({"speed": -1})  # nonsense is ignored
    assert p.speed == 0.5
    p.command({"seek": 1e9})
    assert fleet.replay["t"] == pytest.approx(p.duration)


def test_a_log_the_viewer_cannot_read_says_so(tmp_path):
    with pytest.raises(ReplayError, match="not a flight log"):
        log_events(tmp_path / "flight.csv")
    (tmp_path / "torn.ulg").write_bytes(b"not a ulog")
    with pytest.raises(ReplayError, match="not readable as a ULog"):
        log_events(tmp_path / "torn.ulg")
    assert set(replay.LOG_READERS) == {".tlog", ".ulg"}


def write_ulog(path, system_id=5, seconds=10.0):
    """The autopilot's ULog of a climb to 5 m at 1 m/s from t = 1 s (its topics, trisitl_foundation.ulog)."""
    from autopilot.logger.log_topics import TOPICS
    from trisitl_foundation import ulog

    names = ("vehicle_status", "vehicle_local_position", "vehicle_attitude", "home_position", "tri_controller_status")
    blob = [ulog.header(0), ulog.flag_bits(), ulog.info("sys_uuid", f"trisitl-{system_id:04d}")]
    blob += [ulog.format_message(TOPICS[n]) for n in names]
    blob += [ulog.add_logged(0, k, n) for k, n in enumerate(names)]
    home = TOPICS["home_position"].pack(
        3, 0, DEFAULT_HOME[0], DEFAULT_HOME[1], DEFAULT_HOME[2], 0, 0, 0, 0, True, True, True
    )
    blob.append(home)
    for k in range(int(seconds * 10) + 1):
        t = k / 10.0
        us = int(t * 1e6)
        z = -min(max(t - 1.0, 0.0), 5.0)
        blob.append(
            TOPICS["vehicle_status"].pack(0, us, 0, 2 if t >= 1.0 else 1, 17, 1, 2, False, 1, system_id, 1, True)
        )
        blob.append(
            TOPICS["vehicle_local_position"].pack(
                1,
                us,
                us,
                True,
                True,
                True,
                True,
                0.0,
                0.0,
                z,
                0,
                0,
                0,
                0,
                True,
                True,
                0,
                *DEFAULT_HOME,
                0.1,
                0.1,
                False,
            )
        )
        blob.append(TOPICS["vehicle_attitude"].pack(2, us, us, 1.0, 0.0, 0.0, 0.0))
        blob.append(
            TOPICS["tri_controller_status"].pack(
                4,
                us,
                0.01,
                0.02,
                0.03,
                *[0.0] * 6,
                0.0,
                0.0,
                0.0,
                0.1,
                0.2,
                0.3,
                10.0,
                *[0.0] * 6,
                6000.0,
                4300.0,
                4300.0,
                0.05,
                3,
                0.0,
                0,
                False,
                False,
            )
        )
    path.write_bytes(b"".join(blob))


def test_ulog_replay_draws_the_climb_with_the_controllers_internals(tmp_path):
    log = tmp_path / "flight.ulg"
    write_ulog(log)
    fleet = Fleet(GEOM)
    p = Player(fleet, log_events(log))
    assert p.duration == pytest.approx(10.0, abs=1e-3)
    p.seek(4.0)
    v = fleet.snapshot()["vehicles"][0]
    assert v["sysid"] == 5  # the log's sys_uuid (trisitl-0005)
    assert v["mode"] == "AUTO_TAKEOFF" and v["armed"] is True
    assert v["truth"]["source"] == "estimate" and v["truth"]["x"][2] == pytest.approx(-3.0, abs=1e-6)
    assert v["truth"]["tail"] == pytest.approx(0.05) and v["truth"]["rpm"] == pytest.approx([6000, 4300, 4300])
    assert v["e_x"] == pytest.approx([0.01, 0.02, 0.03]) and v["chi"] == pytest.approx([0.1, 0.2, 0.3])
    assert v["home"] == [0.0, 0.0, 0.0] and v["offset"] == [0.0, 0.0, 0.0]
    json.dumps(fleet.snapshot())


def test_flight_log_replay_of_a_headless_flight_carries_reference_and_errors():
    from trisitl.paper import PaperSettings, run_case

    log = run_case(load_airframe(None), "trajectory", 0.2, PaperSettings(duration_s=1.0))
    events = replay.flight_log_events(log, GEOM, DEFAULT_HOME)
    fleet = Fleet(GEOM)
    Player(fleet, events).seek(0.5)
    v = fleet.snapshot()["vehicles"][0]
    k = v["truth"]["step"]
    assert v["truth"]["x"] == pytest.approx(list(log.position[k]))
    assert v["setpoint"] == pytest.approx(list(log.ref_position[k]))
    assert v["e_x"] == pytest.approx(list(log.position[k] - log.ref_position[k]))
    assert v["e_R_norm"] == pytest.approx(float(log.e_R_norm[k]))
    assert v["truth"]["tail"] == pytest.approx(float(log.tail_angle[k]))


# ------------------------------------------------------------------ the server
class _Served:
    """A ViewServer on a thread's event loop, stopped at the end."""

    def __init__(self, server: ViewServer):
        self.server = server
        self.ready = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        assert self.ready.wait(10), "the viewer did not start"

    def _run(self):
        self.loop = asyncio.new_event_loop()
        self.task = self.loop.create_task(self.server.serve(ready=lambda s: self.ready.set()))
        try:
            self.loop.run_until_complete(self.task)
        except asyncio.CancelledError:
            pass

    def stop(self):
        self.loop.call_soon_threadsafe(self.task.cancel)
        self.thread.join(10)
        assert not self.thread.is_alive(), "the viewer did not stop"


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.sitl  # loopback sockets (tests/README.md)
def test_server_serves_the_page_and_three_js_from_the_package_and_no_network():
    served = _Served(ViewServer(Fleet(), 0, out=io.StringIO()))
    base = f"http://127.0.0.1:{served.server.http_port}"
    try:
        with urllib.request.urlopen(base + "/", timeout=5) as r:
            page = r.read().decode()
        assert "/static/view.js" in page and "/static/vendor/three.module.min.js" in page
        with urllib.request.urlopen(base + "/static/vendor/three.module.min.js", timeout=5) as r:
            assert r.headers["Content-Type"] == "text/javascript" and len(r.read()) > 100_000
        for bad in ("/static/../server.py", "/etc/passwd", "/static/nope.js"):
            with pytest.raises(urllib.error.HTTPError) as e:
                urllib.request.urlopen(base + bad, timeout=5)
            assert e.value.code == 404
            e.value.close()  # an open connection would hold the server's shutdown
    finally:
        served.stop()
    for f in (STATIC / "index.html", STATIC / "view.js"):  # nothing fetched from elsewhere at run time
        text = f.read_text()
        assert "http://" not in text and "https://" not in text, f


@pytest.mark.sitl  # loopback sockets (tests/README.md)
def test_a_late_page_gets_the_current_state_at_once_and_truth_datagrams_reach_the_fleet():
    from websockets.sync.client import connect

    fleet = Fleet()
    server = ViewServer(fleet, 0, out=io.StringIO())
    served = _Served(server)
    port = _free_udp_port()
    try:
        # a plant's truth datagrams, as sitl_plant sends them, on a port the server listens to
        async def listen():
            server.listen_truth(port)

        asyncio.run_coroutine_threadsafe(listen(), served.loop).result(5)
        pub = ViewPublisher(port)
        pub.send(
            encode(
                3,
                2,
                42.0,
                10500,
                1.0,
                (4.0, 5.0, -6.0),
                (0, 0, 0),
                (1, 0, 0, 0),
                (1, 2, 3),
                0.07,
                False,
                GEOM,
                None,
                DEFAULT_HOME,
            )
        )
        pub.close()
        end = time.monotonic() + 5
        while server.truth_received == 0 and time.monotonic() < end:
            time.sleep(0.02)
        assert server.truth_received == 1
        # long after: a page connecting now has the vehicle in its very first message
        fleet.vehicle(3).setpoint = [1.0, float("nan"), float("inf")]  # as a log may hold them
        with connect(f"ws://127.0.0.1:{server.http_port}/ws", open_timeout=5) as ws:
            first = ws.recv(timeout=0.5)
            assert "NaN" not in first and "Infinity" not in first  # JSON.parse would refuse the frame
            first = json.loads(first)
            assert [v["sysid"] for v in first["vehicles"]] == [3]
            assert first["vehicles"][0]["truth"]["x"] == [4.0, 5.0, -6.0]
            assert first["vehicles"][0]["setpoint"] == [1.0, None, None]
            ws.recv(timeout=1.0)  # then the 30 Hz stream
    finally:
        served.stop()


def test_campaign_replay_view_plays_the_trials_flight_with_its_own_airframe(tmp_path, monkeypatch):
    from trisitl.cli import main
    from trisitl.view import cli as view_cli

    spec = tmp_path / "spec.toml"
    spec.write_text(
        '[campaign]\nseed = 3\ntrials = 2\n[scenario]\nkind = "paper_trajectory"\nduration_s = 2\n'
        "[airframe]\nl1 = { uniform = [0.2, 0.3] }\n"
    )
    out = tmp_path / "run"
    assert main(["campaign", str(spec), "--out", str(out), "--workers", "0", "--no-progress"]) == 0
    served = {}

    def serve(events, fleet, port, speed=1.0):  # instead of serving until interrupted
        served.update(events=events, fleet=fleet, port=port, speed=speed)
        return 0

    monkeypatch.setattr(view_cli, "serve_replay", serve)
    assert main(["campaign", "replay", str(out), "1", "--view", "--view-port", "0", "--speed", "3"]) == 0
    assert served["port"] == 0 and served["speed"] == 3.0
    from trisitl.campaign.results import load_results
    from trisitl.campaign.spec import sample

    loaded, _rows = load_results(out)
    l1 = sample(loaded, 1)["airframe.l1"]
    truths = [e[3] for e in served["events"] if e[2] == "truth"]
    assert truths and all(t["geom"]["l1"] == pytest.approx(l1) for t in truths)  # the trial's drawn arm
    assert truths[-1]["t"] == pytest.approx(2.0, abs=0.05)
    with pytest.raises(SystemExit):  # neither --out nor --view: nothing to do
        main(["campaign", "replay", str(out), "1"])


@pytest.mark.sitl  # loopback sockets (tests/README.md)
def test_the_tap_is_a_ground_station_of_the_view_link_it_asks_for_what_it_shows_at_wall_rates():
    """On the view link: HEARTBEAT, the shown streams asked for at their rates per wall second (at x1 first, then
    at the speed factor the plant's truth says), only the shown messages decoded, the lists downloaded."""
    from trisitl_foundation.hil import ports_for
    from trisitl.testing import free_instance, release_instance
    from trisitl.view.mavlink_tap import STREAMS, VehicleTap
    from trisitl.view.state import VehicleView

    n = free_instance()
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the autopilot's view link, played here
    try:
        vehicle.bind(("127.0.0.1", ports_for(n).view_local))
        vehicle.settimeout(2.0)
        sysid = n + 1
        av = mavlink.MAVLink(None, sysid, 1)
        parser = mavlink.MAVLink(None, 0, 0)
        view = VehicleView(sysid)
        tap = VehicleTap(view, n)

        def heard():
            data, addr = vehicle.recvfrom(65535)
            return parser.parse_buffer(data)[0], addr

        def asked_intervals():
            out = {}
            for _ in STREAMS:
                cmd, _a = heard()
                assert cmd.get_type() == "COMMAND_LONG" and cmd.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
                assert (cmd.target_system, cmd.target_component) == (sysid, 1)
                out[mavlink.mavlink_map[int(cmd.param1)].msgname] = cmd.param2
            return out

        tap.tick(0.0)
        hb, addr = heard()
        assert hb.get_type() == "HEARTBEAT" and hb.type == mavlink.MAV_TYPE_GCS
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (254, 190)

        def say(*msgs):
            for m in msgs:
                vehicle.sendto(m.pack(av), addr)
            time.sleep(0.05)

        say(
            mavlink.MAVLink_heartbeat_message(2, 12, 128 | 1, custom_mode("POSCTL"), 4, 3),
            mavlink.MAVLink_attitude_message(0, 0.1, 0.2, 0.3, 0, 0, 0),  # not shown: not decoded
            mavlink.MAVLink_local_position_ned_message(5000, 1.0, 2.0, -3.0, 0, 0, 0),
        )
        tap.tick(0.1)
        assert view.mode == "POSCTL" and view.armed and view.estimate == [1.0, 2.0, -3.0]
        assert tap.skipped == 1 and tap.decoded == 2
        # no speed factor known yet: the wall rates at x1
        assert asked_intervals() == {name: int(1e6 / hz) for name, hz in STREAMS.items()}
        req, _a = heard()
        assert req.get_type() == "MISSION_REQUEST_LIST" and req.mission_type == MISSION
        say(mavlink.MAVLink_mission_count_message(254, 190, 1, MISSION))
        tap.tick(0.2)
        req, _a = heard()
        assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == 0
        say(_item(0, 12.0, 0.0, 5.0))
        tap.tick(0.3)
        ack, _a = heard()
        assert ack.get_type() == "MISSION_ACK" and ack.type == mavlink.MAV_MISSION_ACCEPTED
        assert [it.seq for it in view.items[MISSION]] == [0]
        tap.tick(0.4)  # the fence list next: refused (another ground station uploading), given up at once
        req, _a = heard()
        assert req.get_type() == "MISSION_REQUEST_LIST" and req.mission_type == FENCE
        say(mavlink.MAVLink_mission_ack_message(254, 190, mavlink.MAV_MISSION_DENIED, FENCE))
        tap.tick(0.5)
        req, _a = heard()
        assert req.get_type() == "MISSION_REQUEST_LIST" and req.mission_type == RALLY  # and on to the next
        # the plant's truth says 20x: asked again at once (x1 was a guess), each interval 20 times longer
        view.on_truth(_truth(sysid=sysid, t=10.0, wall=100.0))
        view.on_truth(_truth(sysid=sysid, t=30.0, wall=101.0))
        tap.tick(0.9)
        assert asked_intervals() == {name: int(20e6 / hz) for name, hz in STREAMS.items()}

        def nothing_more():
            vehicle.settimeout(0.1)
            with pytest.raises(socket.timeout):
                heard()
            vehicle.settimeout(2.0)

        nothing_more()
        view.on_truth(_truth(sysid=sysid, t=90.0, wall=102.0))  # now 40x: moved, asked again a second later
        tap.tick(1.5)
        hb, _a = heard()
        assert hb.get_type() == "HEARTBEAT"  # and nothing asked yet
        nothing_more()
        tap.tick(2.0)
        assert asked_intervals() == {name: int(40e6 / hz) for name, hz in STREAMS.items()}
        tap.tick(2.4)  # the same factor: nothing asked again
        nothing_more()
        tap.close()
    finally:
        vehicle.close()
        release_instance(n)


def test_the_tap_measures_the_speed_factor_on_the_autopilots_clock_without_the_plants_truth():
    from trisitl.view.mavlink_tap import VehicleTap
    from trisitl.view.state import VehicleView

    view = VehicleView(1)
    tap = VehicleTap(view, 0)
    try:
        assert tap.speed_factor(0.0) is None
        for k in range(31):  # one wall second of estimates of a vehicle running at 12x
            view.on_message(mavlink.MAVLink_local_position_ned_message(int(k / 30.0 * 12000), 0, 0, 0, 0, 0, 0))
            factor = tap.speed_factor(k / 30.0)
        assert factor == pytest.approx(12.0, rel=0.01)
        assert tap.intervals(12.0)["LOCAL_POSITION_NED"] == 800_000  # 15 a wall second: 0.8 s of the vehicle's
        assert tap.intervals(0.01)["DEBUG_VECT"] == 4000  # never more often than a control step
    finally:
        tap.close()


def test_estimator_error_compares_truth_and_estimate_at_one_time():
    v = Fleet().vehicle(1)
    truth = _truth(t=10.0, x=(0.0, 0.0, -5.0))
    truth["v"] = [5.0, 0.0, 0.0]  # 5 m/s north
    v.on_truth(truth)
    # the estimate 0.2 s after the truth (at 7x the two are that far apart): 1 m further north, 0.1 m off
    v.on_message(mavlink.MAVLink_local_position_ned_message(10200, 1.0, 0.1, -5.0, 5.0, 0, 0))
    assert v.estimate_error() == pytest.approx(0.1, abs=1e-6)  # not the 1.005 m of the raw difference
    v.on_message(mavlink.MAVLink_local_position_ned_message(12000, 10.0, 0.0, -5.0, 5.0, 0, 0))
    assert v.estimate_error() is None  # 2 s apart: not compared


def test_estimator_error_is_on_the_autopilots_clock():
    """A live plant's truth carries its HIL time (the autopilot's clock, a second ahead of the plant's own
    simulated time): the estimate is compared at that time."""
    v = Fleet().vehicle(1)
    truth = decode(
        encode(
            1, 0, 10.0, 2500, 1.0, (0, 0, -5), (5, 0, 0), (1, 0, 0, 0), (0, 0, 0), 0, False, GEOM, None, DEFAULT_HOME
        )
    )
    assert "usec" not in truth
    truth = decode(
        encode(
            1,
            0,
            10.0,
            2500,
            1.0,
            (0, 0, -5),
            (5, 0, 0),
            (1, 0, 0, 0),
            (0, 0, 0),
            0,
            False,
            GEOM,
            None,
            DEFAULT_HOME,
            11_000_000,
        )
    )
    assert truth["usec"] == 11_000_000 and truth["t"] == 10.0
    v.on_truth(truth)
    v.on_message(mavlink.MAVLink_local_position_ned_message(11200, 1.0, 0.1, -5.0, 5.0, 0, 0))  # 0.2 s after it
    assert v.estimate_error() == pytest.approx(0.1, abs=1e-6)


def test_estimator_error_takes_the_truth_nearest_to_the_estimate():
    """At 25x the truths come 0.83 simulated seconds apart and the estimate between them: the nearest one is
    compared, not the latest."""
    v = Fleet().vehicle(1)
    for k in range(4):
        truth = _truth(t=10.0 + 0.83 * k, x=(5.0 * 0.83 * k, 0.0, -5.0))
        truth["v"] = [5.0, 0.0, 0.0]
        v.on_truth(truth)
    # 0.76 s before the latest truth (too far apart to compare), 0.07 s after the third: 0.05 m east of it
    v.on_message(mavlink.MAVLink_local_position_ned_message(11730, 5.0 * 1.73, 0.05, -5.0, 5.0, 0, 0))
    assert v.estimate_error() == pytest.approx(0.05, abs=1e-6)


@pytest.mark.sitl  # loopback sockets (tests/README.md)
def test_the_view_link_streams_only_what_its_viewer_asks_and_the_gcs_link_is_as_without_it(tmp_path):
    """The autopilot's view link: HEARTBEAT only by default, and only to whoever talks to it; the viewer's
    SET_MESSAGE_INTERVAL changes that link's streams, not the GCS link's; its HEARTBEAT is no ground
    station's (the data link's failsafe sees no GCS), and it is no peer of the GCS link."""
    from autopilot.mavlink.node import AutopilotNode
    from trisitl_foundation.hil import ports_for
    from trisitl.testing import free_instance, release_instance

    n = free_instance()
    p = ports_for(n, 0)
    socks = []

    def udp(port=0):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", port))
        s.settimeout(1.0)
        socks.append(s)
        return s

    node = AutopilotNode(load_airframe(None), n, tmp_path / "state", {"TRI_ESTIMATOR": 0}, None, quiet=True, gcs_port=0)
    try:
        gcs, viewer = udp(p.gcs_own), udp()
        mav = mavlink.MAVLink(None, 254, 190)
        parser = mavlink.MAVLink(None, 0, 0)

        def received(sock) -> list[str]:
            sock.settimeout(0.2)
            out = []
            try:
                while True:
                    out += [m.get_type() for m in parser.parse_buffer(sock.recv(65535)) or []]
            except socket.timeout:
                return out

        node._after_step(0.0)  # nobody has talked to the view link: it sends nobody anything
        assert node.view_link.destinations() == () and node.view_link.sent == 0
        assert "HEARTBEAT" in received(gcs)
        heartbeat = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, 8, 0, 0, 4, 3)
        ask = mavlink.MAVLink_command_long_message(
            n + 1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mavlink.MAVLINK_MSG_ID_SYS_STATUS, 100_000, 0, 0, 0, 0, 0
        )
        for msg in (heartbeat, ask):
            viewer.sendto(msg.pack(mav), ("127.0.0.1", p.view_local))
        time.sleep(0.05)
        node.links.service(force=True)
        assert node.fc.data_link.last == -math.inf  # the viewer's HEARTBEAT: no ground station's
        assert node.streams["view"].interval == pytest.approx({"HEARTBEAT": 1.0, "SYS_STATUS": 0.1})
        assert node.streams["gcs"].interval == node.streams["gcs"].default  # the GCS link's as they were
        assert node.gcs.destinations() == (("127.0.0.1", p.gcs_own),)  # the viewer is no peer of the GCS link
        assert received(viewer) == ["COMMAND_ACK"]
        for k in range(1, 251):  # one simulated second
            node._after_step(k * 0.004)
        got = received(viewer)
        assert set(got) == {"HEARTBEAT", "SYS_STATUS"} and got.count("SYS_STATUS") in (10, 11)  # at 10 Hz
        assert "SYS_STATUS" in received(gcs)
        gcs_station = udp()
        gcs_station.sendto(heartbeat.pack(mav), ("127.0.0.1", p.gcs_local))
        time.sleep(0.05)
        node.links.service(force=True)
        assert node.fc.data_link.last == node.fc.time  # a ground station's HEARTBEAT on the GCS link
    finally:
        node.close()
        for s in socks:
            s.close()
        release_instance(n)
