"""The 3-D view in a real browser: ``trisitl run --view`` opened in headless Chromium (docs/view.md).

What is checked is read back from the page itself (``window.trisitlView``): that it connected, that the
vehicle it drew at its last frame is where the plant's truth put it (position and tail angle), that a take-off
shows as a change of the drawn altitude, that a screenshot is not blank; a page killed mid-flight leaves the
pair flying on at its speed; a fleet of four is drawn with its system ids. Skipped only where there is no
chromium outside CI (``.ci/run`` installs it; under CI=true its absence fails).

``TRISITL_VIEW_SCREENSHOTS=DIR`` keeps the screenshots (docs/figures/view-takeoff.png, view-fleet.png).
"""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from browser_helpers import CHROMIUM, SIZE, Browser, png_is_blank, wait_http
from sitl_helpers import SitlPair
from trisitl.testing import Sitl, stop_process_group
from test_view import write_tlog
from gcs_scripts.vehicle import mavlink

if CHROMIUM is None:
    if os.environ.get("CI"):
        raise RuntimeError("CI has no chromium: .ci/run installs it (apt-get install chromium)")
    pytest.skip("no chromium on this machine (apt-get install chromium)", allow_module_level=True)


def _free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _keep(browser: Browser, tmp_path: Path, name: str) -> bytes:
    where = os.environ.get("TRISITL_VIEW_SCREENSHOTS")
    path = Path(where) / name if where else tmp_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    return browser.screenshot(path)


def _viewed_pair(tmp_path):
    """``trisitl run --speed max --view`` on a free instance: (the pair, its vehicle, the page's port, system id)."""
    port = _free_tcp_port()
    pair = SitlPair(tmp_path, speed="max", extra_args=["--view", "--view-port", str(port)])
    return pair, pair.start(timeout=60), port, pair.instance + 1


def _drawn(b: Browser, sysid: int) -> dict:
    return b.evaluate(f"window.trisitlView.vehicles[{sysid}] || null")


def _pace(v, seconds: float) -> float:
    """Simulated seconds per wall second of the vehicle's clock over ``seconds`` of wall time."""
    t0, w0 = v.wait("LOCAL_POSITION_NED").time_boot_ms, time.monotonic()
    time.sleep(seconds)
    v.pump(0.0)
    t1, w1 = v.wait("LOCAL_POSITION_NED").time_boot_ms, time.monotonic()
    return (t1 - t0) * 1e-3 / (w1 - w0)


@pytest.mark.sitl
def test_view_draws_the_plant_follows_a_takeoff_and_a_killed_page_costs_nothing(tmp_path):
    pair, v, port, sysid = _viewed_pair(tmp_path)
    browser = None
    try:
        browser = Browser(f"http://127.0.0.1:{port}/")
        browser.wait_connected()
        browser.wait_for(
            f"window.trisitlView.vehicles[{sysid}] && window.trisitlView.vehicles[{sysid}].mode !== '?'",
            60,
            "the vehicle drawn with its mode",
        )
        on_ground = _drawn(browser, sysid)
        assert abs(on_ground["altitude"]) < 0.1  # on the ground
        assert browser.evaluate("window.trisitlView.error") is None
        # the drawn vehicle is the truth of the snapshot its frame drew (one frame: the same numbers)
        assert on_ground["ned"] == pytest.approx(on_ground["truthX"], abs=1e-4)

        assert v.param_set("MIS_TAKEOFF_ALT", 3.0) == pytest.approx(3.0)
        v.set_mode("HOLD")
        v.arm()
        v.takeoff()
        v.wait_landed_state(mavlink.MAV_LANDED_STATE_IN_AIR, timeout=60)
        v.wait_mode("HOLD", timeout=60)
        v.pump(1.0)
        d = browser.wait_for(
            f"(window.trisitlView.vehicles[{sysid}].altitude > 2.5) && window.trisitlView.vehicles[{sysid}]",
            30,
            "the drawn altitude after the take-off",
        )
        assert d["altitude"] - on_ground["altitude"] > 2.5  # the take-off, seen in the drawing
        assert d["armed"] is True
        # position and tail tilt drawn as the plant has them (the snapshot of that frame), and the plant where
        # the autopilot says it is (hovering 3 m up; the EKF's estimate within decimetres of the truth)
        assert d["ned"] == pytest.approx(d["truthX"], abs=1e-4)
        assert d["tail"] == pytest.approx(d["truthTail"], abs=1e-6)
        assert abs(d["truthTail"]) > 0.01  # hovering, the tail rotor leans against its own torque
        lp = v.wait("LOCAL_POSITION_NED")
        assert math.dist(d["ned"], (lp.x, lp.y, lp.z)) < 0.5
        assert d["trail"] >= 2  # the path drawn (a point a truth frame that moved: few in a climb at --speed max)
        assert max(d["spin"]) > 0.0  # the rotors turn
        snap = browser.evaluate(f"window.trisitlView.lastSnapshot.vehicles.find(x => x.sysid === {sysid})")
        assert snap["setpoint"] is not None and snap["home"] is not None
        assert snap["e_x"] is not None and snap["e_R"] is not None and snap["chi"] is not None  # DEBUG_VECT asked for
        assert snap["speed_factor"] > 0.0
        png = _keep(browser, tmp_path, "view-takeoff.png")
        assert not png_is_blank(png)

        # the page killed mid-flight: the pair flies on at its pace (never slower: the browser's core is freed)
        before = _pace(v, 3.0)
        browser.close()
        browser = None
        after = _pace(v, 3.0)
        assert after > 0.8 * before, (before, after)
        lp = v.wait("LOCAL_POSITION_NED")
        assert lp.z == pytest.approx(-3.0, abs=0.3)  # still hovering
    finally:
        if browser is not None:
            browser.close()
        pair.stop()


def _mission_fence_rally(v):
    """A square 12 m a side at 5 m, a fence polygon around it, a rally point: uploaded to ``v``."""
    from gcs_scripts.mission import MissionClient
    from gcs_scripts.mission_files import CMD_NAV_RETURN_TO_LAUNCH, CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT, MissionItem
    from trisitl_foundation.geodesy import ned_to_geodetic

    home = v.wait("HOME_POSITION", timeout=30)
    geo = (home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3)

    def e7(n, e):
        lat, lon, _ = ned_to_geodetic(geo, n, e, 0.0)
        return int(round(lat * 1e7)), int(round(lon * 1e7))

    rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [MissionItem(0, rel, CMD_NAV_TAKEOFF, 1, 1, 0, 0, 0, math.nan, home.latitude, home.longitude, 5.0)]
    for n, e in [(12, 0), (12, 12), (0, 12)]:
        items.append(MissionItem(len(items), rel, CMD_NAV_WAYPOINT, 0, 1, 0, 0.5, 0, math.nan, *e7(n, e), 5.0))
    items.append(
        MissionItem(len(items), mavlink.MAV_FRAME_MISSION, CMD_NAV_RETURN_TO_LAUNCH, 0, 1, 0, 0, 0, 0, 0, 0, 0)
    )
    MissionClient(v).upload(items)
    fence = [
        MissionItem(i, rel, mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 0, 1, 4, 0, 0, 0, *e7(n, e), 0)
        for i, (n, e) in enumerate([(-8, -8), (22, -8), (22, 22), (-8, 22)])
    ]
    MissionClient(v, mission_type=mavlink.MAV_MISSION_TYPE_FENCE).upload(fence)
    rally = [MissionItem(0, rel, mavlink.MAV_CMD_NAV_RALLY_POINT, 0, 1, 0, 0, 0, 0, *e7(-4, 16), 10.0)]
    MissionClient(v, mission_type=mavlink.MAV_MISSION_TYPE_RALLY).upload(rally)
    return items


@pytest.mark.sitl
def test_view_of_a_mission_with_its_fence_and_rally_point(tmp_path):
    from gcs_scripts.mission import MissionClient, start_mission

    pair, v, port, sysid = _viewed_pair(tmp_path)
    try:
        items = _mission_fence_rally(v)
        with Browser(f"http://127.0.0.1:{port}/") as b:
            b.wait_connected()
            # the viewer downloads the three lists as a ground station does (every few seconds)
            # (the RTL item has no position to draw: 4 of the mission's 5)
            b.wait_for(
                f"((v) => v && v.mission === 4 && v.fence === 4 && v.rally === 1)"
                f"(window.trisitlView.vehicles[{sysid}])",
                60,
                "the mission, fence and rally drawn",
            )
            snap = b.evaluate(f"window.trisitlView.lastSnapshot.vehicles.find(x => x.sysid === {sysid})")
            drawn = [c for it in snap["mission"][1:] for c in it["x"][:2]]
            assert drawn == pytest.approx([12, 0, 12, 12, 0, 12], abs=0.05)
            assert snap["mission"][1]["x"][2] == pytest.approx(-5.0, abs=0.05)
            assert snap["rally"][0]["x"] == pytest.approx([-4.0, 16.0, -10.0], abs=0.05)
            for _ in range(6):  # the mouse wheel zooms the follow camera out: the whole square in sight
                b.call(
                    "Input.dispatchMouseEvent", type="mouseWheel", x=SIZE[0] // 2, y=SIZE[1] // 2, deltaX=0, deltaY=300
                )
            start_mission(MissionClient(v), items, timeout=60, say=lambda _text: None)
            end = time.monotonic() + 120
            while v.wait("MISSION_CURRENT", timeout=10).seq < 2 and time.monotonic() < end:
                pass
            d = b.wait_for(
                f"(window.trisitlView.lastSnapshot.vehicles.find(x => x.sysid === {sysid}).current_item >= 2)"
                f" && window.trisitlView.vehicles[{sysid}]",
                30,
                "the current item drawn",
            )
            assert not png_is_blank(_keep(b, tmp_path, "view-mission.png"))
            assert d["ned"][0] > 5.0 and d["altitude"] > 4.0  # on its way along the square, at 5 m
            assert b.evaluate("window.trisitlView.error") is None
    finally:
        pair.stop()


@pytest.mark.sitl
def test_view_of_a_fleet_of_four_with_their_system_ids(tmp_path):
    port = _free_tcp_port()
    sitl = Sitl(tmp_path, count=4, speed="4", startup_timeout=120)
    sitl.extra_args += ["--view", "--view-port", str(port)]
    sitl.start()
    try:
        first = sitl.system_id
        for k, fv in enumerate(sitl.vehicles):  # each to its own height, all at once
            v = fv.gcs.vehicle
            v.param_set("MIS_TAKEOFF_ALT", 2.0 + k)
            v.set_mode("HOLD")
            v.arm()
            v.takeoff()
        for fv in sitl.vehicles:
            fv.gcs.vehicle.wait_landed_state(mavlink.MAV_LANDED_STATE_IN_AIR, timeout=60)
        with Browser(f"http://127.0.0.1:{port}/") as browser:
            browser.wait_connected()
            ids = browser.wait_for(
                "(Object.keys(window.trisitlView.vehicles).length === 4) && "
                "Object.keys(window.trisitlView.vehicles).map(Number)",
                90,
                "four vehicles drawn",
            )
            assert sorted(ids) == [first, first + 1, first + 2, first + 3]
            snap = browser.wait_for(
                "window.trisitlView.lastSnapshot.vehicles.every(v => v.mode !== '?') && "
                "window.trisitlView.lastSnapshot",
                60,
                "every vehicle's mode over MAVLink",
            )
            east = [v["offset"][1] for v in snap["vehicles"]]
            assert east == pytest.approx([0.0, 5.0, 10.0, 15.0], abs=0.05)  # the homes 5 m apart (--spacing)
            drawn = browser.wait_for(
                "Object.values(window.trisitlView.vehicles).every(v => v.altitude > 1.5) && "
                "Object.values(window.trisitlView.vehicles).map(v => v.altitude)",
                60,
                "four vehicles up",
            )
            assert all(a > 1.5 for a in drawn)
            browser.evaluate("document.getElementById('cam-fleet').click()")
            assert browser.evaluate("window.trisitlView.camera") == "fleet"
            frames = browser.evaluate("window.trisitlView.rendered")
            browser.wait_for(f"window.trisitlView.rendered > {frames + 3}", 30, "frames with the fleet camera")
            png = _keep(browser, tmp_path, "view-fleet.png")
            assert not png_is_blank(png)
            assert browser.evaluate("window.trisitlView.error") is None
    finally:
        sitl.stop()


@pytest.mark.sitl  # trisitl view's server and Chromium on loopback (tests/README.md)
def test_replay_of_a_tlog_with_its_slider_and_speed(tmp_path):
    log = tmp_path / "flight.tlog"
    write_tlog(log)  # a climb to 5 m at 1 m/s from t = 1 s
    port = _free_tcp_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "trisitl.cli", "view", str(log), "--port", str(port), "--exit-with", str(os.getpid())],
        stdout=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        wait_http(f"http://127.0.0.1:{port}/", 60, alive=lambda: proc.poll() is None)
        with Browser(f"http://127.0.0.1:{port}/") as b:
            b.wait_connected()
            b.wait_for("window.trisitlView.vehicles[1]", 60, "the replayed vehicle drawn")
            assert b.evaluate("getComputedStyle(document.getElementById('replay')).display") == "flex"
            assert float(b.evaluate("document.getElementById('slider').max")) == pytest.approx(10.0, abs=0.01)
            b.evaluate("document.getElementById('play').click()")  # pause
            b.wait_for("window.trisitlView.lastSnapshot.replay.paused", 10, "the replay paused")
            b.evaluate(
                "const s = document.getElementById('slider'); s.value = 4.5; s.dispatchEvent(new Event('change'))"
            )
            d = b.wait_for(
                "(Math.abs(window.trisitlView.vehicles[1].t - 4.5) < 0.11) && window.trisitlView.vehicles[1]",
                10,
                "the vehicle drawn at the slider's time",
            )
            assert d["altitude"] == pytest.approx(3.5, abs=0.11)  # 3.5 s into the climb
            b.evaluate(
                "const e = document.getElementById('replay-speed'); e.value = '10';"
                " e.dispatchEvent(new Event('change'))"
            )
            b.wait_for("window.trisitlView.lastSnapshot.replay.speed === 10", 10, "the replay's speed")
            b.evaluate("document.getElementById('play').click()")  # play on at x10: the end in about half a second
            d = b.wait_for(
                "(window.trisitlView.lastSnapshot.replay.t >= 10) && window.trisitlView.vehicles[1]",
                20,
                "the end of the replay",
            )
            assert d["altitude"] == pytest.approx(5.0, abs=0.01)
            assert b.evaluate("window.trisitlView.error") is None
    finally:
        stop_process_group(proc)
