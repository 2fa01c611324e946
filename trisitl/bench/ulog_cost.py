"""What the ULog flight log costs the headless vehicle: lockstep speed with and without it, one run.

    python3 -m trisitl.bench.ulog_cost [--blocks 20] [--block-seconds 2] [--profile 1]

One ``SimulatedVehicle`` (the whole flight stack on the plant, in process, EKF
and the data-sheet sensors) arms, takes off and holds; then it flies
``--blocks`` blocks of ``--block-seconds`` simulated seconds, alternately with
the node's :class:`autopilot.mavlink.ulogger.FlightLogger` stepped after every
sample (and flushed once a second of wall time, as the node's housekeeping
does) and without. Alternating blocks of one process share the machine's load alike,
which separate runs do not. Prints the median speed factor (simulated seconds
per wall second) and CPU time per simulated second of each, and their ratios.
The flight stack here does less than the autopilot's node (no MAVLink, no
telemetry), so the logger's share of its work is an upper bound of its share
in the SITL pair.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

EPOCH_US = 1_766_000_000_000_000


def measure(blocks: int = 20, block_seconds: float = 2.0, profile: int = 1) -> dict:
    from autopilot.mavlink.node import HOUSEKEEPING_PERIOD
    from autopilot.mavlink.ulogger import FlightLogger
    from trisitl_foundation.airframe import load_airframe
    from trisitl.headless import SimulatedVehicle

    af = load_airframe(None)
    v = SimulatedVehicle(af, estimator="ekf", sensor_noise="default", param_overrides={"SDLOG_PROFILE": profile})
    root = Path(tempfile.mkdtemp(prefix="ulog-cost-"))
    log = FlightLogger(root, v.stack, v.params, 1, af.name, EPOCH_US)
    steps, flush_at = [0], [time.perf_counter() + HOUSEKEEPING_PERIOD]

    def logged(sv) -> None:
        log.step(sv.time)
        steps[0] += 1
        if steps[0] % 25 == 0:  # the node's housekeeping: once a second of wall time
            now = time.perf_counter()
            if now >= flush_at[0]:
                flush_at[0] = now + HOUSEKEEPING_PERIOD
                log.flush()

    v.run(0.5, logged)
    c = v.commander
    assert c.arm().ok and c.nav_commands.takeoff().ok
    v.run(10.0, logged)
    assert c.mode.name == "HOLD" and log.active, (c.mode, log.stopped)
    runs: dict[str, list[tuple[float, float]]] = {"off": [], "ulog": []}
    for k in range(blocks):
        name = "ulog" if k % 2 else "off"
        w0, c0 = time.perf_counter(), time.process_time()
        v.run(block_seconds, logged if name == "ulog" else None)
        w, cpu = time.perf_counter() - w0, time.process_time() - c0
        runs[name].append((block_seconds / w, cpu / block_seconds))
    log.close()
    size = log.path.stat().st_size if log.path is not None else 0
    med = {k: (statistics.median(f for f, _ in r), statistics.median(c for _, c in r)) for k, r in runs.items()}
    return {
        "blocks": blocks,
        "block_seconds": block_seconds,
        "profile": profile,
        "speed_factor": {k: round(m[0], 2) for k, m in med.items()},
        "cpu_s_per_sim_s": {k: round(m[1], 4) for k, m in med.items()},
        "speed_ulog_over_off": round(med["ulog"][0] / med["off"][0], 4),
        "cpu_ulog_over_off": round(med["ulog"][1] / med["off"][1], 4),
        "factors": {k: [round(f, 2) for f, _ in r] for k, r in runs.items()},
        "log_bytes": size,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=20)
    ap.add_argument("--block-seconds", type=float, default=2.0)
    ap.add_argument("--profile", type=int, default=1, help="SDLOG_PROFILE (default 1, PX4's default set)")
    a = ap.parse_args()
    print(json.dumps(measure(a.blocks, a.block_seconds, a.profile), indent=1))


if __name__ == "__main__":
    main()
