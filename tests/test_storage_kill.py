"""Crash-safe storage (autopilot/system/storage.py): ``kill -9`` at any moment of a write leaves the old or the
new parameters, mission, fence, rally points and signing key, never a broken file; the temporary files a
killed write leaves are removed at the next start; the flight log loses at most the last second.

The kill loop runs the autopilot's own stores in a forked child process that writes all five files as fast as it
can (fsync bound: most of its time is spent inside a write) and kills it KILLS times at random moments.
The last test kills the autopilot of a running ``trisitl run`` while a signed ground station sets
parameters."""

from __future__ import annotations

import json
import os
import random
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from autopilot.missions.fence_rally import FENCE_CIRCLE_INCLUSION, RALLY_POINT, validate_fence, validate_rally
from autopilot.mavlink.signing import SigningStore
from autopilot.missions.mission import FRAME_GLOBAL_INT, FRAME_LOCAL_NED, NAV_WAYPOINT, MissionStore, validate_mission
from autopilot.system.params import ParamStore
from autopilot.system.storage import remove_stale_temps, stale_temps, write_json_atomic
from trisitl_foundation import signing

ROOT = Path(__file__).resolve().parents[1]
KILLS = int(os.environ.get("TRISITL_KILLS", "50"))
MASS = 1.12
KEYS = [bytes([k]) * 32 for k in (1, 2, 3)]
LAT, LON = 473977420, 85455940


def write_forever(d: Path, ready_fd: int) -> None:
    """The writer: every store written again and again, as fast as it can, until it is killed."""
    params = ParamStore(MASS, d / "params.json")
    stores = [
        (MissionStore(d / "mission.json"), mission),
        (MissionStore(d / "fence.json", validate=validate_fence), fence),
        (MissionStore(d / "rally.json", validate=validate_rally), rally),
    ]
    key = SigningStore(d / "signing.json")
    os.write(ready_fd, b"ready\n")
    i = 0
    while True:
        i += 1
        params.set("MIS_TAKEOFF_ALT", 2.0 + (i % 10) * 0.5)
        for store, items in stores:
            store.replace(items(i))
        key.save(KEYS[i % 3], 1000 + i)


def fork_writer(d: Path) -> tuple[int, int]:
    """A forked writer (it has every module imported already: a kill a few milliseconds into its writes
    costs no interpreter start); its pid and the read end of its ready pipe."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        try:
            os.close(r)
            write_forever(d, w)
        finally:
            os._exit(1)
    os.close(w)
    return pid, r


def mission(i: int):
    from autopilot.missions.mission import MissionItem

    return [
        MissionItem(s, FRAME_LOCAL_NED, NAV_WAYPOINT, int(s == 0), 1, 0, 0.5, 0, 0, 2.0 * s, 1.0, -3.0)
        for s in range(1 + i % 5)
    ]


def fence(i: int):
    from autopilot.missions.mission import MissionItem

    return [MissionItem(0, FRAME_GLOBAL_INT, FENCE_CIRCLE_INCLUSION, 0, 1, 200.0 + i % 10, 0, 0, 0, LAT, LON, 0.0)]


def rally(i: int):
    from autopilot.missions.mission import MissionItem

    return [MissionItem(0, FRAME_GLOBAL_INT, RALLY_POINT, 0, 1, 0, 0, 0, 0, LAT + 300, LON, 500.0 + i % 10)]


def check_state(d: Path) -> None:
    """Every file there is whole and one the writer wrote (each store's own loader, no warning)."""
    if (d / "params.json").exists():
        p = ParamStore(MASS, d / "params.json")
        assert not p.load_warnings, p.load_warnings
        assert p["MIS_TAKEOFF_ALT"] in {2.0 + k * 0.5 for k in range(10)}
    for name, validate, sizes in (
        ("mission.json", validate_mission, range(1, 6)),
        ("fence.json", validate_fence, [1]),
        ("rally.json", validate_rally, [1]),
    ):
        if (d / name).exists():
            s = MissionStore(d / name, validate=validate)
            assert not s.load_warning, s.load_warning
            assert len(s.items) in sizes
    if (d / "signing.json").exists():
        key, ts = SigningStore(d / "signing.json").load()
        assert key in KEYS and ts > 1000


def test_stale_temporaries_are_found_and_removed(tmp_path):
    write_json_atomic(tmp_path / "params.json", {})
    (tmp_path / ".params.json-ab_cd123").write_text('{"half')  # what a write killed midway leaves
    (tmp_path / ".mission.json-q1w2e3r4").write_text("")
    (tmp_path / "notes.json").write_text("{}")  # not ours: kept
    (tmp_path / ".hidden").write_text("")
    assert [p.name for p in stale_temps(tmp_path)] == [".mission.json-q1w2e3r4", ".params.json-ab_cd123"]
    assert len(remove_stale_temps(tmp_path)) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == [".hidden", "notes.json", "params.json"]


@pytest.mark.sitl
@pytest.mark.timeout(600)
def test_kill_9_during_writes_leaves_old_or_new_files(tmp_path):
    rng = random.Random(14)
    d = tmp_path / "state"
    left_behind = 0
    for _ in range(KILLS):
        pid, ready_fd = fork_writer(d)
        try:
            ready, _, _ = select.select([ready_fd], [], [], 60.0)
            assert ready and os.read(ready_fd, 16) == b"ready\n", "the writer did not start"
            time.sleep(rng.uniform(0.02, 0.3))  # any moment of its writes
        finally:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            os.close(ready_fd)
        check_state(d)
        left_behind += len(remove_stale_temps(d))  # what the next start does
        assert not stale_temps(d)
    assert all((d / n).exists() for n in ("params.json", "mission.json", "fence.json", "rally.json", "signing.json"))
    print(f"{KILLS} kills, {left_behind} left a temporary file behind (killed inside a write)")
    assert left_behind > 0  # the kills did land inside writes


def test_housekeeping_flushes_the_flight_log_and_the_missions_current_item(tmp_path):
    """AutopilotNode.housekeeping (every HOUSEKEEPING_PERIOD = 1 s of wall time) puts what the log holds in
    the file: a crash then loses at most that second, not a 64 KiB buffer (over 3 s of log at speed 1).
    It also writes the mission's current item (the flight stack only marks it: the per-sample path
    writes no file): while armed at most once per PROGRESS_WRITE_PERIOD of plant time, disarmed at once."""
    from types import SimpleNamespace

    from autopilot.system.events import EventQueue
    from autopilot.mavlink.node import HOUSEKEEPING_PERIOD, AutopilotNode
    from autopilot.missions.mission import PROGRESS_WRITE_PERIOD, MissionProgress
    from autopilot.logger.tlog import TlogWriter

    assert HOUSEKEEPING_PERIOD <= 1.0
    log = TlogWriter(tmp_path / "x.tlog")
    ticks = []
    store = MissionStore(tmp_path / "mission.json")
    store.replace(mission(3))  # three waypoints, item 0 current, written
    progress = MissionProgress(store, EventQueue())
    fc = SimpleNamespace(mission=progress, time=10.0, armed=True)
    node = SimpleNamespace(
        tlog=log, ulog=None, signing=SimpleNamespace(tick=ticks.append), _check_log=lambda: None, fc=fc
    )
    log.write(b"\xfd" + bytes(20))
    assert (tmp_path / "x.tlog").stat().st_size == 0  # buffered
    AutopilotNode.housekeeping(node, 5.0)
    assert (tmp_path / "x.tlog").stat().st_size == 8 + 21 and ticks == [5.0]
    log.close()

    def stored() -> int:
        return json.loads((tmp_path / "mission.json").read_text())["current"]

    assert progress.set_current(1) and stored() == 0  # marked only
    AutopilotNode.housekeeping(node, 6.0)
    assert stored() == 1 and not progress.unsaved
    store.current, progress.unsaved = 2, True  # the mission moved on, in flight
    fc.time += PROGRESS_WRITE_PERIOD / 2
    AutopilotNode.housekeeping(node, 7.0)
    assert stored() == 1 and progress.unsaved  # not yet: at most once a PROGRESS_WRITE_PERIOD
    fc.armed = False
    AutopilotNode.housekeeping(node, 8.0)
    assert stored() == 2 and not progress.unsaved  # disarmed: at once


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _autopilot_pid(run_pid: int) -> int:
    for c in _children(run_pid):
        if b"autopilot" in Path(f"/proc/{c}/cmdline").read_bytes().split(b"\0"):
            return c
    raise AssertionError("no autopilot process under trisitl run")


@pytest.mark.sitl
@pytest.mark.timeout(300)
def test_autopilot_killed_while_setting_parameters_restarts_clean_and_its_log_is_a_second_behind(tmp_path):
    from gcs_scripts.vehicle import mavlink
    from trisitl.testing import SitlPair

    key_file = tmp_path / "key"
    key_file.write_text(KEYS[0].hex())
    pair = SitlPair(tmp_path, speed="1", signing_key=key_file)
    pair.state_dir.mkdir(parents=True)
    (pair.state_dir / ".params.json-zzzzzzzz").write_text('{"MIS_TAK')  # an earlier crash's leftover
    v = pair.start(timeout=60)
    try:
        assert not stale_temps(pair.state_dir)  # removed at start
        pid = _autopilot_pid(pair.proc.pid)
        sent = set()
        end = time.monotonic() + 4.0  # more than one 64 KiB buffer of log at speed 1 (about 19 KB/s)
        i = 0
        while time.monotonic() < end:  # PARAM_SETs without waiting for the answers: writes all the time
            i += 1
            value = 2.0 + (i % 10) * 0.5
            sent.add(value)
            v.master.mav.param_set_send(v.target_system, 1, b"MIS_TAKEOFF_ALT", value, mavlink.MAV_PARAM_TYPE_REAL32)
            v.pump(0.01)
        seen_ms = max(m.time_boot_ms for m in v.last.values() if hasattr(m, "time_boot_ms"))
        os.kill(pid, signal.SIGKILL)
    finally:
        pair.stop()
    stored = json.loads((pair.state_dir / "params.json").read_text())
    # a value equal to the default (2.5, every tenth set) is not written: the file then has no entry for it
    assert stored.get("MIS_TAKEOFF_ALT", ParamStore(MASS).definition("MIS_TAKEOFF_ALT").default) in sent
    assert SigningStore(pair.state_dir / "signing.json").load()[0] == KEYS[0]
    # the log: flushed every second of wall time, so it reaches within about a second (speed 1) of the last
    # telemetry the ground station saw before the kill
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(pair.tlog))
    last_ms = 0
    while True:
        m = log.recv_match()
        if m is None:
            break
        t = getattr(m, "time_boot_ms", None)
        if t is not None and m.get_srcSystem() == v.target_system:
            last_ms = max(last_ms, t)
    print(f"ground station saw t={seen_ms} ms, the log reaches t={last_ms} ms")
    assert last_ms >= seen_ms - 1500


@pytest.mark.sitl
@pytest.mark.timeout(900)
def test_the_autopilot_killed_in_a_loop_while_parameters_missions_fence_rally_and_key_are_written(tmp_path):
    """The autopilot process itself (no plant: its ground-station links serve alone), killed at a random
    moment while a signed ground station sets parameters, uploads the mission, fence and rally points and
    sends SETUP_SIGNING; each start must find whole files and remove the previous kill's temporaries."""
    import threading
    from dataclasses import astuple

    from gcs_scripts.mission import MissionClient
    from gcs_scripts.mission_files import MissionItem as WireItem
    from gcs_scripts.vehicle import GcsError, Vehicle, mavlink
    from trisitl_foundation.hil import ports_for
    from trisitl.testing import reserve_instance

    kills = int(os.environ.get("TRISITL_AUTOPILOT_KILLS", "5"))
    rng = random.Random(41)
    d = tmp_path / "state"
    key_file = tmp_path / "key"
    key_file.write_text(KEYS[0].hex())
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    left_before: list[Path] = []
    writes = inside = 0
    with reserve_instance() as lease:
        n = lease.instance
        ports = ports_for(n)
        for _ in range(kills):
            proc = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "trisitl.cli",
                    "autopilot",
                    "--instance",
                    str(n),
                    "--state-dir",
                    str(d),
                    "--no-log",
                    "--quiet",
                    "--gcs-port",
                    "0",
                    "--signing-key",
                    str(key_file),
                ],
                cwd=ROOT,
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=(tmp_path / "autopilot.err").open("a"),
            )
            v = Vehicle(f"udpout:127.0.0.1:{ports.gcs_local}", source_system=250, timeout=5, signing_key=KEYS[0])
            v.target_system = v.master.target_system = ports.system_id
            killer = threading.Timer(rng.uniform(1.0, 4.0), lambda p=proc: p.send_signal(signal.SIGKILL))
            try:
                up = v.param_value("MIS_TAKEOFF_ALT", timeout=2.0, tries=30)  # the autopilot is serving
                assert up is not None, (
                    "the autopilot did not answer: " + (tmp_path / "autopilot.err").read_text()[-2000:]
                )
                assert not [p for p in left_before if p.exists()], "a killed write's temporary survived a start"
                killer.start()
                i = 0
                while proc.poll() is None:
                    i += 1
                    for _ in range(5):
                        v.master.mav.param_set_send(
                            ports.system_id, 1, b"MIS_TAKEOFF_ALT", 2.0 + (i % 10) * 0.5, mavlink.MAV_PARAM_TYPE_REAL32
                        )
                    v.master.mav.setup_signing_send(ports.system_id, 1, list(KEYS[0]), signing.now_timestamp())
                    for kind, items in (
                        (mavlink.MAV_MISSION_TYPE_MISSION, mission),
                        (mavlink.MAV_MISSION_TYPE_FENCE, fence),
                        (mavlink.MAV_MISSION_TYPE_RALLY, rally),
                    ):
                        try:
                            MissionClient(v, 0.3, 1, kind).upload([WireItem(*astuple(it)) for it in items(i)])
                            writes += 1
                        except GcsError:
                            break
            finally:
                killer.cancel()
                if proc.poll() is None:
                    proc.send_signal(signal.SIGKILL)
                proc.wait(30)
                v.close()
            check_state(d)
            left_before = stale_temps(d)
            inside += bool(left_before)
    assert writes > kills  # uploads were completing while the kills came
    print(f"{kills} kills of the autopilot, {inside} inside a write (a temporary left), {writes} uploads acknowledged")
