"""The plant's command-line options that ``trisitl run`` hands on: wind and battery (light: no numpy).

``trisitl plant`` (:mod:`sitl_plant.bridge`) and ``trisitl run`` (:mod:`trisitl.launcher`, which only
builds the plant's command line) share these parsers and their command lines again, so a launcher
does not import the plant's physics and sensors to parse its options.
"""

from __future__ import annotations

import argparse
import dataclasses
import math

from trisitl_foundation.airframe import Airframe

from sitl_plant.battery import BatteryConfig
from sitl_plant.wind import Gust, TurbulenceConfig, parse_vector


def _number(text: str, minimum: float, inclusive: bool) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and (v >= minimum if inclusive else v > minimum)):
        raise argparse.ArgumentTypeError(f"must be {'>=' if inclusive else '>'} {minimum:g}, got {text!r}")
    return v


def _positive(text: str) -> float:
    return _number(text, 0.0, inclusive=False)


def _non_negative(text: str) -> float:
    return _number(text, 0.0, inclusive=True)


def _argument_type(parse, name: str):
    """An argparse type from a parser raising ValueError (argparse then names the option)."""

    def convert(text: str):
        try:
            return parse(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    convert.__name__ = name
    return convert


def add_wind_arguments(p: argparse.ArgumentParser, seed_option: str = "--seed") -> None:
    """``--wind``, ``--turbulence``, ``--gust``, ``--wind-seed`` (trisitl plant, run and paper; docs/wind.md)."""
    p.add_argument(
        "--wind",
        type=_argument_type(parse_vector, "wind"),
        default=(0.0, 0.0, 0.0),
        metavar="N,E,D",
        help="mean wind, NED m/s (the direction it blows toward; default none); acts through the "
        "airframe's [aero] drag_coefficient; write --wind=N,... when N < 0",
    )
    p.add_argument(
        "--turbulence",
        type=_argument_type(TurbulenceConfig.parse, "turbulence"),
        default=None,
        metavar="light|moderate|severe|W20",
        help="Dryden turbulence of MIL-F-8785C's low-altitude model: light, moderate, severe "
        "(W20 = 15, 30, 45 kt) or W20, the wind speed at 6 m (20 ft) in m/s (default none)",
    )
    p.add_argument(
        "--gust",
        type=_argument_type(Gust.parse, "gust"),
        action="append",
        default=[],
        metavar="START,DUR,N,E,D",
        help="a '1 - cosine' gust from START s lasting DUR s, peaking at N,E,D m/s at mid-duration; repeatable",
    )
    p.add_argument(
        "--wind-seed", type=int, default=None, metavar="N", help=f"seed of the turbulence (default: {seed_option})"
    )
    p.add_argument(
        "--drag-coefficient",
        type=_non_negative,
        default=None,
        metavar="C_D",
        help="override the airframe's [aero] drag_coefficient, N s^2/m^2 (wind needs one > 0; "
        "docs/airframe.md suggests 0.04 for a 1.5 kg tri-rotor)",
    )


def with_drag(airframe: Airframe, args: argparse.Namespace) -> Airframe:
    """The airframe with ``--drag-coefficient`` applied (unchanged without it)."""
    c = getattr(args, "drag_coefficient", None)
    return airframe if c is None else dataclasses.replace(airframe, drag_coefficient=c)


def wind_settings(args: argparse.Namespace, seed: int = 0) -> tuple:
    """(mean wind, TurbulenceConfig or None, gusts) from :func:`add_wind_arguments`' options."""
    wind_seed = getattr(args, "wind_seed", None)
    turbulence = getattr(args, "turbulence", None)
    if turbulence is not None:
        turbulence = TurbulenceConfig(turbulence.w20, seed if wind_seed is None else wind_seed)
    return tuple(getattr(args, "wind", (0.0, 0.0, 0.0))), turbulence, tuple(getattr(args, "gust", ()))


def wind_argv(args: argparse.Namespace) -> list[str]:
    """The wind options again, as a ``trisitl plant`` command line (floats written exactly)."""
    mean, turbulence, gusts = wind_settings(args)
    argv = []
    if any(mean):
        argv.append("--wind=" + ",".join(repr(c) for c in mean))
    if turbulence is not None:
        argv.append(f"--turbulence={turbulence.w20!r}")
    for g in gusts:
        argv.append("--gust=" + ",".join(repr(c) for c in (g.start_s, g.duration_s, *g.amplitude)))
    if getattr(args, "wind_seed", None) is not None:
        argv += ["--wind-seed", str(args.wind_seed)]
    if getattr(args, "drag_coefficient", None) is not None:
        argv.append(f"--drag-coefficient={args.drag_coefficient!r}")
    return argv


def wind_summary(mean, turbulence, gusts) -> str | None:
    """One line saying which wind moves, or None in still air."""
    parts = []
    if any(mean):
        parts.append("mean wind " + ",".join(f"{c:g}" for c in mean) + " m/s NED")
    if turbulence is not None and turbulence.w20 > 0.0:
        parts.append(f"Dryden turbulence W20 {turbulence.w20:.3g} m/s, seed {turbulence.seed}")
    if gusts:
        parts.append(f"{len(gusts)} gust(s)")
    return ", ".join(parts) or None


def add_battery_arguments(p: argparse.ArgumentParser) -> None:
    """``--battery-*`` and ``--no-battery`` (trisitl plant and run; docs/battery.md)."""
    p.add_argument(
        "--battery-capacity",
        type=_positive,
        default=None,
        metavar="MAH",
        help="the pack's capacity, mAh (default: the airframe's [battery], 3000 for the paper's vehicle)",
    )
    p.add_argument(
        "--battery-cells", type=int, default=None, metavar="N", help="cells in series (default: the airframe's, 4)"
    )
    p.add_argument(
        "--battery-drain",
        type=_non_negative,
        default=1.0,
        metavar="FACTOR",
        help="multiplier of the charge drawn: 20 empties the pack 20 times sooner, 0 never (default 1)",
    )
    p.add_argument(
        "--battery-min-pct",
        type=_non_negative,
        default=0.0,
        metavar="PCT",
        help="draining stops at this charge, %% (PX4 SITL's SIM_BAT_MIN_PCT; default 0)",
    )
    p.add_argument(
        "--no-battery",
        action="store_true",
        help="no battery: the motors always reach rotor_speed_max, no BATTERY_STATUS",
    )


def battery_config(airframe: Airframe, args: argparse.Namespace) -> BatteryConfig | None:
    """The plant's battery from the airframe and :func:`add_battery_arguments`' options (None: none)."""
    spec = airframe.battery
    if spec is None or getattr(args, "no_battery", False):
        return None
    changes = {}
    if getattr(args, "battery_capacity", None) is not None:
        changes["capacity"] = args.battery_capacity * 1e-3
    if getattr(args, "battery_cells", None) is not None:
        if not 1 <= args.battery_cells <= 14:
            raise ValueError(f"battery cells must be 1..14, got {args.battery_cells}")
        changes["cells"] = args.battery_cells
    minimum = getattr(args, "battery_min_pct", 0.0) * 0.01
    if minimum > 1.0:
        raise ValueError(f"battery minimum must be 0..100 %, got {args.battery_min_pct}")
    return BatteryConfig(dataclasses.replace(spec, **changes), getattr(args, "battery_drain", 1.0), minimum)


def battery_argv(args: argparse.Namespace) -> list[str]:
    """The battery options again, as a ``trisitl plant`` command line."""
    if getattr(args, "no_battery", False):
        return ["--no-battery"]
    argv = []
    for option, name, default in (
        ("--battery-capacity", "battery_capacity", None),
        ("--battery-cells", "battery_cells", None),
        ("--battery-drain", "battery_drain", 1.0),
        ("--battery-min-pct", "battery_min_pct", 0.0),
    ):
        value = getattr(args, name, default)
        if value != default:
            argv.append(f"{option}={value!r}")
    return argv
