"""``trisitl run``: start the plant and the autopilot as two processes.

Prints where to connect, stops both on Ctrl-C or SIGTERM, and exits non-zero
with a message when either dies.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from trisitl.foundation.airframe import AirframeError, load_airframe
from trisitl.foundation.hil import parse_home, ports_for
from trisitl.foundation.presets import preset

from sitl_plant.bridge import add_wind_arguments, wind_argv, wind_settings, with_drag
from sitl_plant.wind import check_wind_acts


def add_arguments(p) -> None:
    p.add_argument("--speed", default="1", metavar="F|max", help="simulation speed: 1 = real time (default), max = as fast as possible")
    p.add_argument("--instance", type=int, default=0, metavar="N", help="vehicle instance: ports + N, system id 1 + N")
    p.add_argument("--airframe", metavar="FILE", default=None, help="airframe description (TOML)")
    p.add_argument("--preset", default="default", help="default (a real flight) or paper (Table 2); docs/sitl.md")
    p.add_argument("--home", default=None, metavar="LAT,LON,ALT", help="home location (default PX4's Zurich)")
    p.add_argument("--log", metavar="DIR", default="logs", help="flight log folder (default ./logs)")
    p.add_argument("--no-log", action="store_true", help="write no flight log")
    p.add_argument("--state-dir", metavar="DIR", default=None, help="parameter storage (default per instance under $XDG_STATE_HOME)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="parameter for this run; repeatable")
    p.add_argument("--estimator", choices=("groundtruth", "ekf"), default=None,
                   help="the autopilot's state estimator (default: its TRI_ESTIMATOR parameter: the EKF; "
                   "the paper preset sets ground truth)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S simulated seconds")
    p.add_argument("--sensor-noise", default=None, metavar="off|default|m9n|FILE",
                   help="plant sensor error models: off = ideal, default = data-sheet values with an RTK GPS "
                   "(the default preset's), m9n = the same with a standard GPS, or a TOML file; the paper preset "
                   "has ideal sensors; docs/sensors.md")
    p.add_argument("--seed", type=int, default=0, metavar="N",
                   help="seed of the sensor noise and, unless --wind-seed, of the turbulence (default 0)")
    add_wind_arguments(p)
    p.add_argument("--quiet", action="store_true", help="only errors")
    p.add_argument("--exit-with", type=int, default=None, metavar="PID",
                   help="stop the pair when process PID is gone (test harnesses pass their own: a killed "
                   "test run leaves no vehicle behind)")


def commands(args) -> tuple[list[str], list[str]]:
    pre = preset(args.preset)
    base = [sys.executable, "-m", "trisitl.cli"]
    plant = base + ["plant", "--instance", str(args.instance), "--speed", str(args.speed),
                    "--rate", str(pre["plant"]["rate"])]
    if pre["plant"]["ideal_actuators"]:
        plant.append("--ideal-actuators")
    auto = base + ["autopilot", "--instance", str(args.instance), "--preset", args.preset]
    for opt in ("airframe", "state_dir"):
        v = getattr(args, opt)
        if v is not None:
            flag = "--" + opt.replace("_", "-")
            if opt == "airframe":
                plant += [flag, v]
            if opt in ("airframe", "state_dir"):
                auto += [flag, v]
    if args.home is not None:
        plant.append(f"--home={args.home}")  # "=": a southern latitude starts with "-"
    if args.duration is not None:
        plant += ["--duration", str(args.duration)]
    plant += [f"--sensor-noise={sensor_noise(args)}", "--seed", str(getattr(args, "seed", 0))]
    plant += wind_argv(args)
    if str(args.speed) == "max":
        auto.append("--busy-poll")
    auto += ["--no-log"] if args.no_log else ["--log", args.log]
    if args.estimator is not None:
        auto += ["--estimator", args.estimator]
    for item in args.param:
        auto += ["--param", item]
    if args.quiet:
        plant.append("--quiet")
        auto.append("--quiet")
    return plant, auto


def sensor_noise(args) -> str:
    """``--sensor-noise`` as given, else the preset's."""
    given = getattr(args, "sensor_noise", None)
    return given if given is not None else preset(args.preset)["plant"]["sensor_noise"]


def check_wind(args) -> None:
    """ValueError when wind is asked of an airframe without drag (the plant would refuse it once started)."""
    mean, turbulence, gusts = wind_settings(args)
    if any(mean) or turbulence is not None or gusts:
        af = with_drag(load_airframe(args.airframe), args)
        check_wind_acts(af.drag_coefficient, af.source, mean, turbulence, gusts)


def connect_help(instance: int) -> str:
    p = ports_for(instance)
    return "\n".join([
        f"trisitl: vehicle {p.system_id} (instance {instance}) is up. Connect with:",
        f"  QGroundControl  listens on UDP {p.gcs_remote} by default: just start it",
        f"  MAVProxy        mavproxy.py --master=udpin:127.0.0.1:{p.gcs_remote}",
        f"  MAVSDK          connection url udpin://0.0.0.0:{p.api_remote} (mavsdk 4: Mavsdk(...).add_any_connection(url);"
        f" mavsdk-grpc: System().connect(system_address=url))",
        f"  pymavlink       mavutil.mavlink_connection(\"udpin:127.0.0.1:{p.gcs_remote}\")",
        "  MAVProxy cannot name PX4 modes: 'long DO_SET_MODE 29 4 2' is takeoff, '29 4 3' hold, '29 4 6' land",
        "Ctrl-C stops both processes.",
    ])


def run(args) -> int:
    try:
        if args.home is not None:
            parse_home(args.home)
        from sitl_plant.sensors import noise_config  # a bad noise file is refused here, before any process starts

        noise_config(sensor_noise(args))
        check_wind(args)
        plant_cmd, auto_cmd = commands(args)
        ports_for(args.instance)
    except (ValueError, AirframeError) as exc:
        print(f"trisitl run: error: {exc}", file=sys.stderr)
        return 2
    stopping = False

    def stop(*_):
        nonlocal stopping
        stopping = True

    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    procs = {}
    try:
        procs["plant"] = subprocess.Popen(plant_cmd)
        procs["autopilot"] = subprocess.Popen(auto_cmd)
        if not args.quiet:
            print(connect_help(args.instance), flush=True)
        while not stopping:
            if args.exit_with is not None and not process_alive(args.exit_with):
                print(f"trisitl run: process {args.exit_with} is gone (--exit-with); stopping", file=sys.stderr)
                return 1
            for name, proc in procs.items():
                rc = proc.poll()
                if rc is not None:
                    other = "autopilot" if name == "plant" else "plant"
                    if rc == 0 and name == "plant" and args.duration is not None:
                        _stop(procs[other])
                        return 0
                    print(f"trisitl run: the {name} exited with code {rc}; stopping the {other}", file=sys.stderr)
                    _stop(procs[other])
                    return rc or 1
            time.sleep(0.1)
        return 0
    finally:
        for proc in procs.values():
            _stop(proc)
        for s, h in old.items():
            signal.signal(s, h)


def process_alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, exited but not yet reaped, counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:  # no such process, or no /proc: ask the kernel
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True


def _stop(proc: subprocess.Popen, timeout: float = 5.0) -> None:
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout)
