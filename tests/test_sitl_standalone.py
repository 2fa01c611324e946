"""SITL pair tests that start their own pairs: in their own module, so that
test_sitl.py's module-wide pair is stopped first and no third busy pair
competes for the two cores while these compare flights."""

import math
import os

import numpy as np
import pytest
from pymavlink import mavutil

from gcs_scripts.vehicle import mavlink
from sitl_helpers import SitlPair

pytestmark = pytest.mark.sitl  # real SITL processes over UDP (tests/README.md)


def _truth_after_liftoff(tlog, seconds=8.0):
    mlog = mavutil.mavlink_connection(str(tlog))
    rows = []
    alt0 = None
    t_start = 0  # the first sample off the ground, once rows has one
    while True:
        m = mlog.recv_match(type="HIL_STATE_QUATERNION")
        if m is None:
            break
        if rows and m.time_usec - t_start == rows[-1][0]:
            continue  # a step the plant sent again (a late answer on a loaded machine): logged twice, flown once
        if alt0 is None:
            alt0 = m.alt
        if not rows and m.alt > alt0 + 2:  # the first sample off the ground
            t_start = m.time_usec
        if rows or m.alt > alt0 + 2:
            rows.append((m.time_usec - t_start, m.lat, m.lon, m.alt, *m.attitude_quaternion))
            if rows[-1][0] > seconds * 1e6:
                break
    return np.array(rows)


def test_lockstep_flights_are_deterministic(tmp_path):
    """The lockstep loop (physics, controller, wire) gives the same flight twice. On ground truth with
    ideal sensors: the EKF's state at the takeoff depends on how many samples it had seen when the
    takeoff command arrived, and a ground station's command lands on a wall-clock-dependent step."""
    runs, outputs = [], []
    for k in range(2):
        p = SitlPair(tmp_path / f"run{k}", extra_args=["--estimator", "groundtruth", "--sensor-noise", "off"])
        v = p.start()
        try:
            v.arm()
            # let the idling motors settle (30 ms lag) so the flight does not depend on how long
            # the takeoff command took to arrive after the arming
            t_arm = v.wait("ATTITUDE").time_boot_ms
            v.wait("ATTITUDE", lambda m, t_arm=t_arm: m.time_boot_ms > t_arm + 2000)
            v.takeoff()
            v.wait_mode("HOLD", timeout=30)
            t_hold = v.wait("LOCAL_POSITION_NED").time_boot_ms
            v.wait("LOCAL_POSITION_NED", lambda m, t_hold=t_hold: m.time_boot_ms > t_hold + 6000)
        finally:
            outputs.append(p.stop())
        runs.append(_truth_after_liftoff(p.tlog, seconds=7.0))
    a, b = runs
    n = min(len(a), len(b))
    assert n > 7.0 * 250
    differ = np.nonzero(np.any(a[:n] != b[:n], axis=1))[0]
    assert differ.size == 0, f"first difference at row {differ[0]}: {a[differ[0]]} vs {b[differ[0]]}; {outputs}"


def test_parameters_survive_an_autopilot_restart(tmp_path):
    state = tmp_path / "state"
    with SitlPair(tmp_path / "a", state_dir=state) as p:
        assert p.vehicle.param_set("TRI_KI", 0.7) == pytest.approx(0.7, rel=1e-6)
        assert p.vehicle.param_set("COM_OF_LOSS_T", 2.5) == pytest.approx(2.5)
    assert (state / "params.json").exists()
    with SitlPair(tmp_path / "b", state_dir=state) as p:
        assert p.vehicle.param_get("TRI_KI") == pytest.approx(0.7, rel=1e-6)
        assert p.vehicle.param_get("COM_OF_LOSS_T") == pytest.approx(2.5)
        assert p.vehicle.param_get("TRI_KX") == pytest.approx(5.6, rel=1e-6)


def test_paper_preset_flies_newton_at_60_hz(tmp_path):
    with SitlPair(tmp_path, preset="paper") as p:
        v = p.vehicle
        assert v.param_get("TRI_CTRL_RATE") == 60.0 and v.param_get("TRI_RESOLVER") == 1
        v.arm()
        v.takeoff()
        v.wait_mode("HOLD", timeout=30)
        v.pump(2.0)
        m = v.wait("LOCAL_POSITION_NED")
        assert math.dist((m.x, m.y, m.z), (0.0, 0.0, -2.5)) < 0.15


def test_vehicle_refuses_to_arm_without_estimate_but_force_arms(tmp_path):
    """With no plant there is no estimate: arming is denied with a reason, force-arm works."""
    import subprocess
    import sys

    from gcs_scripts.vehicle import Vehicle
    from sitl_helpers import free_instance

    n = free_instance()
    v = Vehicle(f"udpin:127.0.0.1:{14550 + n}", timeout=10)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "trisitl.cli",
            "autopilot",
            "--instance",
            str(n),
            "--state-dir",
            str(tmp_path),
            "--no-log",
            "--quiet",
        ]
    )
    try:
        # no plant, no simulated clock: a wall-clock heartbeat says BOOT, commands are still answered
        hb = v.connect(10)
        assert hb.system_status == mavlink.MAV_STATE_BOOT
        v.pump(0.5)
        assert any("Waiting for the simulator" in s for s in v.statustexts)
        ack = v.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, check=False)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        assert any("Arming denied: no data from the simulator" in s for s in v.statustexts)
        ack = v.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196, check=False)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    finally:
        proc.terminate()
        proc.wait(10)
        v.close()


def test_a_pair_started_with_exit_with_stops_when_that_process_is_killed(tmp_path):
    """A test run killed by a timeout (SIGKILL: no fixture teardown) must leave no vehicle behind:
    the harness starts `trisitl run --exit-with <its pid>`, which stops its plant and autopilot once
    that process is gone."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from trisitl.testing import free_instance

    n = free_instance()
    starter = subprocess.Popen(
        [
            sys.executable,
            "-c",
            (
                "import subprocess, sys, time\n"
                f"p = subprocess.Popen([sys.executable, '-m', 'trisitl.cli', 'run', '--instance', '{n}', '--no-log', "
                f"'--quiet', '--state-dir', {str(tmp_path)!r}, '--exit-with', str(__import__('os').getpid())], "
                "start_new_session=True)\n"
                "print(p.pid, flush=True)\n"
                "time.sleep(600)\n"
            ),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    run_pid = int(starter.stdout.readline())
    try:
        time.sleep(1.0)
        assert _alive(run_pid)
        starter.send_signal(signal.SIGKILL)
        starter.wait(10)
        deadline = time.monotonic() + 15.0
        while _alive(run_pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(run_pid), "trisitl run outlived the process that started it"
        while _instance_processes(n) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _instance_processes(n), "its plant or autopilot outlived it"
    finally:
        if _alive(run_pid):
            os.killpg(run_pid, signal.SIGKILL)


def test_a_launcher_killed_outright_leaves_no_plant_or_autopilot(tmp_path):
    """`trisitl run` SIGKILLed (no handler runs: an OOM kill, a harness's kill -9): its plant and
    autopilot were started with `--exit-with <its pid>` and stop within a second of it."""
    import signal
    import subprocess
    import sys
    import time

    from trisitl.testing import free_instance

    n = free_instance()
    run = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "trisitl.cli",
            "run",
            "--instance",
            str(n),
            "--no-log",
            "--quiet",
            "--state-dir",
            str(tmp_path),
        ],
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 30.0
        while len(_instance_processes(n)) < 3 and time.monotonic() < deadline:
            time.sleep(0.1)
        children = [pid for pid in _instance_processes(n) if pid != run.pid]
        assert len(children) == 2, _instance_processes(n)
        run.send_signal(signal.SIGKILL)
        run.wait(10)
        deadline = time.monotonic() + 15.0
        while any(_alive(pid) for pid in children) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(pid) for pid in children), "a plant or autopilot outlived its launcher"
    finally:
        for pid in _instance_processes(n):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _alive(pid: int) -> bool:
    from trisitl_foundation.lifetime import process_alive

    return process_alive(pid)


def _instance_processes(n: int) -> list[int]:
    """Live processes of SITL instance ``n`` (plant, autopilot or run), from /proc."""
    import os

    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as fh:
                cmd = fh.read()
        except OSError:
            continue
        if b"trisitl.cli" in cmd and b"--instance\x00%d\x00" % n in cmd and _alive(int(pid)):
            found.append(int(pid))
    return found
