"""The ``trisitl`` command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from trisitl_foundation.airframe import AirframeError, load_airframe


def _add_airframe(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--airframe",
        metavar="FILE",
        default=None,
        help="airframe description (TOML); default: the paper's vehicle shipped with trisitl",
    )


def _cmd_paper(args) -> int:
    from sitl_plant.options import wind_settings, with_drag
    from sitl_plant.wind import check_wind_acts
    from trisitl.paper import PaperSettings, run_paper

    airframe = with_drag(load_airframe(args.airframe), args)
    mean, turbulence, gusts = wind_settings(args, args.seed)
    try:
        check_wind_acts(airframe.drag_coefficient, airframe.source, mean, turbulence, gusts)
    except ValueError as exc:
        print(f"trisitl paper: error: {exc}", file=sys.stderr)
        return 2
    settings = PaperSettings(
        duration_s=args.duration,
        resolver=args.resolver,
        exact_model=args.allocation_model == "exact",
        estimator=args.estimator,
        sensor_noise=args.sensor_noise,
        seed=args.seed,
        wind=mean,
        turbulence_w20=turbulence.w20 if turbulence is not None else 0.0,
        gusts=gusts,
        wind_seed=args.wind_seed,
    )
    run_paper(airframe, Path(args.out), settings, plots=not args.no_plots)
    return 0


def _cmd_check_gains(args) -> int:
    from autopilot.control.gain_check import Envelope, check_gains

    airframe = load_airframe(args.airframe)
    env = None
    if args.b_max is not None:
        env = Envelope(args.b_max, args.chi_max, args.alpha_0)
    r = check_gains(args.k_x, args.k_v, args.k_i, args.k_R, args.k_Omega, airframe.mass, env)
    print(f"{'PASS' if r.ok else 'FAIL'}: {r.reason}")
    if r.c1 is not None:
        print(f"  W1 min eigenvalue {r.w1_min_eig:.4g}; (c1, c2) = ({r.c1:.4g}, {r.c2:.4g}), margin {r.margin:.4g}")
    if r.time_scale_ratio is not None:
        print(f"  condition (21) ratio {r.time_scale_ratio:.4g} (> 1 meets it)")
    return 0 if r.ok else 1


def _add_run(p) -> None:
    from trisitl import launcher

    launcher.add_arguments(p)
    p.set_defaults(func=launcher.run)


def _add_view(p) -> None:
    from trisitl.view import cli as view

    view.add_arguments(p)
    p.set_defaults(func=view.run)


def _add_plant(p) -> None:
    from sitl_plant import bridge

    bridge.add_arguments(p)
    p.set_defaults(func=bridge.run)


def _add_autopilot(p) -> None:
    from autopilot.mavlink import node as autopilot_node

    autopilot_node.add_arguments(p)
    p.set_defaults(func=autopilot_node.run)


def _add_gcs(p) -> None:
    from gcs_scripts import fly_paper, mission, setpoint

    gcs = p.add_subparsers(dest="gcs_command", required=True)
    q = gcs.add_parser("setpoint", help="arm, take off, fly to X Y Z [YAW] in offboard mode, hold, land")
    setpoint.add_arguments(q)
    q.set_defaults(func=setpoint.run)
    q = gcs.add_parser("mission", help="upload, download, clear, set-current, start or fly a mission (.plan / QGC WPL)")
    mission.add_subcommands(q)
    q = gcs.add_parser("fly-paper", help="fly the paper's trajectory as a mission and score it like `trisitl paper`")
    fly_paper.add_arguments(q)
    q.set_defaults(func=fly_paper.run)


def _add_plot(p) -> None:
    from gcs_scripts import plot

    plot.add_arguments(p)
    p.set_defaults(func=plot.run)


def _add_check(p) -> None:
    from trisitl import check

    check.add_arguments(p)
    p.set_defaults(func=check.run)


def _add_campaign(p) -> None:
    from trisitl.campaign import cli as campaign

    campaign.add_arguments(p)
    p.set_defaults(func=campaign.run)


def _add_bench(p) -> None:
    from trisitl.bench import suite

    suite.add_arguments(p)
    p.set_defaults(func=suite.run)


def _add_paper(p) -> None:
    from sitl_plant import bridge

    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    _add_airframe(p)
    p.add_argument(
        "--resolver",
        choices=("newton", "closed_form"),
        default="newton",
        help="command signal resolver (default: newton, as in the paper)",
    )
    p.add_argument(
        "--allocation-model",
        choices=("exact", "paper"),
        default="exact",
        help="torque model the resolver assumes: exact (as the plant) or the paper's eq (30)",
    )
    p.add_argument("--duration", type=float, default=40.0, metavar="S", help="simulated seconds per case")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument(
        "--estimator",
        choices=("groundtruth", "ekf"),
        default="groundtruth",
        help="fly on the truth (the paper) or on the EKF fed by the plant's sensor models",
    )
    p.add_argument(
        "--sensor-noise", default="off", metavar="off|default|m9n|FILE", help="sensor models for --estimator ekf"
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the sensor noise and, unless --wind-seed, of the turbulence"
    )
    bridge.add_wind_arguments(p)
    p.set_defaults(func=_cmd_paper)


def _add_check_gains(p) -> None:
    from autopilot.control.controller import Gains
    from autopilot.control.gain_check import Envelope

    _add_airframe(p)
    gains = Gains()
    for name in ("k_x", "k_v", "k_i", "k_R", "k_Omega"):
        p.add_argument(f"--{name}", type=float, default=getattr(gains, name), help="default: %(default)s (Table 2)")
    p.add_argument("--b-max", type=float, default=None, help="envelope bound B_max (m/s^2): also check eq (21)")
    p.add_argument(
        "--chi-max",
        type=float,
        default=gains.chi_max,
        help="envelope bound on ||chi|| (m s); default: the controller's integrator saturation, %(default)s",
    )
    p.add_argument(
        "--alpha-0",
        type=float,
        default=Envelope.alpha_0,
        help="envelope's maximum attitude-error eigen-angle (rad); default %(default)s",
    )
    p.set_defaults(func=_cmd_check_gains)


# (name, help, the function that adds its options): a command's modules are imported only when it is the one run
# (or for the whole parser): the plant process does not load the autopilot, matplotlib or the benchmarks
COMMANDS = (
    ("run", "start the plant and the autopilot; fly from QGroundControl, MAVProxy or MAVSDK", _add_run),
    ("view", "the live 3-D view of running vehicles in the browser, or a flight log's replay", _add_view),
    ("plant", "the plant simulator process alone (HIL over UDP 4560+N)", _add_plant),
    ("autopilot", "the flight-controller process alone", _add_autopilot),
    ("gcs", "ground-station scripts for any PX4-style vehicle", _add_gcs),
    ("plot", "paper-style figures from a flight log (.tlog or .ulg)", _add_plot),
    ("check", "fly a .plan / QGC WPL mission in lockstep and check the flight (exit 0/1/2)", _add_check),
    ("campaign", "many seeded headless flights with varied vehicles, wind and gains; replay; report", _add_campaign),
    ("bench", "benchmarks: control step, resolver, plant, lockstep, against RotorPy", _add_bench),
    ("paper", "reproduce the paper's four cases headless: figures and metrics.json", _add_paper),
    ("check-gains", "test controller gains against the paper's stability conditions", _add_check_gains),
)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The whole parser, or (``command``) one with only that command's options (the others listed by name)."""
    parser = argparse.ArgumentParser(prog="trisitl", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    for name, text, add in COMMANDS:
        p = sub.add_parser(name, help=text)
        if command is None or name == command:
            add(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    first = argv[0] if argv else None
    args = build_parser(first if first in {c[0] for c in COMMANDS} else None).parse_args(argv)
    try:
        return args.func(args)
    except AirframeError as exc:
        print(f"trisitl: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
