"""Helpers for tests that fly the real SITL pair: free instance numbers and a
context manager around ``trisitl run``; and :class:`Sitl`, the object the
pytest plugin's ``sitl`` fixture yields (``trisitl/pytest_plugin.py``) and
``trisitl check`` flies with (``docs/mission-testing.md``).

Instance numbers are safe across processes (pytest-xdist workers, parallel
CI jobs): an instance is taken by locking one file per UDP port it uses
(``fcntl.flock`` under ``$TRISITL_LOCK_DIR``, default
``<tempdir>/trisitl-port-locks``; the kernel drops the locks when the
process ends, so none go stale), then checking that the ports are free on
loopback. Starting retries on another instance when a process that does not
take the locks grabbed a port in between (the pair exits with "cannot bind").
"""

from __future__ import annotations

import glob
import math
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, cast

from trisitl_foundation import cpu
from trisitl_foundation.hil import ports_for

if TYPE_CHECKING:
    from gcs_scripts.vehicle import Vehicle
from trisitl_foundation.signing import read_key_file
from trisitl_foundation.view_wire import truth_port

try:
    import fcntl
except ImportError:  # not POSIX: the bind check alone
    fcntl = None  # type: ignore[assignment]  # (checked before use)

_taken: set[int] = set()
_held: dict[int, "InstanceLease"] = {}  # free_instance's leases: kept until the pair using it stops (release_instance)
LOCK_DIR_ENV = "TRISITL_LOCK_DIR"


class Children:
    """The processes this test process started (``trisitl run``, a ground station such as MAVProxy): the
    pytest plugin stops any that a test left running when it ends, so one test's leak never flies on
    through the tests after it (trisitl/pytest_plugin.py)."""

    def __init__(self):
        self._procs: list[tuple[subprocess.Popen, str]] = []

    def track(self, proc: subprocess.Popen, what: str) -> subprocess.Popen:
        self._procs = [(p, w) for p, w in self._procs if p.poll() is None]
        self._procs.append((proc, what))
        return proc

    def running(self) -> dict[int, tuple[subprocess.Popen, str]]:
        """By process id, those still running."""
        return {p.pid: (p, w) for p, w in self._procs if p.poll() is None}


children = Children()


def instance_ports(n: int) -> tuple[int, ...]:
    """The UDP ports a test's instance ``n`` needs to itself: the shared ground-station port (14550) is not
    one of them: the harness starts its vehicles with ``--gcs-port 0`` (a fleet: its first vehicle's own port)."""
    p = ports_for(n)
    return (p.plant, p.gcs_local, p.api_local, p.gcs_own, p.api_remote, p.view_local, truth_port(n))


def ports_free(n: int) -> bool:
    """Every UDP port instance ``n`` uses is free on loopback right now."""
    socks = []
    try:
        for port in instance_ports(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        for s in socks:
            s.close()


def free_udp_port() -> int:
    """A UDP port free on loopback right now (the kernel's pick; free until someone else takes it)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def free_instance(lo: int = 20, hi: int = 199) -> int:
    """An instance in ``lo..hi`` whose ports are free and that this process has not handed out.

    Instance N's GCS port is instance N+10's API port, so the ports are
    checked, not just the numbers. The ports' lock files (see the module
    docstring) stay locked by this process, so other processes using these
    helpers do not pick the same instance."""
    rng = random.Random(os.getpid() ^ time.monotonic_ns())
    candidates = [n for n in range(lo, hi + 1) if n not in _taken]
    rng.shuffle(candidates)
    for n in candidates:
        if any(set(instance_ports(n)) & set(instance_ports(m)) for m in _taken):
            continue
        lease = _try_lease(n)
        if lease is None:
            continue
        if ports_free(n):
            _taken.add(n)
            _held[n] = lease
            return n
        lease.release()
    raise RuntimeError(f"no free trisitl instance in {lo}..{hi}")


def release_instance(n: int) -> None:
    """Give back an instance :func:`free_instance` handed out (its pair has stopped): its ports' locks
    are released and it may be handed out again. Unknown numbers are ignored."""
    _taken.discard(n)
    lease = _held.pop(n, None)
    if lease is not None:
        lease.release()


# ------------------------------------------------------- cross-process leases
def lock_dir() -> Path:
    d = Path(os.environ.get(LOCK_DIR_ENV) or Path(tempfile.gettempdir()) / "trisitl-port-locks")
    try:
        d.mkdir(parents=True, exist_ok=True)
        os.chmod(d, 0o1777)  # shared by every user of the machine, like /tmp
    except OSError:
        pass
    return d


class InstanceLease:
    """An instance whose UDP ports this process holds the lock files of; ``release()`` gives them back."""

    def __init__(self, instance: int, fds: list[int]):
        self.instance = instance
        self._fds = fds

    def release(self) -> None:
        for fd in self._fds:
            try:
                os.close(fd)  # closing drops the flock
            except OSError:
                pass
        self._fds = []

    def __enter__(self) -> "InstanceLease":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _try_lease(n: int) -> InstanceLease | None:
    """Lock every port file of instance ``n`` without waiting; None when another process holds one."""
    if fcntl is None:
        return InstanceLease(n, [])
    d = lock_dir()
    fds: list[int] = []
    for port in sorted(set(instance_ports(n))):
        path = d / f"udp-{port}.lock"
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError:
            try:  # another user's lock file: flock works on a read-only descriptor too
                fd = os.open(path, os.O_RDONLY)
            except OSError:
                continue  # cannot lock here: rely on the bind check for this port
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            InstanceLease(n, fds).release()
            return None
        fds.append(fd)
    return InstanceLease(n, fds)


def _worker_index() -> tuple[int, int]:
    """(index, count) of this pytest-xdist worker (``PYTEST_XDIST_WORKER`` gwN), (0, 1) outside xdist."""
    w = os.environ.get("PYTEST_XDIST_WORKER", "")
    try:
        index = int(w[2:]) if w.startswith("gw") else 0
    except ValueError:
        index = 0
    try:
        count = max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
    except ValueError:
        count = 1
    return index, max(count, index + 1)


def _worker_order(numbers: list[int]) -> list[int]:
    """``numbers`` in the order this process tries them: its pytest-xdist worker's stripe first (gwK of W:
    the K-th of W equal slices), then the rest, each in random order."""
    index, count = _worker_index()
    rng = random.Random(os.getpid() ^ time.monotonic_ns())
    size = max(1, len(numbers) // count)
    mine = numbers[index * size : (index + 1) * size]
    rest = [n for n in numbers if n not in mine]
    rng.shuffle(mine)
    rng.shuffle(rest)
    return mine + rest


def reserve_instance(lo: int = 20, hi: int = 199, avoid: set[int] | None = None) -> InstanceLease:
    """Lease an instance in ``lo..hi``: its port lock files taken and its ports free right now.

    Under pytest-xdist each worker tries its own stripe of the range first
    (worker gwK of W: the K-th of W equal slices, in random order), then the
    rest; the locks make the choice exclusive whatever the order."""
    avoid = set(avoid or ())
    for n in _worker_order(list(range(lo, hi + 1))):
        if n in avoid or n in _taken:
            continue
        lease = _try_lease(n)
        if lease is None:
            continue
        if ports_free(n):
            return lease
        lease.release()
    raise RuntimeError(f"no free trisitl instance in {lo}..{hi} (every one is locked or has a port in use)")


class BlockLease:
    """Consecutive instances ``first .. first + count - 1`` leased together (a fleet for one test)."""

    def __init__(self, leases: list[InstanceLease]):
        self.leases = leases
        self.instance = leases[0].instance
        self.count = len(leases)

    def release(self) -> None:
        for lease in self.leases:
            lease.release()
        self.leases = []

    def __enter__(self) -> "BlockLease":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def reserve_instances(count: int, lo: int = 20, hi: int = 199, avoid: set[int] | None = None) -> BlockLease:
    """Lease ``count`` consecutive instances (:func:`reserve_instance` for each, the same stripes under
    pytest-xdist); their ports must not overlap (count <= 10: instance N's own GCS port is N+10's API port)."""
    if not 1 <= count <= 10:
        raise ValueError(f"a leased fleet has 1..10 vehicles, got {count}")
    avoid = set(avoid or ())
    for first in _worker_order(list(range(lo, hi - count + 2))):
        block = range(first, first + count)
        if any(n in avoid or n in _taken for n in block):
            continue
        leases: list[InstanceLease] = []
        for n in block:
            lease = _try_lease(n)
            if lease is None or not ports_free(n):
                if lease is not None:
                    lease.release()
                break
            leases.append(lease)
        if len(leases) == count:
            return BlockLease(leases)
        for lease in leases:
            lease.release()
    raise RuntimeError(f"no {count} consecutive free trisitl instances in {lo}..{hi}")


def stop_process_group(proc: subprocess.Popen, timeout: float = 15.0) -> int | None:
    """SIGTERM (``trisitl run`` then stops both children and closes its log), wait, then SIGKILL
    whatever is left of the process group (``start_new_session=True``). Returns the exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        pass
    return proc.returncode


class SitlPair:
    """``trisitl run`` for a test, in its own process group; ``stop()`` always ends it."""

    def __init__(
        self,
        tmp: Path,
        speed: str = "max",
        preset: str = "default",
        instance: int | None = None,
        params: dict | None = None,
        state_dir: Path | None = None,
        link: str = "gcs",
        airframe: str | None = None,
        home: str | None = None,
        extra_args: list[str] | tuple = (),
        output: Path | None = None,
        count: int = 1,
        signing_key: Path | None = None,
    ):
        self.instance = free_instance() if instance is None else instance
        self.signing_key = signing_key  # a key file: the vehicle signs (run --signing-key), and start()'s client
        self.count = count
        self.tmp = Path(tmp)
        self.state_dir = state_dir or self.tmp / f"state{self.instance}"
        self.log_dir = self.tmp / f"logs{self.instance}"
        self.speed, self.preset = speed, preset
        self.params = params or {}
        self.airframe, self.home, self.extra_args = airframe, home, list(extra_args)
        self.output = Path(output) if output is not None else None  # the pair's stdout/stderr go here (else a pipe)
        p = ports_for(self.instance)
        self.url = f"udpin:127.0.0.1:{p.gcs_own if link == 'gcs' else p.api_remote}"
        # where the vehicles' GCS links meet: nowhere for one vehicle (its own port only: 14550 is yours),
        # the first vehicle's own port for a fleet (a ground station there sees every vehicle)
        self.gcs_port = 0 if count == 1 else p.gcs_own
        self.proc: subprocess.Popen | None = None
        self.vehicle: Vehicle | GroundStation | None = None  # (a Sitl hands it its GroundStation)

    def command(self) -> list[str]:
        cmd = [
            sys.executable,
            "-m",
            "trisitl.cli",
            "run",
            "--speed",
            str(self.speed),
            "--instance",
            str(self.instance),
            "--preset",
            self.preset,
            "--state-dir",
            str(self.state_dir),
            "--log",
            str(self.log_dir),
            "--tlog",  # the ground truth the flight checks read (flight_checks.read_tlog)
            "--quiet",
            "--gcs-port",
            str(self.gcs_port),
        ]
        if self.count != 1:
            cmd += ["--count", str(self.count)]
        if self.airframe is not None:
            cmd += ["--airframe", str(self.airframe)]
        if self.home is not None:
            cmd.append(f"--home={self.home}")  # "=": a southern latitude starts with "-"
        for k, v in self.params.items():
            cmd += ["--param", f"{k}={v}"]
        if self.signing_key is not None:
            cmd += ["--signing-key", str(self.signing_key)]
        index, workers = _worker_index()
        if workers > 1 and self.count == 1 and "--pin" not in self.extra_args:
            # pytest-xdist: the workers' pairs share the cores; each worker's pair on a core of its own turn
            # (docs/sitl.md, "Several vehicles")
            cmd += ["--pin", str(cpu.cpu_for(index))]
        return cmd + ["--exit-with", str(os.getpid())] + self.extra_args  # a killed test run leaves no vehicle

    def launch(self) -> subprocess.Popen:
        """Start ``trisitl run`` (its own process group) without connecting to it."""
        if self.output is not None:
            self.output.parent.mkdir(parents=True, exist_ok=True)
            with self.output.open("ab") as out:
                self.proc = subprocess.Popen(
                    self.command(), stdout=out, stderr=subprocess.STDOUT, start_new_session=True
                )
        else:
            self.proc = subprocess.Popen(
                self.command(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
            )
        return children.track(self.proc, f"trisitl run (instance {self.instance})")

    def start(self, timeout: float = 30.0):
        from gcs_scripts.vehicle import Vehicle
        from trisitl_foundation.signing import read_key_file

        key = read_key_file(self.signing_key) if self.signing_key is not None else None
        self.vehicle = Vehicle(self.url, timeout=timeout, signing_key=key)  # listen before the vehicle sends
        self.launch()
        try:
            self.vehicle.connect(timeout)
            self.vehicle.wait_healthy(timeout)
        except Exception:
            self.stop()
            raise
        return self.vehicle

    def stop(self) -> str:
        out = ""
        if self.vehicle is not None:
            self.vehicle.close()
            self.vehicle = None
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGTERM)
            try:
                out, _ = self.proc.communicate(timeout=15)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                try:
                    out, _ = self.proc.communicate(timeout=5)
                except subprocess.TimeoutExpired:  # never raise here: the caller goes on stopping the rest
                    out = f"trisitl run (pid {self.proc.pid}) still running 5 s after SIGKILL"
            self.proc = None
        release_instance(self.instance)  # stopped: a session of many tests does not run out of instances
        if self.output is not None:
            try:
                out = self.output.read_text(errors="replace")
            except OSError:
                out = ""
        return out or ""

    def tlog_of(self, instance: int) -> Path:
        """The .tlog of one vehicle of the fleet."""
        logs = sorted(glob.glob(str(self.log_dir / f"*_instance{instance}.tlog")))
        if not logs:
            raise FileNotFoundError(f"no .tlog of instance {instance} in {self.log_dir}")
        return Path(logs[-1])

    @property
    def tlog(self) -> Path:
        if self.count != 1:
            return self.tlog_of(self.instance)
        logs = sorted(glob.glob(str(self.log_dir / "*.tlog")))
        if not logs:
            raise FileNotFoundError(f"no .tlog in {self.log_dir}")
        return Path(logs[-1])

    def __enter__(self) -> "SitlPair":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


# ====================================================================== Sitl
DEFAULT_STARTUP_TIMEOUT = 60.0
TLOG_BUFFER = 1 << 16  # autopilot/logger/tlog.py writes through a 64 KiB buffer
_run_options: set[str] | None = None


class SitlStartError(RuntimeError):
    """The pair did not start, or the vehicle never became healthy; the message has the reason and the
    tail of the processes' output."""


class SitlOptionError(ValueError):
    """An option this trisitl cannot honour (e.g. ``sensor_noise`` without ``trisitl run --sensor-noise``)."""


def run_options() -> set[str]:
    """The options ``trisitl run --help`` lists (cached per process)."""
    global _run_options
    if _run_options is None:
        r = subprocess.run(
            [sys.executable, "-m", "trisitl.cli", "run", "--help"], capture_output=True, text=True, timeout=60
        )
        _run_options = {tok.strip(",[]") for tok in r.stdout.split() if tok.startswith(("--", "[--"))}
    return _run_options


def resolve_home(home) -> str | None:
    """``home`` for ``trisitl run --home``: None, ``(lat, lon, alt)``, ``"LAT,LON,ALT"``, or a mission file
    (``.plan`` / QGC WPL) whose planned home is used."""
    if home is None:
        return None
    if isinstance(home, (tuple, list)):
        if len(home) != 3:
            raise SitlOptionError(f"home must be (lat, lon, alt), got {home!r}")
        return ",".join(repr(float(v)) for v in home)
    text = str(home)
    parts = text.split(",")
    if len(parts) == 3:
        try:
            [float(p) for p in parts]
            return text
        except ValueError:
            pass
    path = Path(text)
    if path.is_file():
        from gcs_scripts.mission_files import read_mission

        mission = read_mission(path)
        if mission.home is None:
            raise SitlOptionError(f"home={text}: the mission file names no home position")
        return ",".join(repr(float(v)) for v in mission.home)
    raise SitlOptionError(f"home must be (lat, lon, alt), 'LAT,LON,ALT' or a mission file, got {home!r}")


class GroundStation:
    """A ground station on a private link: :class:`gcs_scripts.vehicle.Vehicle` (every method of it:
    ``arm``, ``disarm``, ``set_mode``, ``takeoff``, ``land``, ``wait_mode``, ``param_get``, ``param_set``,
    ``recv``, ...) plus missions and positions.

    It talks to the autopilot's own GCS port (``udpout``; the autopilot answers every peer that talks to
    it), so the ports ground stations listen on (``gcs_url``, ``mavsdk_url``) stay free for yours."""

    def __init__(self, url: str, timeout: float = 30.0, signing_key: bytes | None = None):
        from gcs_scripts.mission import MissionClient
        from gcs_scripts.vehicle import Vehicle

        self.vehicle = Vehicle(url, timeout=timeout, signing_key=signing_key)
        self.missions = MissionClient(self.vehicle)
        self.items: list | None = None  # the last mission uploaded

    def __getattr__(self, name):
        if name == "vehicle":
            raise AttributeError(name)
        return getattr(self.vehicle, name)

    # ------------------------------------------------------------ the link
    def connect(self, timeout: float = 30.0, alive=None):
        """Say hello until the vehicle's HEARTBEAT comes; ``alive()`` False aborts (the process died)."""
        return self.vehicle.connect(timeout, alive=alive, hello=True)

    # ---------------------------------------------------------- positions
    def sim_time(self) -> float | None:
        """The vehicle's clock (simulated seconds) from the newest message that carries it."""
        ts = [m.time_boot_ms for m in self.vehicle.last.values() if hasattr(m, "time_boot_ms")]
        return max(ts) * 1e-3 if ts else None

    @property
    def home(self) -> tuple[float, float, float] | None:
        """(lat, lon, alt AMSL) of home, from the last HOME_POSITION."""
        h = self.vehicle.last.get("HOME_POSITION")
        return None if h is None else (h.latitude * 1e-7, h.longitude * 1e-7, h.altitude * 1e-3)

    def position_ned(self, timeout: float = 5.0) -> tuple[float, float, float]:
        """The next LOCAL_POSITION_NED as metres NED about home: the autopilot's estimate (the EKF on
        the default preset: about 2 cm from the truth; ground truth to 1 cm with TRI_ESTIMATOR 0); after a flight,
        :meth:`Sitl.flight` reads the truth itself from the .tlog."""
        x, y, z = self.vehicle.position(timeout)
        h = self.vehicle.last.get("HOME_POSITION")
        hx, hy, hz = (h.x, h.y, h.z) if h is not None else (0.0, 0.0, 0.0)
        return (x - hx, y - hy, z - hz)

    def altitude(self, timeout: float = 5.0) -> float:
        """Metres above home, now."""
        return -self.position_ned(timeout)[2]

    # ------------------------------------------------------------ flying
    def takeoff_to(self, altitude: float, timeout: float = 60.0, tolerance: float = 0.3) -> None:
        """Arm if needed, take off to ``altitude`` metres above home, and wait until it holds there."""
        v = self.vehicle
        if not v.armed:
            v.arm()
        home = self.home
        v.takeoff(home[2] + altitude if home is not None else math.nan)
        v.wait_takeoff(timeout, altitude=altitude, tolerance=tolerance)

    def land_and_wait(self, timeout: float = 120.0) -> None:
        """NAV_LAND, then wait for the disarm."""
        self.vehicle.land()
        self.vehicle.wait_disarmed(timeout=timeout)

    # ----------------------------------------------------------- missions
    def upload_mission(self, mission) -> list:
        """Upload a mission file (``.plan`` / QGC WPL), a ``Mission`` or a list of ``MissionItem``."""
        from gcs_scripts.mission_files import normalise

        items = normalise(mission_items(mission)[0])
        self.missions.upload(items)
        self.items = items
        return items

    def start_mission(self, timeout: float = 60.0) -> None:
        """Fly the uploaded mission from its current item (arms and takes off as needed)."""
        from gcs_scripts.mission import start_mission

        start_mission(self.missions, self.items, timeout=timeout, say=lambda s: None)

    def wait_mission_end(self, timeout: float = 180.0) -> list[int]:
        """Until the last item is reached and, when the mission lands, the vehicle has disarmed.
        Returns the items reached (MISSION_ITEM_REACHED seqs in order)."""
        from gcs_scripts.mission_files import CMD_NAV_LAND, CMD_NAV_RETURN_TO_LAUNCH
        from gcs_scripts.vehicle import Deadline, GcsError, GcsTimeout

        items = self.items
        if not items:
            raise GcsError("no mission uploaded through this ground station")
        lands = any(it.command in (CMD_NAV_LAND, CMD_NAV_RETURN_TO_LAUNCH) for it in items)
        v = self.vehicle
        reached: list[int] = []

        def note(m):
            if m.get_type() == "MISSION_ITEM_REACHED" and (not reached or reached[-1] != m.seq):
                reached.append(m.seq)

        try:
            v.wait(
                ["MISSION_ITEM_REACHED", "HEARTBEAT"],
                lambda m: reached and reached[-1] == len(items) - 1 and (not lands or not v.armed),
                Deadline(timeout),
                "the mission to end",
                note,
            )
        except GcsTimeout as exc:
            raise GcsTimeout(f"{exc} (reached {reached})") from None
        return reached

    def fly_mission(self, mission, timeout: float = 180.0, say=None, on_message=None):
        """Upload, start and follow to the end (:func:`gcs_scripts.mission.fly`); returns its FlyResult.
        ``on_message(msg)`` sees every message in flight; a GcsError it raises ends the flight (NAV_LAND)."""
        from gcs_scripts.mission import fly

        items = mission_items(mission)[0]
        self.items = items
        return fly(self.missions, items, timeout=timeout, say=say or (lambda s: None), on_message=on_message)

    def close(self) -> None:
        self.vehicle.close()


def mission_items(mission) -> tuple[list, tuple | None]:
    """(items, planned home) of a mission file path, a ``Mission`` or a list of items."""
    from gcs_scripts.mission_files import Mission, read_mission

    if isinstance(mission, (str, os.PathLike)):
        m = read_mission(mission)
        return list(m.items), m.home
    if isinstance(mission, Mission):
        return list(mission.items), mission.home
    return list(mission), None


class _BindFailure(Exception):
    pass


DEFAULT_ABORT_DEVIATION = 50.0  # m from the planned path: the flight is not following the plan at all
DEFAULT_ABORT_TILT_DEG = 60.0  # PX4's failure detector default (FD_FAIL_R / FD_FAIL_P)
TILT_HOLD_S = 0.5


class _FlightMonitor:
    """Watches a mission flight on the ground-station link and ends it (raising GcsError inside
    gcs_scripts.mission.fly) when the vehicle is far off the planned path or has lost control."""

    def __init__(self, path, home_local, abort_deviation: float | None, abort_tilt_deg: float | None):
        self.path = path
        self.home_local = home_local
        self.abort_deviation = abort_deviation
        self.tilt = math.radians(abort_tilt_deg) if abort_tilt_deg is not None else None
        self.tilted_since: float | None = None

    def __call__(self, m) -> None:
        from gcs_scripts.vehicle import GcsError

        kind = m.get_type()
        if kind == "LOCAL_POSITION_NED" and self.path is not None and self.abort_deviation is not None:
            from trisitl.flight_checks import distance_to_path

            h = self.home_local
            p = (m.x - h[0], m.y - h[1], m.z - h[2])
            d, leg = distance_to_path(p, self.path)
            if d > self.abort_deviation:
                raise GcsError(
                    f"aborted: {d:.1f} m from the planned path (more than {self.abort_deviation:g} m; "
                    f"nearest leg {leg}) at t={m.time_boot_ms * 1e-3:.1f} s"
                )
        elif kind == "ATTITUDE" and self.tilt is not None:
            t = m.time_boot_ms * 1e-3
            if abs(m.roll) > self.tilt or abs(m.pitch) > self.tilt:
                if self.tilted_since is None:
                    self.tilted_since = t
                elif t - self.tilted_since >= TILT_HOLD_S:
                    raise GcsError(
                        f"aborted: the vehicle lost control (roll {math.degrees(m.roll):.0f} deg, "
                        f"pitch {math.degrees(m.pitch):.0f} deg for {t - self.tilted_since:.1f} s, "
                        f"beyond {math.degrees(self.tilt):.0f} deg) at t={t:.1f} s"
                    )
            else:
                self.tilted_since = None


class FleetVehicle:
    """One vehicle of a fleet started by ``Sitl(count=N)``: ``instance``, ``system_id``, ``gcs`` (a
    :class:`GroundStation` on its own link), ``gcs_url`` (its own ground-station port, 14550+N),
    ``mavsdk_url`` (its API port, 14540+N), ``log_path``, ``flight()``."""

    def __init__(self, sitl: "Sitl", instance: int, gcs: GroundStation):
        self.sitl = sitl
        self.instance = instance
        self.gcs = gcs
        p = ports_for(instance)
        self.system_id = p.system_id
        self.gcs_url = f"udpin:127.0.0.1:{p.gcs_own}"
        self.mavsdk_url = f"udpin://0.0.0.0:{p.api_remote}"

    @property
    def log_path(self) -> Path | None:
        try:
            return cast(SitlPair, self.sitl.pair).tlog_of(self.instance)  # (a started Sitl's)
        except FileNotFoundError:
            return None

    def flight(self, t_from: float | None = None, t_to: float | None = None):
        """This vehicle's flight so far from its .tlog (ground truth), as :meth:`Sitl.flight`."""
        from trisitl.flight_checks import read_tlog

        self.sitl.wait_log_flushed(self.log_path)
        return read_tlog(self.log_path, system_id=self.system_id, t_from=t_from, t_to=t_to)


class Sitl:
    """A plant + autopilot pair started for a test (what the ``sitl`` fixture yields), or with ``count=N``
    a fleet of N pairs on consecutive instances (``trisitl run --count N``).

    Attributes: ``instance``, ``system_id``, ``gcs_url`` (pymavlink connection string of the ground-station
    port, ``udpin:127.0.0.1:14550+N``; of a fleet: the port where every vehicle's GCS link meets),
    ``mavsdk_url`` (``udpin://0.0.0.0:14540+N``), ``log_path`` (the flight's .tlog), ``log_dir``,
    ``state_dir``, ``output_path`` (what ``trisitl run`` printed), ``gcs`` (a :class:`GroundStation` on its
    own link), ``home`` (lat, lon, alt), ``vehicles`` (a :class:`FleetVehicle` each; one for a single pair).
    See docs/mission-testing.md.
    """

    def __init__(
        self,
        workdir,
        speed="max",
        preset: str = "default",
        airframe=None,
        home=None,
        params: dict | None = None,
        sensor_noise=None,
        seed: int | None = None,
        instance: int | None = None,
        startup_timeout: float = DEFAULT_STARTUP_TIMEOUT,
        instance_range: tuple[int, int] = (20, 199),
        retries: int = 4,
        count: int = 1,
        spacing: float | None = None,
        signing_key=None,
    ):
        self.workdir = Path(workdir)
        self.signing_key = None if signing_key is None else Path(signing_key)  # a key file (docs/safety.md)
        self.count = int(count)
        if not 1 <= self.count <= 10:
            raise SitlOptionError(f"count must be 1..10, got {count!r}")
        self.speed = str(speed)
        self.preset = preset
        self.airframe = None if airframe is None else str(airframe)
        self.home_arg = resolve_home(home)
        self.params = dict(params or {})
        self.sensor_noise, self.seed = sensor_noise, seed
        self.extra_args: list[str] = []
        for name, value, plain in (("sensor-noise", sensor_noise, "off"), ("seed", seed, 0)):
            if value is None:  # trisitl run's own default
                continue
            if f"--{name}" not in run_options():
                if value == plain:  # what a trisitl without the option does anyway
                    continue
                raise SitlOptionError(
                    f"{name.replace('-', '_')}={value!r}: this trisitl cannot do that "
                    f"(`trisitl run --help` lists no --{name}); leave it unset"
                )
            self.extra_args.append(f"--{name}={value}")
        self.fixed_instance = instance
        self.startup_timeout = startup_timeout
        self.instance_range = instance_range
        self.retries = retries
        self.instance: int | None = None
        self.pair: SitlPair | None = None
        self.gcs: GroundStation | None = None
        self.lease: InstanceLease | BlockLease | None = None
        self.vehicles: list[FleetVehicle] = []
        if spacing is not None:
            self.extra_args.append(f"--spacing={float(spacing)!r}")
        self.output = ""
        self.attempts: list[str] = []  # why earlier start attempts were given up

    # ------------------------------------------------------------- naming
    @property
    def ports(self):
        return ports_for(self.instance)

    @property
    def system_id(self) -> int:
        return self.ports.system_id

    @property
    def gcs_url(self) -> str:
        return f"udpin:127.0.0.1:{self.ports.gcs_own}"

    @property
    def mavsdk_url(self) -> str:
        return f"udpin://0.0.0.0:{self.ports.api_remote}"

    @property
    def log_dir(self) -> Path:
        return cast(SitlPair, self.pair).log_dir  # (these: once started)

    @property
    def state_dir(self) -> Path:
        return cast(SitlPair, self.pair).state_dir

    @property
    def output_path(self) -> Path:
        return cast(Path, cast(SitlPair, self.pair).output)

    @property
    def log_path(self) -> Path | None:
        """The flight's .tlog (None before the autopilot has created it)."""
        try:
            return cast(SitlPair, self.pair).tlog
        except FileNotFoundError:
            return None

    @property
    def home(self) -> tuple[float, float, float] | None:
        return self.gcs.home if self.gcs is not None else None

    @property
    def vehicle(self):
        """The ground station's :class:`gcs_scripts.vehicle.Vehicle`."""
        return self.gcs.vehicle

    # ------------------------------------------------------------ running
    def alive(self) -> bool:
        return self.pair is not None and self.pair.proc is not None and self.pair.proc.poll() is None

    def start(self) -> "Sitl":
        """Start on a free instance and wait until the vehicle is healthy; retry on another instance when a
        port was taken in between. Raises SitlStartError."""
        from gcs_scripts.vehicle import GcsError

        deadline = time.monotonic() + self.startup_timeout
        tried: set[int] = set()
        lo, hi = self.instance_range
        for attempt in range(self.retries):
            if self.fixed_instance is None:
                self.lease = (
                    reserve_instance(lo, hi, avoid=tried)
                    if self.count == 1
                    else reserve_instances(self.count, lo, hi, avoid=tried)
                )
                n = self.lease.instance
            else:
                n = self.fixed_instance
            tried.update(range(n, n + self.count))
            self.instance = n
            run_dir = self.workdir / f"instance{n}-{attempt}" if attempt else self.workdir / f"instance{n}"
            self.pair = SitlPair(
                run_dir,
                speed=self.speed,
                preset=self.preset,
                instance=n,
                params=self.params,
                state_dir=run_dir / "state",
                airframe=self.airframe,
                home=self.home_arg,
                extra_args=self.extra_args,
                output=run_dir / "trisitl-run.log",
                count=self.count,
                signing_key=self.signing_key,
            )
            self.pair.log_dir = run_dir / "logs"
            try:
                key = None if self.signing_key is None else read_key_file(self.signing_key)
                self.vehicles = [
                    FleetVehicle(self, m, GroundStation(f"udpout:127.0.0.1:{ports_for(m).gcs_local}", signing_key=key))
                    for m in range(n, n + self.count)
                ]
                self.gcs = self.vehicles[0].gcs
                self.pair.vehicle = self.gcs  # SitlPair.stop() closes it (the others: _stop_pair)
                self.pair.launch()
                try:
                    for v in self.vehicles:
                        v.gcs.connect(max(1.0, deadline - time.monotonic()), alive=self.alive)
                    for v in self.vehicles:
                        v.gcs.wait_healthy(max(1.0, deadline - time.monotonic()), alive=self.alive)
                except GcsError as exc:
                    dead = not self.alive()
                    out = self._stop_pair()
                    if dead and ("cannot bind" in out or "Address already in use" in out):
                        raise _BindFailure(out) from None
                    what = "trisitl run exited" if dead else f"the vehicle never became healthy ({exc})"
                    raise SitlStartError(f"instance {n}: {what}\n{_tail(out)}") from None
                return self
            except _BindFailure as exc:
                self.attempts.append(f"instance {n}: a port was taken: {_tail(str(exc), 3)}")
                self._release()
                if self.fixed_instance is not None or attempt == self.retries - 1 or time.monotonic() > deadline:
                    raise SitlStartError("could not bind the SITL's ports: " + "; ".join(self.attempts)) from None
            except BaseException:
                self._stop_pair()
                self._release()
                raise
        raise SitlStartError("could not start the SITL: " + "; ".join(self.attempts))

    def _stop_pair(self) -> str:
        for v in self.vehicles[1:]:
            v.gcs.close()
        if self.pair is None:
            return ""
        out = self.pair.stop()
        self.output = out
        return out

    def _release(self) -> None:
        if self.lease is not None:
            self.lease.release()
            self.lease = None

    def stop(self) -> str:
        """Stop both processes (always safe to call); returns what ``trisitl run`` printed."""
        try:
            return self._stop_pair()
        finally:
            self._release()

    def __enter__(self) -> "Sitl":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------ flights
    def wait_log_flushed(self, path: Path | None = None, timeout: float = 10.0) -> None:
        """Until what the autopilot logged so far is on disk: its .tlog (``path``, default the first
        vehicle's) has grown by more than its write buffer since now (the simulation keeps logging while
        the vehicle sits on the ground)."""
        path = self.log_path if path is None else path
        if path is None or not self.alive():
            return
        try:
            target = path.stat().st_size + TLOG_BUFFER + 1
        except OSError:
            return
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self.alive():
            try:
                if path.stat().st_size >= target:
                    return
            except OSError:
                return
            cast(GroundStation, self.gcs).pump(0.02)  # (started)

    def flight(self, t_from: float | None = None, t_to: float | None = None):
        """The flight so far as a :class:`trisitl.flight_checks.Flight`, read from the .tlog (ground truth),
        between ``t_from`` and ``t_to`` simulated seconds (default: all)."""
        from trisitl.flight_checks import read_tlog

        self.wait_log_flushed()
        path = self.log_path
        if path is None:
            raise FileNotFoundError(f"no .tlog in {self.log_dir}")
        return read_tlog(path, system_id=self.system_id, t_from=t_from, t_to=t_to)

    def fly_mission(
        self,
        mission,
        timeout: float = 180.0,
        check: bool = True,
        say=None,
        abort_deviation: float | None = DEFAULT_ABORT_DEVIATION,
        abort_tilt_deg: float | None = DEFAULT_ABORT_TILT_DEG,
    ):
        """Upload and fly a mission (file path, ``Mission`` or items) from takeoff to landing; returns the
        :class:`trisitl.flight_checks.Flight` with its planned path. With ``check`` (default) a flight that
        did not complete raises :class:`trisitl.flight_checks.MissionFlightError` (it has ``.flight``).

        The flight is cut short (NAV_LAND sent, the reason in ``flight.result.reason``) when the vehicle is
        farther than ``abort_deviation`` metres from the planned path (LOCAL_POSITION_NED) or tilts beyond
        ``abort_tilt_deg`` for half a simulated second (lost control: this autopilot has no failure
        detector); None turns either off."""
        import warnings

        from trisitl.flight_checks import MissionFlightError, planned_path

        items, plan_home = mission_items(mission)
        gcs = cast(GroundStation, self.gcs)  # (started)
        home = gcs.home
        if plan_home is not None and home is not None:
            from trisitl_foundation.geodesy import geodetic_to_ned

            n, e, _ = geodetic_to_ned(home, plan_home[0], plan_home[1], home[2])
            if math.hypot(n, e) > 50.0:
                warnings.warn(
                    f"the mission's planned home is {math.hypot(n, e):.0f} m from the vehicle's home; "
                    f"start the SITL there: sitl marker home=<the mission file>",
                    stacklevel=2,
                )
        rtl_alt = gcs.param_get("RTL_RETURN_ALT")
        rtl_cone = tuple(gcs.param_get(name) for name in ("RTL_CONE_ANG", "RTL_MIN_DIST", "NAV_ACC_RAD"))
        takeoff_alt = gcs.param_get("MIS_TAKEOFF_ALT")
        gcs.pump(0.05)
        t0 = gcs.sim_time() or 0.0
        lines: list[str] = []

        def record(text: str) -> None:
            lines.append(text)
            if say is not None:
                say(text)

        hp = gcs.vehicle.last.get("HOME_POSITION")
        path = None
        if home and hp:
            path = planned_path(items, home, (hp.x, hp.y, hp.z), rtl_alt, takeoff_alt, rtl_cone=rtl_cone)
        monitor = _FlightMonitor(path, (hp.x, hp.y, hp.z) if hp else (0.0, 0.0, 0.0), abort_deviation, abort_tilt_deg)
        wall0 = time.monotonic()
        res = gcs.fly_mission(items, timeout=timeout, say=record, on_message=monitor)
        wall = time.monotonic() - wall0
        flight = self.flight(t_from=max(0.0, t0 - 0.5))
        flight.with_path(items, rtl_return_alt=rtl_alt, takeoff_alt=takeoff_alt, rtl_cone=rtl_cone)
        flight.wall_s = wall
        flight.result = res
        flight.progress = lines
        if check and not res.ok:
            said = "; ".join(res.texts[-3:])
            raise MissionFlightError(
                f"the mission did not complete: {res.reason}" + (f" (vehicle said: {said})" if said else ""), flight
            )
        return flight


def _tail(text: str, lines: int = 15) -> str:
    return "\n".join(text.strip().splitlines()[-lines:])
