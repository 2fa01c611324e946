"""Lockstep speed factor of the SITL pair: simulated seconds per wall second.

    python3 -m trisitl.bench.lockstep_speed [--seconds 20] [--preset default] [--estimator ekf]
        [--sensor-noise default] [--log] [--tlog] [--param NAME=VALUE] [--runs N] [--compare-logging]

Starts ``trisitl run --speed max``, arms, takes off, and while the vehicle
hovers measures how far the vehicle's clock (time_boot_ms) advances per
wall second over at least ``--seconds`` simulated seconds.

The ground station is a third process on a two-core machine that both SITL
processes keep busy, so while timing it does as little as it can: every
0.5 s of wall time it empties its socket with raw ``recv`` calls, without
decoding, and times the next message that carries the vehicle's
``time_boot_ms`` (decoding the whole backlog through ``mavutil``, 800
messages every 0.5 s at 20x, took 5-8 % of a core away from the pair it
measures). Not the newest time in the backlog: the socket's buffer overflows
between samples and keeps the oldest datagrams, so that time lags the
vehicle by most of the sleep (reading it under-reports the factor by about
a quarter). Every message the
autopilot streams is still sent to it.

``--compare-logging`` measures the flight logs' cost in one run: each round
flies three pairs one after the other (no log, ``--no-log``; the ULog flight
log as ``trisitl run`` writes it by default, ``SDLOG_MODE`` 0, logging from the
arming on; the ULog and the ``--tlog`` recording), each setting first, second
and third in turn, and prints the median of each and the median of the ratios
within a round, so that the load of the machine falls on all three alike. Each measurement also gives the CPU
time the autopilot process and the pair spent per simulated second
(``/proc``: user + system), which other processes on the machine change far
less than they change the wall-clock factor.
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

from gcs_scripts.vehicle import Vehicle
from trisitl_foundation.mavlink_io import mavlink


def _clock(v, parser) -> tuple[int, float]:
    """(vehicle time in ms, wall time) of the first message to arrive after the socket is emptied.

    Emptied without decoding: after a sleep the socket's buffer has overflowed, and what is left in
    it is what arrived before it filled (the newest datagrams were the ones dropped), so the newest
    time in the backlog lags the vehicle by most of the sleep. The next datagram is current: the
    vehicle streams one every few milliseconds of wall time."""
    sock = v.master.port
    sock.setblocking(False)
    try:
        while True:
            try:
                sock.recv(65535)
            except BlockingIOError:
                break
    finally:
        sock.setblocking(True)
    sock.settimeout(10.0)
    try:
        while True:
            data = sock.recv(65535)  # socket.timeout if the vehicle stopped streaming
            wall = time.perf_counter()
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception:
                continue
            for m in msgs:
                t = getattr(m, "time_boot_ms", None)
                if t is not None and m.get_srcSystem() == v.target_system:
                    return t, wall
    finally:
        sock.settimeout(None)


def hover(v) -> object:
    """Arm, take off and hold (``v`` connected); the MAVLink parser :func:`_clock` reads the clock with."""
    v.wait_healthy()
    v.arm()
    v.takeoff()
    v.wait_mode("HOLD", timeout=60)
    parser = mavlink.MAVLink(None, 0, 0)
    parser.robust_parsing = True
    return parser


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            with open(f"/proc/{p}/task/{p}/children") as fh:
                kids = [int(k) for k in fh.read().split()]
        except OSError:
            kids = []
        out += kids
        todo += kids
    return out


def _cpu(pids: list[int]) -> dict[str, float]:
    """CPU seconds (user + system) of each process, by its role ("autopilot", "plant")."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {"autopilot": 0.0, "plant": 0.0}
    for p in pids:
        try:
            with open(f"/proc/{p}/cmdline", "rb") as fh:
                cmd = fh.read().split(b"\0")
            with open(f"/proc/{p}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        role = "autopilot" if b"autopilot" in cmd else "plant" if b"plant" in cmd else None
        if role is not None:
            out[role] += (int(fields[11]) + int(fields[12])) / tick
    return out


def measure(
    seconds: float = 20.0,
    preset: str = "default",
    instance: int = 120,
    log: bool = False,
    tlog: bool = False,
    estimator: str = "groundtruth",
    sensor_noise: str = "off",
    params: dict | None = None,
) -> dict:
    """Both always given on the command line: what is measured does not follow ``trisitl run``'s defaults
    (the EKF and the data-sheet sensors since the EKF became the default)."""
    tmp = tempfile.mkdtemp()
    cmd = [
        sys.executable,
        "-m",
        "trisitl.cli",
        "run",
        "--speed",
        "max",
        "--instance",
        str(instance),
        "--preset",
        preset,
        "--state-dir",
        tmp,
        "--quiet",
    ] + ((["--log", tmp] + (["--tlog"] if tlog else [])) if log else ["--no-log"])
    cmd += ["--estimator", estimator, f"--sensor-noise={sensor_noise}"]
    for k, val in (params or {}).items():
        cmd += ["--param", f"{k}={val}"]
    v = Vehicle(f"udpin:127.0.0.1:{14550 + instance}", timeout=30)
    proc = subprocess.Popen(cmd)
    try:
        v.connect()
        parser = hover(v)
        # Sample the vehicle's clock, then sleep: a ground station spinning on recv would be a third busy
        # process on two cores and slow the pair it measures. After each sleep, empty the socket and time
        # the next message (_clock).
        pids = _descendants(proc.pid)
        c0 = _cpu(pids)
        t0, w0 = _clock(v, parser)
        t1 = t0
        while (t1 - t0) / 1000.0 < seconds:
            time.sleep(0.5)
            t1, w1 = _clock(v, parser)
        c1 = _cpu(pids)
        wall = w1 - w0
        sim = (t1 - t0) / 1000.0
        cpu = {f"{k}_cpu_s_per_sim_s": (c1[k] - c0[k]) / sim for k in c0}
        return {
            "lockstep_speed_factor": sim / wall,
            "simulated_s": sim,
            "wall_s": wall,
            **cpu,
            "preset": preset,
            "estimator": estimator,
            "sensor_noise": sensor_noise,
            "log": log,
            "params": params or {},
        }
    finally:
        v.close()
        proc.terminate()
        proc.wait(10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--preset", default="default")
    ap.add_argument(
        "--estimator",
        choices=("groundtruth", "ekf"),
        default="groundtruth",
        help="the autopilot's estimator (default groundtruth; the EKF figure uses ekf)",
    )
    ap.add_argument(
        "--sensor-noise",
        default="off",
        metavar="off|default|m9n|FILE",
        help="the plant's sensor models (default off; the EKF figure uses default)",
    )
    ap.add_argument("--log", action="store_true", help="with the flight log on (the ULog, as trisitl run's default)")
    ap.add_argument("--tlog", action="store_true", help="with --log: the .tlog recording too (trisitl run --tlog)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="a parameter; repeatable")
    ap.add_argument("--runs", type=int, default=1, help="repeat the measurement; print each, then median and range")
    ap.add_argument(
        "--compare-logging",
        action="store_true",
        help="each run: no log, the ULog (the default), the ULog and the .tlog; medians and ratios",
    )
    a = ap.parse_args()
    params = dict(item.split("=", 1) for item in a.param)
    if a.compare_logging:
        compare_logging(a, params)
        return
    results = []
    for _ in range(a.runs):
        r = measure(
            a.seconds,
            a.preset,
            log=a.log,
            tlog=a.tlog,
            estimator=a.estimator,
            sensor_noise=a.sensor_noise,
            params=params,
        )
        results.append(r)
        print(json.dumps(r, indent=1), flush=True)
    if a.runs > 1:
        f = sorted(r["lockstep_speed_factor"] for r in results)
        print(
            json.dumps(
                {
                    "runs": a.runs,
                    "median": statistics.median(f),
                    "min": f[0],
                    "max": f[-1],
                    "factors": [round(x, 2) for x in f],
                }
            )
        )


LOGGING = {"off": (False, False), "ulog": (True, False), "ulog+tlog": (True, True)}  # (--log, --tlog)


def compare_logging(a, params: dict) -> None:
    """The three logging settings interleaved, ``a.runs`` rounds: the medians, and the medians of the
    ratios within a round (each round's three pairs met the same load)."""
    factors: dict[str, list[float]] = {k: [] for k in LOGGING}
    cpu: dict[str, list[float]] = {k: [] for k in LOGGING}
    names = list(LOGGING)
    for round_ in range(a.runs):
        for name in names[round_ % 3 :] + names[: round_ % 3]:  # each setting first, second, third in turn
            log, tlog = LOGGING[name]
            r = measure(
                a.seconds,
                a.preset,
                log=log,
                tlog=tlog,
                estimator=a.estimator,
                sensor_noise=a.sensor_noise,
                params={**params, "SDLOG_MODE": 0} if log else params,
            )
            factors[name].append(r["lockstep_speed_factor"])
            cpu[name].append(r["autopilot_cpu_s_per_sim_s"])
            print(
                json.dumps(
                    {
                        "logging": name,
                        "lockstep_speed_factor": round(r["lockstep_speed_factor"], 3),
                        "autopilot_cpu_s_per_sim_s": round(r["autopilot_cpu_s_per_sim_s"], 4),
                        "plant_cpu_s_per_sim_s": round(r["plant_cpu_s_per_sim_s"], 4),
                    }
                ),
                flush=True,
            )
    med = {k: statistics.median(v) for k, v in factors.items()}
    mc = {k: statistics.median(v) for k, v in cpu.items()}

    def paired(x: dict, a: str, b: str) -> float:
        return round(statistics.median(p / q for p, q in zip(x[a], x[b])), 4)

    print(
        json.dumps(
            {
                "runs": a.runs,
                "estimator": a.estimator,
                "sensor_noise": a.sensor_noise,
                "median": {k: round(v, 3) for k, v in med.items()},
                "factors": {k: [round(x, 2) for x in v] for k, v in factors.items()},
                "ulog_over_off": paired(factors, "ulog", "off"),
                "ulog_tlog_over_off": paired(factors, "ulog+tlog", "off"),
                "ulog_tlog_over_ulog": paired(factors, "ulog+tlog", "ulog"),
                "autopilot_cpu_s_per_sim_s": {k: round(v, 4) for k, v in mc.items()},
                "autopilot_cpu_ulog_over_off": paired(cpu, "ulog", "off"),
                "autopilot_cpu_ulog_tlog_over_off": paired(cpu, "ulog+tlog", "off"),
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
