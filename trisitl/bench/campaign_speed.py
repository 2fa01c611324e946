"""Campaign throughput: trials per minute of the issue's benchmark campaign (the paper's trajectory,
40 s, EKF, default sensor noise, moderate turbulence) flown by the plain serial loop, 1 and 2 local
worker processes, and through a local Dask scheduler address (``dask scheduler`` + ``dask worker``
subprocesses on loopback); the overhead against the serial loop; the workers' peak RSS.

    python3 -m trisitl.bench.campaign_speed --trials 40 --json docs/figures/campaigns/speed.json

Measured, never asserted in a test.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from trisitl.campaign.runner import run_campaign
from trisitl.campaign.spec import parse_spec
from trisitl.campaign.trials import run_trial

SPEC = """
[campaign]
name = "speed"
seed = 11
trials = {trials}
[scenario]
kind = "paper_trajectory"
duration_s = 40.0
[airframe]
mass = {{ uniform = [1.05, 1.2] }}
drag_coefficient = 0.05
[wind]
speed = {{ uniform = [0.0, 4.0] }}
turbulence_w20 = 15.4
[sensors]
estimator = "ekf"
noise = "default"
"""


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _scheduler(workers: int, timeout: float = 60.0):
    """A dask scheduler on 127.0.0.1 and ``workers`` single-threaded workers; returns (address, processes)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path.cwd()), os.environ.get("PYTHONPATH", "")])}
    log = tempfile.TemporaryFile(mode="w+")
    sched = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "distributed.cli.dask_scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--no-dashboard",
        ],
        stderr=log,
        stdout=log,
        env=env,
    )
    deadline = time.monotonic() + timeout
    address = None
    while address is None and time.monotonic() < deadline:
        time.sleep(0.2)
        log.seek(0)
        m = re.search(r"Scheduler at:\s+(tcp://127\.0\.0\.1:\d+)", log.read())
        address = m.group(1) if m else None
    if address is None:
        sched.kill()
        raise RuntimeError("dask scheduler did not start")
    procs = [sched] + [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "distributed.cli.dask_worker",
                address,
                "--nthreads",
                "1",
                "--nworkers",
                "1",
                "--no-dashboard",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
        )
        for _ in range(workers)
    ]
    from distributed import Client

    with Client(address, timeout=timeout) as c:
        c.wait_for_workers(workers, timeout=timeout)
    return address, procs


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=int, default=40)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    spec = parse_spec(SPEC.format(trials=a.trials))
    res = {
        "trials": a.trials,
        "scenario": "paper_trajectory 40 s, EKF, default noise, W20 15.4 m/s",
        "cpus": os.cpu_count(),
    }
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(a.trials):
        run_trial(spec, i)
    serial, serial_cpu = time.perf_counter() - t0, time.process_time() - c0
    res["load_average_1min_at_start"] = os.getloadavg()[0]
    res["serial_loop"] = {
        "wall_s": round(serial, 2),
        "trials_per_minute": round(60 * a.trials / serial, 1),
        "cpu_s_per_trial": round(serial_cpu / a.trials, 3),
    }
    print(f"serial loop: {res['serial_loop']}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name, kw in (("pool_1_worker", {"workers": 1}), ("pool_2_workers", {"workers": 2})):
            t0, c0 = time.perf_counter(), _children_cpu()
            s = run_campaign(spec, Path(tmp) / name, progress=False, say=lambda *x: None, **kw)  # type: ignore[arg-type]  # (kw: workers=N only)
            wall = time.perf_counter() - t0
            res[name] = {
                "wall_s": round(wall, 2),
                "trials_per_minute": round(60 * a.trials / wall, 1),
                "workers_cpu_s_per_trial": round((_children_cpu() - c0) / a.trials, 3),
                "workers_peak_rss_mb": s["workers_peak_rss_mb"],
            }
            print(f"{name}: {res[name]}", flush=True)
        address, procs = _scheduler(2)
        try:
            t0 = time.perf_counter()
            s = run_campaign(spec, Path(tmp) / "dask", scheduler=address, progress=False, say=lambda *x: None)
            wall = time.perf_counter() - t0
            res["dask_scheduler_2_workers"] = {
                "wall_s": round(wall, 2),
                "trials_per_minute": round(60 * a.trials / wall, 1),
                "workers_peak_rss_mb": s["workers_peak_rss_mb"],
            }
            print(f"dask: {res['dask_scheduler_2_workers']}", flush=True)
        finally:
            for pr in reversed(procs):
                pr.terminate()
            for pr in procs:
                try:
                    pr.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    pr.kill()
    res["overhead_1_worker_vs_serial_wall"] = round(res["pool_1_worker"]["wall_s"] / serial - 1.0, 3)
    # CPU per trial (load-independent): the pool's workers against the serial loop
    res["overhead_1_worker_vs_serial_cpu"] = round(
        res["pool_1_worker"]["workers_cpu_s_per_trial"] / res["serial_loop"]["cpu_s_per_trial"] - 1.0, 3
    )
    text = json.dumps(res, indent=2)
    print(text)
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
