"""The pytest plugin (trisitl/pytest_plugin.py) as a user meets it: test files in a temporary
directory run by pytest in a subprocess (pytester), the plugin found through its ``pytest11``
entry point. Flights are real: ``trisitl run --speed max`` pairs on free instances."""

from __future__ import annotations

import importlib.metadata
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

ROOT = Path(__file__).resolve().parents[1]
PLAN = ROOT / "examples" / "mission_test.plan"


def _run(pytester, *args, timeout=240):
    return pytester.runpytest_subprocess("-p", "no:cacheprovider", "-v", "-rA", *args, timeout=timeout)


def _has_sensor_noise() -> bool:
    from trisitl.testing import run_options

    return "--sensor-noise" in run_options()


def test_registered_through_the_entry_point_and_light_to_import():
    eps = [e for e in importlib.metadata.entry_points(group="pytest11") if e.name == "trisitl"]
    assert eps and eps[0].value == "trisitl.pytest_plugin", "reinstall: pip install -e '.[test]'"
    code = (
        "import sys, time; t = time.perf_counter(); import pytest; t1 = time.perf_counter(); "
        "import trisitl.pytest_plugin; t2 = time.perf_counter(); "
        "heavy = [m for m in ('pymavlink', 'numpy', 'scipy', 'matplotlib', 'pymap3d', 'gcs_scripts', "
        "'trisitl.testing', 'autopilot', 'sitl_plant') if m in sys.modules]; "
        "print(heavy, t2 - t1)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    heavy, seconds = r.stdout.rsplit(" ", 1)
    assert heavy == "[]", f"importing the plugin pulled in {heavy}"
    assert float(seconds) < 0.2


@pytest.mark.sitl
@pytest.mark.timeout(300)
def test_fixture_flies_a_mission_and_keeps_the_log_of_a_failure(pytester, tmp_path):
    kept = tmp_path / "kept"
    pytester.makepyfile(
        test_user=f"""
        import math
        import pytest
        from pymavlink import mavutil
        from trisitl.flight_checks import FlightCheckError, assert_no_failsafe

        PLAN = {str(PLAN)!r}

        @pytest.mark.sitl(params={{"RTL_RETURN_ALT": 8}})
        def test_fly(sitl):
            assert sitl.gcs_url == f"udpin:127.0.0.1:{{14550 + sitl.instance}}"
            assert sitl.mavsdk_url == f"udpin://0.0.0.0:{{14540 + sitl.instance}}"
            assert sitl.gcs.param_get("RTL_RETURN_ALT") == 8
            flight = sitl.fly_mission(PLAN)
            assert sitl.log_path is not None and sitl.log_path.suffix == ".tlog" and sitl.log_path.exists()
            reached = flight.assert_items_reached()
            assert [s for _, s in reached] == [0, 1, 2, 3, 4, 5]
            assert flight.assert_max_path_deviation(0.5).max_m < 0.5
            assert 5.5 < flight.assert_max_altitude(6.5) < 6.5
            assert flight.assert_landed_within(0.3) < 0.3
            assert 10 < flight.assert_duration(max_s=120) < 120
            assert_no_failsafe(flight)
            with pytest.raises(FlightCheckError, match="max altitude"):
                flight.assert_max_altitude(3.0)
            n, e, d = sitl.gcs.position_ned()  # live: LOCAL_POSITION_NED about home
            assert math.hypot(n, e) < 0.3 and abs(d) < 0.2
            print("FLIGHT", flight.summary()["duration"], flight.wall_s)

        @pytest.mark.parametrize("sitl", [{{"params": {{"MIS_TAKEOFF_ALT": 3.5}}}}], indirect=True)
        def test_indirect_options_and_own_connection(sitl):
            assert sitl.gcs.param_get("MIS_TAKEOFF_ALT") == 3.5
            own = mavutil.mavlink_connection(sitl.gcs_url)  # the user's own ground station, beside sitl.gcs
            try:
                for _ in range(200):
                    hb = own.recv_match(type="HEARTBEAT", blocking=True, timeout=20)
                    assert hb is not None, "no HEARTBEAT on gcs_url"
                    if hb.get_srcSystem() == sitl.system_id:
                        break
                else:
                    raise AssertionError("no HEARTBEAT from the vehicle on gcs_url")
            finally:
                own.close()

        def test_fails(sitl):
            sitl.gcs.arm()  # the ULog file starts: a failed test's .ulg is kept too
            assert sitl.gcs.altitude() > 100, "the vehicle is on the ground"

        @pytest.mark.sitl(sensor_noise="default", seed=3)
        def test_sensor_noise(sitl):
            assert "--sensor-noise=default" in sitl.pair.command() and "--seed=3" in sitl.pair.command()
    """
    )
    result = _run(pytester, f"--trisitl-log-dir={kept}")
    out = result.stdout.str()
    if _has_sensor_noise():
        result.assert_outcomes(passed=3, failed=1)
    else:
        result.assert_outcomes(passed=2, failed=1, errors=1)
        assert "SitlOptionError" in out and "sensor_noise='default'" in out and "--sensor-noise" in out, out[-3000:]
    assert "the vehicle is on the ground" in out
    assert "flight log and output copied to" in out, out[-3000:]
    failed_dirs = [d for d in kept.iterdir() if "test_fails" in d.name]
    assert len(failed_dirs) == 1, list(kept.iterdir())
    assert list(failed_dirs[0].glob("*.tlog")) and list(failed_dirs[0].glob("*trisitl-run.log"))
    (ulg,) = failed_dirs[0].glob("*.ulg")  # instanceN_YYYY-MM-DD_HH_MM_SS.ulg, from arming to the pair's stop
    assert ulg.read_bytes()[:7] == b"ULog\x01\x12\x35" and re.fullmatch(
        r"instance\d+_\d{4}-\d\d-\d\d_\d\d_\d\d_\d\d\.ulg", ulg.name
    ), ulg.name
    assert not [d for d in kept.iterdir() if "test_fly" in d.name]  # passed: nothing kept
    print("\n".join(line for line in out.splitlines() if "FLIGHT" in line or "passed" in line or "failed" in line))


@pytest.mark.sitl
@pytest.mark.timeout(300)
def test_two_pairs_at_once(pytester):
    pytester.makepyfile(
        test_two='''
        import math
        import threading
        import pytest
        from gcs_scripts.mission_files import MissionItem
        from trisitl_foundation.geodesy import ned_to_geodetic
        from trisitl.testing import ports_for

        def short_mission(home, north):
            """Take off to 2.5 m, fly `north` metres north, land there (a quick flight)."""
            lat, lon, _ = ned_to_geodetic(home, north, 0.0, 0.0)
            here = (int(round(home[0] * 1e7)), int(round(home[1] * 1e7)))
            there = (int(round(lat * 1e7)), int(round(lon * 1e7)))
            return [MissionItem(0, 3, 22, 1, 1, 0, 0, 0, math.nan, *here, 2.5),
                    MissionItem(1, 3, 16, 0, 1, 0, 0.3, 0, math.nan, *there, 2.5),
                    MissionItem(2, 3, 21, 0, 1, 0, 0, 0, math.nan, *there, 0.0)]

        # a paced speed: bounds what each of the two pairs takes of this 2-core machine
        # (docs/mission-testing.md, "Several pairs at once")
        @pytest.mark.sitl(speed=8)
        def test_two(sitl, sitl_factory):
            other = sitl_factory(params={"MIS_TAKEOFF_ALT": 3})
            assert other.instance != sitl.instance and other.system_id != sitl.system_id
            a, b = ports_for(sitl.instance), ports_for(other.instance)
            ports_a = {a.plant, a.gcs_own, a.api_remote, a.gcs_local, a.api_local}
            ports_b = {b.plant, b.gcs_own, b.api_remote, b.gcs_local, b.api_local}
            assert not ports_a & ports_b
            assert other.gcs.param_get("MIS_TAKEOFF_ALT") == 3 and sitl.gcs.param_get("MIS_TAKEOFF_ALT") != 3
            flights, errors = {}, []

            def fly(s):
                try:
                    flights[s.instance] = s.fly_mission(short_mission(s.home, 3.0 if s is sitl else 4.0),
                                                        timeout=200)
                except Exception as exc:
                    errors.append(exc)

            threads = [threading.Thread(target=fly, args=(s,)) for s in (sitl, other)]
            for t in threads:
                t.start()
            for t in threads:
                t.join(240)
            assert not errors, errors
            assert set(flights) == {sitl.instance, other.instance}
            for s in (sitl, other):
                f = flights[s.instance]
                f.assert_items_reached()
                f.assert_max_path_deviation(0.5)
                f.assert_landed_within(0.3)
                f.assert_landed_within(0.3, ned=(3.0 if s is sitl else 4.0, 0.0))
                f.assert_no_failsafe()
                # each ground station heard its own vehicle only
                assert {m.get_srcSystem() for m in s.vehicle.last.values()} == {s.system_id}
                assert s.log_path != (other if s is sitl else sitl).log_path
            print("TWO", [(s.instance, flights[s.instance].wall_s) for s in (sitl, other)])
    '''
    )
    result = _run(pytester)
    result.assert_outcomes(passed=1)


@pytest.mark.sitl
@pytest.mark.timeout(300)
def test_under_xdist(pytester, tmp_path):
    pytest.importorskip("xdist", reason="pytest-xdist is not installed")
    record = tmp_path / "instances"
    record.mkdir()
    pytester.makepyfile(
        test_par=f"""
        import json, os, time
        import pytest

        @pytest.mark.parametrize("k", range(2))
        def test_pair(sitl, k):
            with open(os.path.join({str(record)!r}, f"{{k}}.json"), "w") as f:
                json.dump({{"instance": sitl.instance, "worker": os.environ.get("PYTEST_XDIST_WORKER"),
                           "start": time.time()}}, f)
            sitl.gcs.pump(1.5)  # overlap with the other worker's pair
            assert sitl.gcs.vehicle.last["HEARTBEAT"].get_srcSystem() == sitl.system_id
            with open(os.path.join({str(record)!r}, f"{{k}}.json")) as f:
                data = json.load(f)
            data["end"] = time.time()
            with open(os.path.join({str(record)!r}, f"{{k}}.json"), "w") as f:
                json.dump(data, f)
    """
    )
    result = _run(pytester, "-n", "2")
    result.assert_outcomes(passed=2)
    runs = [json.loads(p.read_text()) for p in record.glob("*.json")]
    assert len({r["worker"] for r in runs}) == 2
    # pairs that ran at the same time had different instances
    for i, r in enumerate(runs):
        for q in runs[i + 1 :]:
            if r["start"] < q["end"] and q["start"] < r["end"]:
                assert r["instance"] != q["instance"], runs


def test_instance_leases_are_exclusive_across_processes(tmp_path, monkeypatch):
    """What makes the fixture safe under xdist: a lease held by one process is refused to another."""
    from trisitl.testing import reserve_instance

    monkeypatch.setenv("TRISITL_LOCK_DIR", str(tmp_path / "locks"))
    child = subprocess.Popen(
        [
            sys.executable,
            "-c",
            (
                "import sys; from trisitl.testing import reserve_instance; lease = reserve_instance(30, 199); "
                "print(lease.instance, flush=True); sys.stdin.readline(); lease.release(); "
                "print('released', flush=True); "
                "sys.stdin.readline()"
            ),
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        n = int(child.stdout.readline())
        with pytest.raises(RuntimeError, match="locked"):
            reserve_instance(n, n)
        # instance n + 10 shares a port with n (its API port is n's GCS port): refused too
        if n + 10 <= 199:
            with pytest.raises(RuntimeError):
                reserve_instance(n + 10, n + 10)
        child.stdin.write("\n")
        child.stdin.flush()
        assert child.stdout.readline().strip() == "released"
        import trisitl.testing as testing

        testing._taken.discard(n)  # an earlier test in this process may have used n; it is free now
        with reserve_instance(n, n) as lease:
            assert lease.instance == n
    finally:
        child.kill()
        child.wait(10)


def test_a_process_the_test_left_running_is_stopped_when_it_ends(pytester):
    """A test that starts a SITL (here a stand-in process, tracked as trisitl.testing tracks ``trisitl
    run`` and MAVProxy) and ends without stopping it: the plugin stops it, with a warning naming it, so it
    does not fly on through the tests after it. A process a fixture keeps for its scope is left alone."""
    pytester.makepyfile(
        test_leak="""
        import subprocess, sys
        import pytest
        from trisitl.testing import children

        def start(what):
            return children.track(subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"],
                                                   start_new_session=True), what)

        @pytest.fixture(scope="module")
        def kept():
            proc = start("the module's")
            yield proc
            proc.kill()
            proc.wait()

        def test_leaks():
            test_leaks.proc = start("stand-in SITL")

        def test_after(kept):
            assert test_leaks.proc.poll() is not None  # stopped when test_leaks ended
            test_after.kept = kept

        def test_fixture_kept_across_tests(kept):
            assert kept is test_after.kept and kept.poll() is None
    """
    )
    r = _run(pytester, "-W", "default", timeout=120)
    r.assert_outcomes(passed=3, warnings=1)
    r.stdout.fnmatch_lines(["*the test left running, now stopped: stand-in SITL*"])
