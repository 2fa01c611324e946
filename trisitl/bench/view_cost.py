"""What the 3-D view costs the lockstep: one pair at ``--speed max``, the viewer attached and detached in turn.

    python3 -m trisitl.bench.view_cost [--windows 8] [--seconds 6] [--page] [--instance N]

One ``trisitl run --speed max`` takes off and hovers; then, ``--windows`` times, the lockstep speed factor
(simulated seconds per wall second of the vehicle's clock, sampled as ``trisitl/bench/lockstep_speed.py``
does) is measured for ``--seconds`` of wall time without a viewer, and for as long with ``trisitl view``
attached to the pair (its truth port and its view link; ``--page``: and its page open in headless
Chromium). The viewer's start and stop are outside the windows. Alternating in one run, the machine's
drift falls on both alike; each window with the view is compared with the mean of the windows without it
on either side. The plant sends its truth datagrams in both (it always does: nobody listening is the
usual case), so this is the cost of a viewer and a page, not of the datagrams.

Besides the speed factor (which a busy machine moves by tens of per cent from one window to the next) each
window records the CPU time the plant and the autopilot spent per simulated second (the pair's own work,
what the speed factor is on an idle machine: far steadier under load), and the viewer's share of a core.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

from trisitl.bench.lockstep_speed import _clock, _cpu, _descendants, hover
from gcs_scripts.vehicle import Vehicle
from trisitl.testing import stop_process_group


def _cpu_one(pid: int) -> float:
    """CPU seconds (user + system) one process has used (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _page(url: str, profile: str) -> subprocess.Popen:
    """Headless Chromium showing ``url`` (what an open page costs, in software WebGL)."""
    import shutil

    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        raise SystemExit("--page: no chromium on PATH (apt-get install chromium)")
    return subprocess.Popen(
        [
            exe,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--no-first-run",
            "--window-size=1280,800",
            "--remote-debugging-port=0",
            f"--user-data-dir={profile}",
            url,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )


def _window(v, parser, seconds: float, pair_pids: list[int]) -> tuple[float, float]:
    """(speed factor, CPU milliseconds of the plant and the autopilot per simulated second) over a window."""
    c0 = sum(_cpu(pair_pids).values())
    t0, w0 = _clock(v, parser)
    t1, w1 = t0, w0
    while w1 - w0 < seconds:
        time.sleep(0.5)
        t1, w1 = _clock(v, parser)
    c1 = sum(_cpu(pair_pids).values())
    sim = (t1 - t0) * 1e-3
    return sim / (w1 - w0), 1e3 * (c1 - c0) / sim


def _viewer(instance: int, page: bool, profile: str):
    from trisitl.launcher import start_viewer

    proc, url = start_viewer(instance, 1)  # as trisitl run --view starts it; None: it said no URL in time
    if url is None:
        _stop(proc)
        raise SystemExit("trisitl view did not start")
    browser = _page(url, profile) if page else None
    time.sleep(3.0 if page else 1.0)  # connected, the lists downloaded, the page drawing
    return proc, browser


def _stop(*procs) -> None:
    for p in procs:
        if p is not None:
            stop_process_group(p)


def _pair(instance: int, state_dir: str) -> subprocess.Popen:
    """``trisitl run --speed max`` of ``instance``, ground-truth estimator, no sensor noise, no flight log."""
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "trisitl.cli",
            "run",
            "--speed",
            "max",
            "--instance",
            str(instance),
            "--state-dir",
            state_dir,
            "--quiet",
            "--no-log",
            "--estimator",
            "groundtruth",
            "--sensor-noise=off",
        ]
    )


def measure(windows: int, seconds: float, page: bool, instance: int) -> dict:
    tmp = tempfile.mkdtemp()
    v = Vehicle(f"udpin:127.0.0.1:{14550 + instance}", timeout=30)
    pair = _pair(instance, tmp)
    without, with_view = [], []  # (speed factor, pair CPU ms per simulated s) of each window
    viewer_cpu = []  # the viewer's CPU share of one core over each window with it
    try:
        v.connect()
        parser = hover(v)
        pids = _descendants(pair.pid)  # the plant and the autopilot
        without.append(_window(v, parser, seconds, pids))
        for k in range(windows):
            viewer, browser = _viewer(instance, page, f"{tmp}/chromium{k}")
            try:
                c0, w0 = _cpu_one(viewer.pid), time.monotonic()
                with_view.append(_window(v, parser, seconds, pids))
                viewer_cpu.append((_cpu_one(viewer.pid) - c0) / (time.monotonic() - w0))
            finally:
                _stop(browser, viewer)
            time.sleep(1.0)
            without.append(_window(v, parser, seconds, pids))
            print(
                json.dumps(
                    {
                        "window": k,
                        "without": without[-2],
                        "with": with_view[-1],
                        "without_after": without[-1],
                        "viewer_core_share": round(viewer_cpu[-1], 4),
                    }
                ),
                flush=True,
            )
    finally:
        v.close()
        _stop(pair)

    def ratios(i):
        return [w[i] / ((a[i] + b[i]) / 2.0) for w, a, b in zip(with_view, without, without[1:])]

    return {
        "windows": windows,
        "seconds": seconds,
        "page": page,
        "speed_without": [round(x[0], 3) for x in without],
        "speed_with": [round(x[0], 3) for x in with_view],
        "speed_ratios": [round(r, 4) for r in ratios(0)],
        "median_speed_ratio": round(statistics.median(ratios(0)), 4),
        "cpu_ms_per_sim_s_without": [round(x[1], 1) for x in without],
        "cpu_ms_per_sim_s_with": [round(x[1], 1) for x in with_view],
        "cpu_ratios": [round(r, 4) for r in ratios(1)],
        "median_cpu_ratio": round(statistics.median(ratios(1)), 4),
        "viewer_core_share_median": round(statistics.median(viewer_cpu), 4),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--windows", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=6.0, help="wall seconds of each window")
    ap.add_argument("--page", action="store_true", help="the page open in headless chromium while attached")
    ap.add_argument("--instance", type=int, default=120)
    a = ap.parse_args()
    print(json.dumps(measure(a.windows, a.seconds, a.page, a.instance)))


if __name__ == "__main__":
    main()
