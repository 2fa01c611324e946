"""How soon a SITL pair talks: seconds from ``trisitl run`` to its first HEARTBEAT and first ATTITUDE.

    python3 -m trisitl.bench.startup_cost [--runs 7] [--instance 61] [CHECKOUT ...]

Starts ``trisitl run --speed max --instance N`` (the launcher, then its plant and autopilot) from
each checkout in turn (default: this one), ``--runs`` times each, interleaved, and listens on the
vehicle's own ground-station port (14550 + N) for its first HEARTBEAT and its first ATTITUDE (the
first after the autopilot hears the plant). Each run starts in a fresh temporary folder (its flight
log goes there) and is stopped once the ATTITUDE came. Prints each run and, per checkout, the
medians; with several checkouts also the median of each run's difference from the first checkout's
run before it (interleaved runs share the machine's load alike, separate ones do not). Warm caches
are what is measured: run each checkout once before (``trisitl run`` fills an incomplete kernel
cache first, docs/performance.md, "Compiled kernels").
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TIMEOUT_S = 60.0  # wall seconds a run has for its first ATTITUDE


def once(checkout: Path, instance: int) -> tuple[float | None, float | None]:
    """(first HEARTBEAT, first ATTITUDE) in seconds after the launcher's start; None if not heard in time."""
    from pymavlink import mavutil

    env = dict(os.environ, PYTHONPATH=str(checkout))
    link = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14550 + instance}", source_system=250)
    heartbeat = attitude = None
    with tempfile.TemporaryDirectory(prefix="trisitl-startup-") as cwd:
        t0 = time.monotonic()
        proc = subprocess.Popen(
            [sys.executable, "-m", "trisitl.cli", "run", "--speed", "max", "--instance", str(instance)],
            cwd=cwd,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        try:
            while time.monotonic() - t0 < TIMEOUT_S and attitude is None:
                msg = link.recv_match(blocking=True, timeout=0.5)
                if msg is None:
                    continue
                kind = msg.get_type()
                if kind == "HEARTBEAT" and heartbeat is None:
                    heartbeat = time.monotonic() - t0
                elif kind == "ATTITUDE":
                    attitude = time.monotonic() - t0
        finally:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait()
            link.close()
    return heartbeat, attitude


def measure(checkouts: list[Path], runs: int = 7, instance: int = 61) -> dict:
    """``runs`` starts of each checkout, interleaved: the medians per checkout, and the differences from the first."""
    results: dict[str, list[tuple[float | None, float | None]]] = {str(c): [] for c in checkouts}
    for _ in range(runs):
        for c in checkouts:
            r = once(c, instance)
            results[str(c)].append(r)
            hb, att = ("-" if x is None else f"{x:.2f} s" for x in r)
            print(f"{c}: heartbeat {hb}  attitude {att}", flush=True)
            time.sleep(1.0)
    out: dict = {"runs": runs, "instance": instance, "checkouts": {}}
    first = results[str(checkouts[0])]
    for name_c, rows in results.items():
        summary: dict = {}
        for i, name in enumerate(("heartbeat", "attitude")):
            values = [x for x in (r[i] for r in rows) if x is not None]
            summary[f"{name}_s"] = statistics.median(values) if values else None
            diffs = [x - y for x, y in ((r[i], f[i]) for r, f in zip(rows, first)) if x is not None and y is not None]
            summary[f"{name}_minus_first_s"] = statistics.median(diffs) if diffs else None
        out["checkouts"][name_c] = summary
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python3 -m trisitl.bench.startup_cost", description=__doc__.split("\n")[0])
    p.add_argument("checkouts", nargs="*", type=Path, help="checkouts to start trisitl run from (default: this one)")
    p.add_argument("--runs", type=int, default=7, help="runs of each checkout, interleaved (default 7)")
    p.add_argument("--instance", type=int, default=61, help="vehicle instance: its ports (default 61)")
    args = p.parse_args(argv)
    checkouts = [c.resolve() for c in args.checkouts] or [Path(__file__).resolve().parents[2]]
    out = measure(checkouts, args.runs, args.instance)
    for c, s in out["checkouts"].items():

        def fmt(x):
            return "-" if x is None else f"{x:.2f}"

        line = f"{c}: median heartbeat {fmt(s['heartbeat_s'])} s, attitude {fmt(s['attitude_s'])} s"
        if len(checkouts) > 1 and c != str(checkouts[0]):
            line += (
                f"; minus the first checkout's (median of the runs' differences): heartbeat "
                f"{fmt(s['heartbeat_minus_first_s'])} s, attitude {fmt(s['attitude_minus_first_s'])} s"
            )
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
