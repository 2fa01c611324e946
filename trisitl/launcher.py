"""``trisitl run``: start the plant and the autopilot as two processes, or a fleet of such pairs.

Prints where to connect, stops every process on Ctrl-C or SIGTERM, and exits
non-zero with a message when any one dies (stopping the rest). With
``--count N`` vehicle i is instance ``--instance`` + i (PX4's port layout,
system id instance + 1), its home ``i * --spacing`` metres east of
``--home`` or line i of ``--homes FILE``; every vehicle's GCS link also
reaches the shared ground-station port (14550), where one ground station sees
the whole fleet.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import time

from trisitl_foundation import cpu, lifetime
from trisitl_foundation.airframe import AirframeError, load_airframe
from trisitl_foundation.hil import DEFAULT_HOME, GCS_REMOTE_PORT, MAX_INSTANCE, parse_home, ports_for
from trisitl_foundation.presets import preset

from sitl_plant.options import (
    add_battery_arguments,
    add_wind_arguments,
    battery_argv,
    wind_argv,
    wind_settings,
    with_drag,
)
from sitl_plant.wind import check_wind_acts

DEFAULT_SPACING = 5.0  # m between the homes of a fleet (east)


def add_arguments(p) -> None:
    p.add_argument(
        "--speed",
        default="1",
        metavar="F|max",
        help="simulation speed: 1 = real time (default), max = as fast as possible",
    )
    p.add_argument(
        "--instance",
        type=int,
        default=0,
        metavar="N",
        help="vehicle instance: ports + N, system id 1 + N (of the first vehicle with --count)",
    )
    p.add_argument(
        "--count",
        type=int,
        default=1,
        metavar="N",
        help="start N vehicles (instances --instance .. --instance+N-1), each a plant and an autopilot",
    )
    p.add_argument(
        "--spacing",
        type=float,
        default=DEFAULT_SPACING,
        metavar="M",
        help=f"with --count: vehicle i's home is i*M metres east of --home (default {DEFAULT_SPACING:g})",
    )
    p.add_argument(
        "--homes",
        metavar="FILE",
        default=None,
        help="with --count: the homes, one LAT,LON,ALT line per vehicle (# comments allowed)",
    )
    p.add_argument(
        "--pin",
        type=_pin,
        default="auto",
        metavar="auto|on|off|CPU",
        help="run both processes of each vehicle on one core (instance %% cores): auto (default) for "
        "--count > 1, on always (several runs side by side), off never, or a CPU number for every "
        "vehicle of this run; docs/performance.md",
    )
    p.add_argument(
        "--gcs-port",
        type=int,
        default=GCS_REMOTE_PORT,
        metavar="PORT",
        help="the shared ground-station port every vehicle's GCS link reaches (default 14550, as PX4's "
        "SITL; each also sends to its own 14550+N; 0: the own ports only)",
    )
    p.add_argument("--airframe", metavar="FILE", default=None, help="airframe description (TOML)")
    p.add_argument("--preset", default="default", help="default (a real flight) or paper (Table 2); docs/sitl.md")
    p.add_argument("--home", default=None, metavar="LAT,LON,ALT", help="home location (default PX4's Zurich)")
    p.add_argument("--log", metavar="DIR", default="logs", help="flight log folder (default ./logs)")
    p.add_argument("--no-log", action="store_true", help="write no flight log")
    p.add_argument(
        "--tlog",
        action="store_true",
        help="also record each vehicle's links as a .tlog in the --log folder (QGroundControl's telemetry "
        "replay; ground truth for trisitl plot and view): about 15 %% of the lockstep speed",
    )
    p.add_argument(
        "--log-serve",
        choices=("ulg", "tlog"),
        default="ulg",
        help="what LOG_REQUEST_LIST lists: the ULog files (default, as PX4) or the .tlog recordings (as --tlog)",
    )
    p.add_argument(
        "--state-dir",
        metavar="DIR",
        default=None,
        help="parameter storage (default per instance under $XDG_STATE_HOME)",
    )
    p.add_argument(
        "--param", action="append", default=[], metavar="NAME=VALUE", help="parameter for this run; repeatable"
    )
    p.add_argument(
        "--estimator",
        choices=("groundtruth", "ekf"),
        default=None,
        help="the autopilot's state estimator (default: its TRI_ESTIMATOR parameter: the EKF; "
        "the paper preset sets ground truth)",
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S simulated seconds")
    p.add_argument(
        "--sensor-noise",
        default=None,
        metavar="off|default|m9n|FILE",
        help="plant sensor error models: off = ideal, default = data-sheet values with an RTK GPS "
        "(the default preset's), m9n = the same with a standard GPS, or a TOML file; the paper preset "
        "has ideal sensors; docs/sensors.md",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        metavar="N",
        help="seed of the sensor noise and, unless --wind-seed, of the turbulence (default 0)",
    )
    add_wind_arguments(p)
    add_battery_arguments(p)
    p.add_argument(
        "--signing-key",
        metavar="FILE",
        default=None,
        help="MAVLink 2 signing on the ground-station links with the key in FILE (64 hex digits, or a "
        "passphrase as MAVProxy's 'signing key'); kept in the state dir; docs/safety.md",
    )
    p.add_argument(
        "--view",
        action="store_true",
        help="serve the live 3-D view of the vehicles on 127.0.0.1 (its URL printed with the connect "
        "hints; docs/view.md)",
    )
    p.add_argument(
        "--view-port",
        type=int,
        default=None,
        metavar="PORT",
        help="with --view: its HTTP port (default the first free from 8470)",
    )
    p.add_argument("--quiet", action="store_true", help="only errors")
    lifetime.add_exit_with_argument(p, "every process")


def build_args(argv: list[str]):
    """``trisitl run``'s options parsed from ``argv`` (for harnesses that start the processes themselves)."""
    p = argparse.ArgumentParser(prog="trisitl run")
    add_arguments(p)
    return p.parse_args(argv)


def commands(
    args, instance: int | None = None, home: str | None = None, state_dir: str | None = None
) -> tuple[list[str], list[str]]:
    """The plant's and the autopilot's command lines of one vehicle (default: ``args.instance``, ``--home``)."""
    pre = preset(args.preset)
    instance = args.instance if instance is None else instance
    home = args.home if home is None else home
    state_dir = args.state_dir if state_dir is None else state_dir
    base = [sys.executable, "-m", "trisitl.cli"]
    plant = base + [
        "plant",
        "--instance",
        str(instance),
        "--speed",
        str(args.speed),
        "--rate",
        str(pre["plant"]["rate"]),
    ]
    if pre["plant"]["ideal_actuators"]:
        plant.append("--ideal-actuators")
    auto = base + ["autopilot", "--instance", str(instance), "--preset", args.preset]
    if args.airframe is not None:
        plant += ["--airframe", args.airframe]
        auto += ["--airframe", args.airframe]
    if state_dir is not None:
        auto += ["--state-dir", state_dir]
    if home is not None:
        plant.append(f"--home={home}")  # "=": a southern latitude starts with "-"
    if args.duration is not None:
        plant += ["--duration", str(args.duration)]
    plant += [f"--sensor-noise={sensor_noise(args)}", "--seed", str(getattr(args, "seed", 0))]
    plant += wind_argv(args) + battery_argv(args)
    gcs_port = getattr(args, "gcs_port", GCS_REMOTE_PORT)
    if gcs_port != GCS_REMOTE_PORT:
        auto += ["--gcs-port", str(gcs_port)]
    auto += ["--no-log"] if args.no_log else ["--log", args.log] + (["--tlog"] if getattr(args, "tlog", False) else [])
    if not args.no_log and getattr(args, "count", 1) > 1:  # a fleet: each vehicle's ULog files its own, as PX4's
        auto += ["--ulog-dir", os.path.join(args.log, f"instance{instance}")]  # rootfs/N/log
    if getattr(args, "log_serve", "ulg") != "ulg":
        auto += ["--log-serve", args.log_serve]
    if args.estimator is not None:
        auto += ["--estimator", args.estimator]
    for item in args.param:
        auto += ["--param", item]
    if getattr(args, "signing_key", None):
        auto += ["--signing-key", os.path.abspath(args.signing_key)]
    if args.quiet:
        plant.append("--quiet")
        auto.append("--quiet")
    pin = getattr(args, "pin", "off")
    if isinstance(pin, int) or pin == "on" or (pin == "auto" and getattr(args, "count", 1) > 1):
        core = str(pin if isinstance(pin, int) else cpu.cpu_for(instance))
        plant += ["--cpu", core]
        auto += ["--cpu", core]
    me = ["--exit-with", str(os.getpid())]  # whoever starts these: killed, it leaves no process behind
    return plant + me, auto + me


def _pin(text: str):
    if text in ("auto", "on", "off"):
        return text
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"auto, on, off or a CPU number, got {text!r}") from None
    if n not in cpu.available():
        raise argparse.ArgumentTypeError(f"CPU {n} is not one of this machine's {cpu.available()}")
    return n


def check_wind(args) -> None:
    """ValueError when wind is asked of an airframe without drag (the plant would refuse it once started)."""
    mean, turbulence, gusts = wind_settings(args)
    if any(mean) or turbulence is not None or gusts:
        af = with_drag(load_airframe(args.airframe), args)
        check_wind_acts(af.drag_coefficient, af.source, mean, turbulence, gusts)


def fleet_homes(args) -> list[str | None]:
    """The home of each vehicle (None: the plant's default) as ``LAT,LON,ALT`` text; ValueError when bad."""
    count = getattr(args, "count", 1)
    if count < 1:
        raise ValueError(f"--count must be >= 1, got {count}")
    if args.instance < 0 or args.instance + count - 1 > MAX_INSTANCE:
        raise ValueError(f"instances {args.instance}..{args.instance + count - 1} are not all within 0..{MAX_INSTANCE}")
    homes_file = getattr(args, "homes", None)
    if homes_file is not None:
        try:
            lines = [ln.split("#", 1)[0].strip() for ln in open(homes_file, encoding="utf-8")]
        except OSError as exc:
            raise ValueError(f"--homes {homes_file}: {exc.strerror}") from None
        lines = [ln for ln in lines if ln]
        if len(lines) < count:
            raise ValueError(f"--homes {homes_file}: {len(lines)} homes for {count} vehicles")
        for ln in lines[:count]:
            parse_home(ln)
        return lines[:count]  # type: ignore[return-value]  # (a list[str] is one of str | None; list is invariant)
    if count == 1:
        return [args.home]
    spacing = getattr(args, "spacing", DEFAULT_SPACING)
    if not math.isfinite(spacing) or spacing < 0.0:
        raise ValueError(f"--spacing must be >= 0 m, got {spacing}")
    from trisitl_foundation.geodesy import ned_to_geodetic

    origin = parse_home(args.home) if args.home is not None else DEFAULT_HOME
    return [
        "{:.7f},{:.7f},{:.2f}".format(*ned_to_geodetic(origin, 0.0, i * spacing, 0.0))
        if i
        else (args.home if args.home is not None else None)
        for i in range(count)
    ]


def sensor_noise(args) -> str:
    """``--sensor-noise`` as given, else the preset's."""
    given = getattr(args, "sensor_noise", None)
    return given if given is not None else preset(args.preset)["plant"]["sensor_noise"]


def connect_help(instance: int, count: int = 1, gcs_port: int = GCS_REMOTE_PORT, homes=None) -> str:
    if count == 1:
        p = ports_for(instance, gcs_port)
        shared = "" if p.gcs_remote in (0, p.gcs_own) else f" (and the shared {p.gcs_remote})"
        return "\n".join(
            [
                f"trisitl: vehicle {p.system_id} (instance {instance}) is up. Connect with:",
                f"  QGroundControl  listens on UDP {p.gcs_own}{shared} by default: just start it",
                f"  MAVProxy        mavproxy.py --master=udpin:127.0.0.1:{p.gcs_own}",
                f"  MAVSDK          connection url udpin://0.0.0.0:{p.api_remote} "
                f"(mavsdk 4: Mavsdk(...).add_any_connection(url);"
                f" mavsdk-grpc: System().connect(system_address=url))",
                f'  pymavlink       mavutil.mavlink_connection("udpin:127.0.0.1:{p.gcs_own}")',
                "  MAVProxy cannot name PX4 modes: 'long DO_SET_MODE 29 4 2' is takeoff, '29 4 3' hold, '29 4 6' land",
                "Ctrl-C stops both processes.",
            ]
        )
    first = ports_for(instance, gcs_port)
    lines = [
        f"trisitl: {count} vehicles are up (instances {instance}..{instance + count - 1}).",
        f"  The whole fleet: UDP {first.gcs_remote}" if first.gcs_remote else "  (no shared ground-station port)",
        f"    QGroundControl  listens on {first.gcs_remote}: every vehicle appears" if first.gcs_remote else "",
        f"    MAVProxy        mavproxy.py --master=udpin:127.0.0.1:{first.gcs_remote}  ('vehicle N' picks system N)"
        if first.gcs_remote
        else "",
        f"    MAVSDK          udpin://0.0.0.0:{first.gcs_remote}: one System per vehicle (system id = instance + 1)"
        if first.gcs_remote
        else "",
        "  Each vehicle:  system id  instance  GCS own port  MAVSDK/API port  simulator  home",
    ]
    for i in range(count):
        p = ports_for(instance + i, gcs_port)
        home = homes[i] if homes and homes[i] is not None else "{:.7f},{:.7f},{:.2f}".format(*DEFAULT_HOME)
        lines.append(
            f"                 {p.system_id:9d}  {p.instance:8d}  {p.gcs_own:12d}  {p.api_remote:15d}  "
            f"{p.plant:9d}  {home}"
        )
    lines.append("  MAVProxy cannot name PX4 modes: 'long DO_SET_MODE 29 4 2' is takeoff, '29 4 3' hold, '29 4 6' land")
    lines.append("Ctrl-C stops every vehicle; any one that dies stops the rest.")
    return "\n".join(ln for ln in lines if ln)


def run(args) -> int:
    count = getattr(args, "count", 1)
    try:
        if args.home is not None:
            parse_home(args.home)
        from sitl_plant.sensors import noise_config  # a bad noise file is refused here, before any process starts

        noise_config(sensor_noise(args))
        check_wind(args)
        homes = fleet_homes(args)
        if getattr(args, "signing_key", None):
            from trisitl_foundation.signing import read_key_file

            read_key_file(args.signing_key)  # a missing or empty key file is refused before any process starts
        gcs_port = getattr(args, "gcs_port", GCS_REMOTE_PORT)
        vehicles = []  # (instance, plant command, autopilot command)
        for i in range(count):
            n = args.instance + i
            ports_for(n, gcs_port)
            state = args.state_dir
            if state is not None and count > 1:
                state = os.path.join(state, f"instance-{n}")  # parameters and missions kept apart
            vehicles.append((n, *commands(args, n, homes[i], state)))
    except (ValueError, AirframeError) as exc:
        print(f"trisitl run: error: {exc}", file=sys.stderr)
        return 2
    fill_kernel_cache()
    stopping = False

    def stop(*_):
        nonlocal stopping
        stopping = True

    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    procs: dict[tuple[int, str], subprocess.Popen] = {}
    done: set[int] = set()  # instances whose plant ended its --duration
    viewer = None
    try:
        for n, plant_cmd, auto_cmd in vehicles:
            procs[(n, "plant")] = subprocess.Popen(plant_cmd)
            procs[(n, "autopilot")] = subprocess.Popen(auto_cmd)
        url = None
        if getattr(args, "view", False):
            viewer, url = start_viewer(args.instance, count, getattr(args, "view_port", None))
        if not args.quiet:
            print(connect_help(args.instance, count, gcs_port, homes), flush=True)
        if url is not None:
            print(view_help(url), flush=True)
        while not stopping:
            if viewer is not None and viewer.poll() is not None:
                print(
                    f"trisitl run: the viewer exited with code {viewer.returncode}; the vehicles fly on",
                    file=sys.stderr,
                    flush=True,
                )
                viewer = None
            if args.exit_with is not None and not lifetime.process_alive(args.exit_with):
                print(f"trisitl run: process {args.exit_with} is gone (--exit-with); stopping", file=sys.stderr)
                return 1
            for (n, name), proc in list(procs.items()):
                if n in done:
                    continue
                rc = proc.poll()
                if rc is None:
                    continue
                other = "autopilot" if name == "plant" else "plant"
                if rc == 0 and name == "plant" and args.duration is not None:
                    _stop(procs[(n, other)])
                    done.add(n)
                    if len(done) == count:
                        return 0
                    continue
                who = f"the {name}" if count == 1 else f"the {name} of vehicle {n + 1} (instance {n})"
                rest = f"the {other}" if count == 1 else "every other process"
                print(f"trisitl run: {who} exited with code {rc}; stopping {rest}", file=sys.stderr)
                return rc or 1
            time.sleep(0.1)
        return 0
    finally:
        if viewer is not None:
            procs[(-1, "viewer")] = viewer
        for proc in procs.values():  # all at once, then wait for each
            if proc.poll() is None:
                proc.terminate()
        for proc in procs.values():
            _stop(proc)
        for s, h in old.items():
            signal.signal(s, h)


def fill_kernel_cache() -> None:
    """A kernel cache that is not complete (a fresh installation, edited kernel sources) filled here,
    once, before any process starts: else each process compiles the kernels it calls at its first
    call, the autopilot at its first armed step (docs/performance.md, "Compiled kernels")."""
    from trisitl_foundation import compiled

    if not compiled.COMPILED or compiled.cache_is_warm():
        return
    from trisitl.batch import warm_up

    seconds = warm_up()  # says on stderr that it compiles, at the first kernel not in the cache
    print(f"trisitl run: the numeric kernels are in {compiled.CACHE_DIR} ({seconds:.1f} s)", file=sys.stderr)


VIEWER_START_S = 20.0  # wall seconds the viewer has to say its URL


def start_viewer(instance: int, count: int, port: int | None = None) -> tuple[subprocess.Popen, str | None]:
    """``trisitl view`` on the vehicles of this run, and the URL it serves (None if it said none in time)."""
    import select

    cmd = [
        sys.executable,
        "-m",
        "trisitl.cli",
        "view",
        "--instance",
        str(instance),
        "--count",
        str(count),
        "--exit-with",
        str(os.getpid()),
    ]
    if port is not None:
        cmd += ["--port", str(port)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None  # stdout=PIPE
    end = time.monotonic() + VIEWER_START_S
    while time.monotonic() < end and proc.poll() is None:
        ready, _, _ = select.select([proc.stdout], [], [], max(0.0, end - time.monotonic()))
        if not ready:
            break
        line = proc.stdout.readline()
        if not line:
            break
        if line.startswith("view: http"):
            return proc, line.split()[1]
        print(line.rstrip(), flush=True)
    print("trisitl run: the viewer did not start; the vehicles fly without it", file=sys.stderr, flush=True)
    return proc, None


def view_help(url: str) -> str:
    port = url.rsplit(":", 1)[1].strip("/")
    return "\n".join(
        [
            f"trisitl: the 3-D view is at {url} (open it in a browser on this machine)",
            f"  from another machine: ssh -L {port}:127.0.0.1:{port} THIS_HOST, then open http://127.0.0.1:{port}/",
        ]
    )


def _stop(proc: subprocess.Popen, timeout: float = 5.0) -> None:
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:  # the others are still stopped; the kernel reaps this one
            print(f"trisitl run: process {proc.pid} still running {timeout:g} s after SIGKILL", file=sys.stderr)
