"""The ground-station tools end to end: real processes over loopback UDP.

A vehicle (``trisitl run --speed max``) is flown by ``gcs_scripts/setpoint.py``
as a user runs it; its flight log then goes through ``gcs_scripts/plot.py``.
Every wait has a timeout and the vehicle is always stopped.
"""

from __future__ import annotations

import json
import math
import os
import random
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TARGET = (2.0, -1.5, -3.5)  # local NED, m
YAW_DEG = 60.0
TOLERANCE = 0.2  # m (the tool's default)
FIGURES = [
    "position.png",
    "track.png",
    "position_error.png",
    "attitude.png",
    "tail.png",
    "rotors.png",
    "attitude_error.png",
    "integrator.png",
    "resolver.png",
]


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["MAVLINK20"] = "1"
    return env


from trisitl.testing import free_instance  # noqa: E402


def pick_instance(exclude: set[int] = frozenset()) -> int:
    return free_instance(60, 90)


class Sitl:
    """``trisitl run`` in its own process group; ``stop()`` always ends it (SIGTERM, then SIGKILL)."""

    def __init__(
        self,
        tmp: Path,
        instance: int,
        speed: str = "max",
        params: dict | None = None,
        extra_args: list[str] | tuple = (),
    ):
        self.instance = instance
        self.log_dir = tmp / "logs"
        self.cmd = [
            sys.executable,
            "-m",
            "trisitl.cli",
            "run",
            "--speed",
            speed,
            "--instance",
            str(instance),
            "--state-dir",
            str(tmp / "state"),
            "--log",
            str(self.log_dir),
            "--tlog",  # what the tests read the flight from
            "--quiet",
            *extra_args,
        ]
        for k, v in (params or {}).items():
            self.cmd += ["--param", f"{k}={v}"]
        self.out_path = tmp / "sitl.out"
        self.proc: subprocess.Popen | None = None

    def start(self) -> "Sitl":
        self._out = self.out_path.open("w")
        self.proc = subprocess.Popen(
            self.cmd,
            cwd=ROOT,
            env=_env(),
            stdout=self._out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout: float = 15.0) -> int | None:
        if self.proc is None:
            return None
        from trisitl.testing import release_instance, stop_process_group

        stop_process_group(self.proc, timeout)
        self._out.close()
        release_instance(self.instance)
        return self.proc.returncode

    def output(self) -> str:
        try:
            return self.out_path.read_text()[-3000:]
        except OSError:
            return ""

    def tlog(self) -> Path:
        logs = sorted(self.log_dir.glob("*.tlog"))
        assert logs, f"no .tlog in {self.log_dir}; vehicle output:\n{self.output()}"
        return logs[-1]


def run_setpoint(url: str, *args: str, timeout: float) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "gcs_scripts.setpoint", "--url", url, *args]
    return subprocess.run(
        cmd, cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL
    )


def vehicle_state(url: str, timeout: float = 10.0) -> tuple[bool, int]:
    """(armed, landed_state) as the vehicle reports them on its GCS link."""
    os.environ.setdefault("MAVLINK20", "1")
    from gcs_scripts.vehicle import Vehicle, mavlink

    v = Vehicle(url, timeout=timeout)
    try:
        v.connect(timeout)
        hb = v.wait("HEARTBEAT", lambda m: m.autopilot != mavlink.MAV_AUTOPILOT_INVALID, timeout)
        ext = v.wait("EXTENDED_SYS_STATE", None, timeout)
        return bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED), ext.landed_state
    finally:
        v.close()


def offboard_positions(tlog: Path, sysid: int) -> list[tuple[float, float, float, float]]:
    """(t, x, y, z) of the vehicle's LOCAL_POSITION_NED while its HEARTBEAT said OFFBOARD, from the log."""
    from gcs_scripts.tlog import Tlog
    from gcs_scripts.vehicle import mavlink
    from trisitl_foundation import px4_modes

    offboard = px4_modes.custom_mode("OFFBOARD")
    mode = None
    out = []
    for msg in Tlog(tlog, ["HEARTBEAT", "LOCAL_POSITION_NED"]):
        if msg.get_srcSystem() != sysid:
            continue
        if msg.get_type() == "HEARTBEAT" and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
            mode = msg.custom_mode
        elif msg.get_type() == "LOCAL_POSITION_NED" and mode == offboard:
            out.append((msg.time_boot_ms * 1e-3, msg.x, msg.y, msg.z))
    return out


# ============================================================ the flight
@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """One vehicle flown once by the setpoint tool; the vehicle is stopped before the tests look at the log."""
    tmp = tmp_path_factory.mktemp("gcs_tools")
    n = pick_instance()
    sitl = Sitl(tmp, n).start()
    url = f"udpin:127.0.0.1:{14550 + n}"
    t0 = time.monotonic()
    try:
        r = run_setpoint(
            url,
            "--rate",
            "100",
            "--timeout",
            "100",
            "--tolerance",
            str(TOLERANCE),
            "--hold",
            "3",
            *(f"{c:g}" for c in TARGET),
            f"{YAW_DEG:g}",
            timeout=130,
        )
        wall = time.monotonic() - t0
        state = None
        if r.returncode == 0 and sitl.alive():
            state = vehicle_state(url)
        alive = sitl.alive()
    finally:
        rc = sitl.stop()
    return {
        "run": r,
        "wall_s": wall,
        "state": state,
        "sitl_alive": alive,
        "sitl_rc": rc,
        "sitl": sitl,
        "sysid": 1 + n,
        "url": url,
        "tmp": tmp,
    }


@pytest.mark.sitl
def test_setpoint_flies_to_the_point_lands_and_disarms(flight):
    r = flight["run"]
    detail = f"stdout:\n{r.stdout}\nstderr:\n{r.stderr}\nvehicle:\n{flight['sitl'].output()}"
    assert r.returncode == 0, detail
    assert flight["sitl_alive"], detail
    assert "in OFFBOARD" in r.stdout and "landed and disarmed" in r.stdout, detail
    assert re.search(r"distance \d+\.\d+ m", r.stdout), "no progress lines\n" + detail
    m = re.search(r"^result: ok final_distance=(\S+) landed=yes$", r.stdout, re.M)
    assert m, detail
    assert float(m.group(1)) <= TOLERANCE

    armed, landed_state = flight["state"]
    assert not armed
    assert landed_state == 1  # MAV_LANDED_STATE_ON_GROUND

    # the log agrees: the last offboard position is within the tolerance of the target
    pos = offboard_positions(flight["sitl"].tlog(), flight["sysid"])
    assert pos, "no LOCAL_POSITION_NED in OFFBOARD in the log"
    t, x, y, z = pos[-1]
    assert math.dist((x, y, z), TARGET) <= TOLERANCE, (t, x, y, z)
    assert flight["wall_s"] < 100


@pytest.mark.sitl
def test_setpoint_times_out_when_nothing_listens(tmp_path):
    n = pick_instance()
    url = f"udpin:127.0.0.1:{14550 + n}"  # no vehicle sends here
    t0 = time.monotonic()
    r = run_setpoint(url, "--timeout", "3", "1", "2", "-3", timeout=30)
    wall = time.monotonic() - t0
    assert r.returncode != 0
    assert r.returncode != 2  # not a usage error
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert "timed out" in lines[0] and "heartbeat" in lines[0], r.stderr
    assert wall < 3 + 5, f"took {wall:.1f} s for a 3 s timeout"  # 3 s plus the interpreter's start


def test_setpoint_rejects_bad_arguments():
    r = run_setpoint("udpin:127.0.0.1:1", "--tolerance", "0", "1", "2", "-3", timeout=30)
    assert r.returncode == 2
    assert "tolerance" in r.stderr


# ============================================================== plotting
@pytest.mark.sitl
def test_plot_of_the_flight_log(flight, tmp_path):
    from gcs_scripts import plot

    out = tmp_path / "plots"
    rc = plot.main([str(flight["sitl"].tlog()), "--out", str(out)])
    assert rc == 0
    for name in FIGURES:
        p = out / name
        assert p.is_file() and p.stat().st_size > 10_000, name
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    s = json.loads((out / "summary.json").read_text())
    assert s["figures"] == FIGURES and s["skipped"] == {}
    assert s["position_source"].startswith("ground truth")
    assert s["vehicle_system_id"] == flight["sysid"]
    assert 5.0 < s["duration_s"] < 600.0
    assert s["max_altitude_m"] == pytest.approx(-TARGET[2], abs=0.3)
    assert max(abs(s["final_position_ned_m"][0] - TARGET[0]), abs(s["final_position_ned_m"][1] - TARGET[1])) < 0.3
    assert s["final_position_ned_m"][2] == pytest.approx(0.0, abs=0.1)  # landed
    modes = [m["mode"] for m in s["modes"] if m["armed"]]
    assert "OFFBOARD" in modes and "LAND" in modes
    assert 0.0 < s["position_error_by_mode"]["OFFBOARD"]["max_m"] < 1.0
    assert s["max_attitude_error_norm"] > 0.0


def test_plot_rejects_garbage_and_missing_files(tmp_path, capsys):
    from gcs_scripts.plot import main  # in this process: one matplotlib import, not one per file

    garbage = tmp_path / "garbage.tlog"
    garbage.write_bytes(random.Random(1).randbytes(50_000))
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    for path in (garbage, empty, tmp_path / "missing.tlog", tmp_path):
        out = tmp_path / f"out-{path.name}"
        code = main([str(path), "--out", str(out)])
        err = capsys.readouterr().err
        assert code == 2, (path, err)
        assert "error" in err and str(path.name) in err
        assert not (out / "summary.json").exists()


@pytest.mark.sitl  # loopback sockets (tests/README.md)
def test_the_ground_station_socket_holds_a_flood_of_telemetry():
    """A vehicle at --speed max sends its telemetry on its own clock; the ground station's UDP socket asks for
    RECEIVE_BUFFER_BYTES (capped by the kernel's rmem_max) so a moment off the core does not drop the ACK awaited."""
    import socket

    from gcs_scripts.vehicle import RECEIVE_BUFFER_BYTES, Vehicle

    v = Vehicle("udpin:127.0.0.1:0")
    try:
        cap = (
            int(Path("/proc/sys/net/core/rmem_max").read_text())
            if Path("/proc/sys/net/core/rmem_max").exists()
            else RECEIVE_BUFFER_BYTES
        )
        got = v.master.port.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        assert got >= min(RECEIVE_BUFFER_BYTES, cap)  # Linux reports twice what it grants
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        hb = bytes(v.master.mav.heartbeat_encode(6, 12, 0, 0, 0).pack(v.master.mav))
        n = 2000  # about seven times what the default buffer holds
        for _ in range(n):
            tx.sendto(hb, v.master.port.getsockname())
        tx.close()
        seen = 0
        while v.recv("HEARTBEAT", timeout=0.5) is not None:
            seen += 1
        assert seen == n if cap >= RECEIVE_BUFFER_BYTES else seen > 0
    finally:
        v.master.close()
