"""Fleet speed: total simulated seconds per wall second of N pairs at ``--speed max`` side by side.

    python3 -m trisitl.bench.fleet_speed [--pairs 1 2 4 8] [--window 8] [--estimator ekf]
        [--sensor-noise default] [--ground] [--busy-poll] [--pin auto|on|off]

For each N, starts N plant + autopilot pairs (the command lines of ``trisitl
run``, on leased instances), arms each vehicle and takes it off to a 2.5 m
hover (``--ground``: leaves them on the ground, disarmed), then asks every
plant for its own step count (SIGUSR1: ``plant: progress step ...`` on its
stderr) at the start and at the end of a ``--window`` of wall seconds. Each
pair's factor is its simulated seconds over its wall seconds between the
two answers, counted by the plant itself (steadier than a ground station's
samples); the figure is their sum. No ground station reads anything while
the window runs: nothing else competes for the cores but the pairs (and
whatever else the machine runs: the load average is reported).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STARTUP_S = 180.0  # s of wall time for a vehicle to come up (a loaded machine starts N pairs slowly)
_PROGRESS = re.compile(r"plant: progress step (\d+) sim ([0-9.]+) wall ([0-9.]+) lockstep (\d)")


def _progress(path: Path) -> list[tuple[int, float, float, int]]:
    out = []
    for line in path.read_text(errors="replace").splitlines():
        m = _PROGRESS.search(line)
        if m:
            out.append((int(m.group(1)), float(m.group(2)), float(m.group(3)), int(m.group(4))))
    return out


def _ask(plants, files, count_before: list[int], timeout: float = 10.0) -> list[tuple]:
    """SIGUSR1 to every plant; the progress line each prints."""
    for p in plants:
        p.send_signal(signal.SIGUSR1)
    deadline = time.monotonic() + timeout
    while True:
        got = [_progress(f) for f in files]
        if all(len(g) > n for g, n in zip(got, count_before)):
            return [g[n] for g, n in zip(got, count_before)]
        if time.monotonic() > deadline:
            raise RuntimeError("a plant did not answer SIGUSR1")
        time.sleep(0.02)


def measure(
    pairs: int,
    window: float = 8.0,
    estimator: str = "ekf",
    sensor_noise: str = "default",
    hover: bool = True,
    busy_poll: bool = False,
    preset: str = "default",
    pin: str = "auto",
) -> dict:
    from trisitl import launcher
    from trisitl_foundation.hil import ports_for
    from trisitl.testing import GroundStation, reserve_instances

    tmp = Path(tempfile.mkdtemp(prefix="trisitl-fleet-"))
    args = launcher.build_args(
        [
            "--speed",
            "max",
            "--preset",
            preset,
            "--no-log",
            "--quiet",
            "--estimator",
            estimator,
            f"--sensor-noise={sensor_noise}",
            "--gcs-port",
            "0",
            "--count",
            str(pairs),
            "--pin",
            pin,
        ]
    )
    leases = [reserve_instances(min(pairs - k, 8)) for k in range(0, pairs, 8)]
    instances = [n for lease in leases for n in range(lease.instance, lease.instance + lease.count)]
    procs, plants, files, stations = [], [], [], []
    load_before = os.getloadavg()
    try:
        for n in instances:
            plant_cmd, auto_cmd = launcher.commands(args, n, None, str(tmp / f"state{n}"))
            if busy_poll:
                plant_cmd.append("--busy-poll")
                auto_cmd.append("--busy-poll")
            f = tmp / f"plant{n}.err"
            with f.open("wb") as err:
                p = subprocess.Popen(plant_cmd, stdout=subprocess.DEVNULL, stderr=err)
            plants.append(p)
            files.append(f)
            procs += [p, subprocess.Popen(auto_cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
        for n in instances:
            g = GroundStation(f"udpout:127.0.0.1:{ports_for(n).gcs_local}")
            stations.append(g)
            g.connect(STARTUP_S)
            g.wait_healthy(STARTUP_S)
        if hover:
            for g in stations:
                g.vehicle.arm()
                home = g.home
                g.vehicle.takeoff(home[2] + 2.5 if home is not None else float("nan"))
            for g in stations:
                g.wait_mode("HOLD", timeout=120)
        start = _ask(plants, files, [0] * len(plants))
        time.sleep(window)
        end = _ask(plants, files, [1] * len(plants))
        per_pair = []
        for (_, t0, w0, l0), (_, t1, w1, l1) in zip(start, end):
            if not (l0 and l1):
                raise RuntimeError("a pair was not in lockstep for the whole window")
            per_pair.append((t1 - t0) / (w1 - w0))
        return {
            "pairs": pairs,
            "total": sum(per_pair),
            "per_pair": [round(x, 2) for x in per_pair],
            "window_s": window,
            "estimator": estimator,
            "sensor_noise": sensor_noise,
            "hover": hover,
            "busy_poll": busy_poll,
            "pin": pin,
            "loadavg_before": [round(x, 2) for x in load_before],
        }
    finally:
        for g in stations:
            g.close()
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        for lease in leases:
            lease.release()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, nargs="+", default=[1, 2, 4, 8])
    ap.add_argument("--window", type=float, default=8.0, help="wall seconds timed per measurement")
    ap.add_argument("--estimator", choices=("groundtruth", "ekf"), default="ekf")
    ap.add_argument("--sensor-noise", default="default")
    ap.add_argument("--ground", action="store_true", help="on the ground, disarmed (no takeoff)")
    ap.add_argument("--busy-poll", action="store_true", help="both processes spin only (the behaviour before fleets)")
    ap.add_argument(
        "--pin",
        choices=("auto", "on", "off"),
        default="auto",
        help="as trisitl run --pin: auto (default) pins each pair to one core when there are several",
    )
    a = ap.parse_args(argv)
    for n in a.pairs:
        r = measure(n, a.window, a.estimator, a.sensor_noise, hover=not a.ground, busy_poll=a.busy_poll, pin=a.pin)
        print(json.dumps(r), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
