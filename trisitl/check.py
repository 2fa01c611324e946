"""``trisitl check MISSION_FILE``: fly a mission in lockstep and check the flight (docs/mission-testing.md).

Starts a plant + autopilot pair (``--speed max`` by default) on a free
instance, waits until the vehicle is healthy, uploads the ``.plan`` or ``QGC
WPL 110`` file, flies it from takeoff to landing (a mission without
NAV_TAKEOFF is preceded by a takeoff, one that does not land is followed by
NAV_LAND), stops the pair, reads the flight's ground truth from the
autopilot's .tlog (:mod:`trisitl.flight_checks`) and checks:

- the mission completed: landed and disarmed within ``--timeout`` wall seconds;
- every item reached, in order (DO_JUMP unrolled);
- the worst distance from the planned path (``--max-path-deviation``, default 2 m);
- landed within ``--land-within`` metres (default 1 m) of the planned landing point;
- no failsafe (STATUSTEXT "Failsafe...", HEARTBEAT CRITICAL/EMERGENCY while armed);
- optionally ``--max-altitude`` (above home) and ``--max-duration`` (simulated, arm to disarm).

Prints a short report; ``--json FILE`` writes the same numbers, ``--junit FILE``
one JUnit test case per expectation, with the flight's ULog file (what the
autopilot logged, for pyulog, Flight Review, PlotJuggler) copied beside it as
``FILE``'s name with ``.ulg`` and named in every failure message. Exit 0 when every expectation holds, 1
when one fails (the report says which), 2 on bad arguments, a malformed
mission file, or a vehicle that never became healthy.

The SITL's home is the mission file's planned home (``plannedHomePosition``,
or the WPL home line) unless ``--home`` says otherwise, so a plan made
anywhere flies where it was drawn.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

DEFAULT_MAX_PATH_DEVIATION = 2.0
DEFAULT_LAND_WITHIN = 1.0
DEFAULT_TIMEOUT = 300.0


class _Usage(Exception):
    """Exit 2."""


def _limit(text: str) -> float | None:
    """A positive number of metres / seconds, or "off"."""
    if text.strip().lower() in ("off", "none"):
        return None
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'off', got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be > 0 (or 'off'), got {text!r}")
    return v


def _abort_arg(text: str):
    return "auto" if text.strip().lower() == "auto" else _limit(text)


def _positive(text: str) -> float:
    v = _limit(text)
    if v is None:
        raise argparse.ArgumentTypeError("must be a number > 0")
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", metavar="MISSION_FILE", help="QGroundControl .plan or QGC WPL 110 mission")
    p.add_argument(
        "--speed",
        default="max",
        metavar="F|max",
        help="simulation speed: max = lockstep as fast as possible (default), or simulated s per wall s",
    )
    p.add_argument("--airframe", metavar="FILE", default=None, help="airframe description (TOML)")
    p.add_argument("--preset", default="default", help="default or paper (docs/sitl.md)")
    p.add_argument(
        "--home",
        metavar="LAT,LON,ALT",
        default=None,
        help="home location (default: the mission file's planned home, else PX4's default)",
    )
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a vehicle parameter for this flight (repeatable), e.g. RTL_RETURN_ALT=10",
    )
    p.add_argument(
        "--max-path-deviation",
        type=_limit,
        default=DEFAULT_MAX_PATH_DEVIATION,
        metavar="M",
        help="largest distance allowed from the planned path, metres "
        f"(default {DEFAULT_MAX_PATH_DEVIATION:g}; 'off' to skip)",
    )
    p.add_argument(
        "--land-within",
        type=_limit,
        default=DEFAULT_LAND_WITHIN,
        metavar="M",
        help=f"largest distance allowed from the planned landing point, metres (default "
        f"{DEFAULT_LAND_WITHIN:g}; 'off' to skip)",
    )
    p.add_argument(
        "--max-altitude",
        type=_limit,
        default=None,
        metavar="M",
        help="highest altitude allowed above home, metres (default: not checked)",
    )
    p.add_argument(
        "--max-duration",
        type=_limit,
        default=None,
        metavar="S",
        help="longest flight allowed, simulated seconds from arming to disarming (default: not checked)",
    )
    p.add_argument(
        "--abort-deviation",
        type=_abort_arg,
        default="auto",
        metavar="M",
        help="end the flight early (NAV_LAND, a failed check) once the vehicle is this far from the "
        "planned path (default: 2 x --max-path-deviation + 5 m, or 50 m; 'off' never)",
    )
    p.add_argument(
        "--timeout",
        type=_positive,
        default=DEFAULT_TIMEOUT,
        metavar="S",
        help=f"wall-clock seconds allowed for the flight (default {DEFAULT_TIMEOUT:g})",
    )
    p.add_argument(
        "--startup-timeout",
        type=_positive,
        default=60.0,
        metavar="S",
        help="wall-clock seconds for the vehicle to become healthy (default 60)",
    )
    p.add_argument("--json", metavar="FILE", default=None, help="write the report's numbers as JSON")
    p.add_argument("--junit", metavar="FILE", default=None, help="write a JUnit XML report (one case per expectation)")
    p.add_argument(
        "--log",
        metavar="DIR",
        default=None,
        help="keep the flight log (.tlog) and the SITL's output under DIR (default: a temporary folder, "
        "kept only when the check does not pass)",
    )
    p.add_argument(
        "--instance",
        type=int,
        default=None,
        metavar="N",
        help="SITL instance (default: a free one, safe with other checks running)",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="print the flight's progress")


# ======================================================================= run
def run(args) -> int:
    wall0 = time.monotonic()
    report: dict[str, Any] = {
        "mission": str(args.mission),
        "status": "error",
        "exit_code": 2,
        "reason": "",
        "started_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "settings": {
            "speed": str(args.speed),
            "preset": args.preset,
            "airframe": args.airframe,
            "params": {},
            "home": None,
            "max_path_deviation_m": args.max_path_deviation,
            "land_within_m": args.land_within,
            "max_altitude_m": args.max_altitude,
            "max_duration_s": args.max_duration,
            "timeout_s": args.timeout,
        },
        "checks": [],
        "instance": None,
        "flight": None,
        "wall_s": None,
        "log": None,
        "ulog": [],
    }
    lines: list[str] = []
    sitl = None
    workdir = None
    keep = args.log is not None
    code = 2
    try:
        mission, params, home = _prepare(args, report)
        n = len(mission.items)
        workdir = Path(args.log) if keep else Path(tempfile.mkdtemp(prefix="trisitl-check-"))
        from trisitl.testing import Sitl, SitlOptionError, SitlStartError

        try:
            sitl = Sitl(
                workdir,
                speed=args.speed,
                preset=args.preset,
                airframe=args.airframe,
                home=home,
                params=params,
                instance=args.instance,
                startup_timeout=args.startup_timeout,
            )
            sitl.start()
        except SitlStartError as exc:
            raise _Usage(f"the vehicle never became healthy: {exc}") from None
        except (SitlOptionError, RuntimeError, OSError) as exc:  # no free instance, cannot write the folder
            raise _Usage(f"could not start the SITL: {exc}") from None
        report["instance"] = sitl.instance
        report["settings"]["home"] = list(sitl.home) if sitl.home else None
        home = sitl.home
        assert home is not None  # a started Sitl has its home
        head = (
            f"trisitl check {args.mission}: {n} items, instance {sitl.instance}, speed {args.speed}, "
            f"home {home[0]:.7f} {home[1]:.7f} {home[2]:.1f} m"
        )
        print(head, flush=True)
        lines.append(head)
        say = (lambda s: print(f"  | {s}", flush=True)) if args.verbose else None
        flight, rows = _fly(sitl, mission, args, say)
        report["log"] = str(flight.log_path) if flight.log_path else None
        report["flight"] = flight.summary()
        report["checks"] = [vars(r) for r in rows]
        failed = [r for r in rows if not r.ok]
        code = 1 if failed else 0
        report["status"] = "fail" if failed else "pass"
        report["reason"] = "; ".join(_row_text(r) for r in failed)
        body = _report_lines(flight, rows, mission, time.monotonic() - wall0)
        lines += body
        for line in body:
            print(line)
        verdict = f"FAIL: {report['reason']}" if failed else "PASS: every expectation holds"
        lines.append(verdict)
        print(verdict, flush=True)
    except _Usage as exc:
        report["status"], report["reason"] = "error", str(exc)
        msg = f"trisitl check: error: {exc}"
        lines.append(msg)
        print(msg, file=sys.stderr, flush=True)
        code = 2
    except KeyboardInterrupt:
        code = 130
        report["status"], report["reason"] = "error", "interrupted"
    finally:
        if sitl is not None:
            sitl.stop()
    if sitl is not None:
        report["ulog"] = _keep_ulogs(sorted(Path(sitl.log_dir).glob("*/*.ulg")), args.junit)
        if code != 0 and report["ulog"]:
            print(f"trisitl check: the flight's ULog: {', '.join(report['ulog'])}", file=sys.stderr, flush=True)
    report["exit_code"] = code
    report["wall_s"] = round(time.monotonic() - wall0, 3)
    if workdir is not None and not keep:
        if code == 0:
            shutil.rmtree(workdir, ignore_errors=True)
            report["log"] = None
        else:
            print(f"trisitl check: flight log and SITL output kept in {workdir}", file=sys.stderr, flush=True)
            if report["log"] is None:
                report["log"] = str(workdir)
    _write_outputs(args, report, lines)
    return code


def _prepare(args, report: dict):
    """Read the file and the options; raises _Usage (exit 2)."""
    from gcs_scripts.mission_files import MissionFileError, read_mission

    if str(args.speed) != "max":
        try:
            if not float(args.speed) > 0:
                raise ValueError
        except ValueError:
            raise _Usage(f"--speed must be 'max' or a number > 0, got {args.speed!r}") from None
    try:
        mission = read_mission(args.mission)
    except MissionFileError as exc:
        raise _Usage(str(exc)) from None
    if not mission.items:
        raise _Usage(f"{args.mission}: the mission has no items")
    params: dict[str, str] = {}
    for item in args.param:
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise _Usage(f"--param must be NAME=VALUE, got {item!r}")
        try:
            float(value)
        except ValueError:
            raise _Usage(f"--param {item!r}: the value is not a number") from None
        params[name.strip().upper()] = value.strip()
    report["settings"]["params"] = params
    if args.airframe is not None:
        from trisitl_foundation.airframe import AirframeError, load_airframe

        try:
            load_airframe(args.airframe)
        except (AirframeError, OSError) as exc:
            raise _Usage(f"--airframe {args.airframe}: {exc}") from None
    home = args.home
    if home is None and mission.home is not None and not all(v == 0 for v in mission.home):
        home = mission.home
    if home is not None:
        from trisitl.testing import SitlOptionError, resolve_home

        try:
            home = resolve_home(home)
            from trisitl_foundation.hil import parse_home

            parse_home(home)  # type: ignore[arg-type]  # (a home given: resolved to one)
        except (SitlOptionError, ValueError) as exc:
            raise _Usage(f"--home: {exc}") from None
    return mission, params, home


def _fly(sitl, mission, args, say):
    """Fly; returns (flight, check rows). A vehicle or link failure mid-flight is a failed check (exit 1)."""
    from gcs_scripts.vehicle import GcsError
    from trisitl.flight_checks import CheckResult, Flight, evaluate

    abort = args.abort_deviation
    if abort == "auto":
        abort = 2.0 * args.max_path_deviation + 5.0 if args.max_path_deviation is not None else 50.0
    try:
        flight = sitl.fly_mission(mission.items, timeout=args.timeout, check=False, say=say, abort_deviation=abort)
    except (GcsError, OSError) as exc:
        alive = sitl.alive()
        out = sitl.stop()
        why = f"{exc}" + ("" if alive else " (the SITL exited: " + " | ".join(out.strip().splitlines()[-3:]) + ")")
        try:
            flight = sitl.flight()
        except (OSError, FileNotFoundError):
            flight = Flight(home=sitl.home or (0.0, 0.0, 0.0))
        return flight, [CheckResult("mission completed", False, why)]
    res = flight.result
    why = res.reason
    said = [t for t in res.texts[-3:] if t not in why]
    if said and not res.ok:
        why += f" (vehicle said: {'; '.join(said)})"
    completed = CheckResult(
        "mission completed", bool(res.ok), "landed and disarmed" if res.ok else why, flight.wall_s, args.timeout
    )
    rows = [completed] + evaluate(
        flight,
        max_path_deviation=args.max_path_deviation,
        land_within=args.land_within,
        max_altitude_m=args.max_altitude,
        max_duration_s=args.max_duration,
    )
    return flight, rows


def _report_lines(flight, rows, mission, wall_total: float) -> list[str]:
    from trisitl import flight_checks as fc

    out = []
    t0 = flight.armed_at
    rel = (lambda t: t - t0) if t0 is not None else (lambda t: t)
    items = mission.items
    reached: dict[int, list[float]] = {}
    for t, seq in fc.reached_sequence(flight):
        reached.setdefault(seq, []).append(t)
    expected = flight.path.expected if flight.path is not None else list(range(len(items)))
    for seq in dict.fromkeys(expected):
        name = items[seq].name if 0 <= seq < len(items) else "?"
        ts = reached.get(seq)
        when = ", ".join(f"{rel(t):6.1f} s" for t in ts) if ts else "NOT REACHED"
        out.append(f"  item {seq:3d} {name:22s} reached at {when}" if ts else f"  item {seq:3d} {name:22s} {when}")
    try:
        dev = fc.path_deviation(flight)
        out.append(f"  path deviation   worst {dev.max_m:.2f} m at {rel(dev.t):.1f} s, nearest leg {dev.segment}")
    except fc.FlightCheckError as exc:
        out.append(f"  path deviation   {exc}")
    try:
        alt, t = fc.max_altitude(flight)  # type: ignore[assignment]  # (a flight with samples: a time)
        out.append(f"  max altitude     {alt:.2f} m above home at {rel(t):.1f} s")
    except fc.FlightCheckError:
        pass
    if flight.track:
        p = fc.landing_point(flight)
        lat, lon, _ = fc.landing_latlon(flight)
        target = flight.path.landing if flight.path is not None else None
        dist = f", {math.hypot(p[0] - target[0], p[1] - target[1]):.2f} m from the planned point" if target else ""
        out.append(f"  landing point    N {p[0]:.2f} E {p[1]:.2f} m ({lat:.7f}, {lon:.7f}){dist}")
    sim = None
    try:
        sim = fc.duration(flight)
    except fc.FlightCheckError:
        pass
    wall = flight.wall_s
    ratio = f" ({sim / wall:.1f}x)" if sim and wall else ""
    air = fc.airborne(flight)
    out.append(
        f"  duration         {f'{sim:.1f} s' if sim is not None else '?'} simulated (arm to disarm), "
        f"{f'{wall:.1f} s' if wall is not None else '?'} wall{ratio}"
        + (f"; airborne {air:.1f} s" if air is not None else "")
        + f"; {wall_total:.1f} s wall in all"
    )
    fs = fc.failsafes(flight)
    out.append("  failsafes        " + ("none" if not fs else "; ".join(f"{rel(t):.1f} s {w}" for t, w in fs)))
    for r in rows:
        out.append(f"  [{'ok' if r.ok else 'FAIL':4s}] {_row_text(r)}")
    return out


def _keep_ulogs(paths: list[Path], junit: str | None) -> list[str]:
    """The flight's ULog files, copied beside the JUnit result (``NAME.ulg``, ``NAME-2.ulg``, ...) when there is
    one: the SITL's folder may be a temporary one, gone after a pass."""
    if not junit or not paths:
        return [str(p) for p in paths]
    out = []
    base = Path(junit)
    for k, src in enumerate(paths):
        dst = base.with_name(base.stem + ("" if k == 0 else f"-{k + 1}") + ".ulg")
        try:
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)
        except OSError as exc:
            print(f"trisitl check: cannot copy {src} to {dst}: {exc}", file=sys.stderr)
            dst = src
        out.append(str(dst))
    return out


def _row_text(r) -> str:
    return r.message if r.message.startswith(r.name + " ") else f"{r.name}: {r.message}"


# ================================================================== outputs
def _write_outputs(args, report: dict, lines: list[str]) -> None:
    for opt, writer in (("json", _write_json), ("junit", _write_junit)):
        path = getattr(args, opt)
        if not path:
            continue
        try:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            writer(Path(path), report, lines)
        except OSError as exc:
            print(f"trisitl check: cannot write {path}: {exc}", file=sys.stderr)


def _write_json(path: Path, report: dict, lines: list[str]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(report, indent=2, default=_json_default) + "\n")
    os.replace(tmp, path)


def _json_default(v):
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, float) and not math.isfinite(v):
        return None
    raise TypeError(type(v).__name__)


def _write_junit(path: Path, report: dict, lines: list[str]) -> None:
    mission = Path(report["mission"]).name
    classname = "trisitl.check." + "".join(c if c.isalnum() else "_" for c in mission)
    checks = report["checks"]
    wall = f"{report['wall_s'] or 0:.3f}"
    errors = 1 if report["status"] == "error" else 0
    failures = sum(1 for c in checks if not c["ok"])
    tests = len(checks) + errors
    suites = ET.Element(
        "testsuites", name="trisitl check", tests=str(tests), failures=str(failures), errors=str(errors), time=wall
    )
    suite = ET.SubElement(
        suites,
        "testsuite",
        name=f"trisitl check {mission}",
        tests=str(tests),
        failures=str(failures),
        errors=str(errors),
        skipped="0",
        time=wall,
        timestamp=report["started_at"],
    )
    props = ET.SubElement(suite, "properties")
    for k in ("mission", "instance", "log", "status"):
        if report.get(k) is not None:
            ET.SubElement(props, "property", name=k, value=str(report[k]))
    ulogs = report.get("ulog") or []
    for u in ulogs:
        ET.SubElement(props, "property", name="ulog", value=u)
    where = f" (flight log: {', '.join(ulogs)})" if ulogs else ""
    if errors:
        case = ET.SubElement(suite, "testcase", classname=classname, name="mission flown", time=wall)
        err = ET.SubElement(case, "error", message=report["reason"][: 500 - len(where)] + where, type="error")
        err.text = report["reason"] + where
    for c in checks:
        measured = c.get("measured")
        t = f"{measured:.3f}" if c["name"] == "mission completed" and isinstance(measured, (int, float)) else "0"
        case = ET.SubElement(suite, "testcase", classname=classname, name=c["name"], time=t)
        if not c["ok"]:
            f = ET.SubElement(
                case, "failure", message=(c["message"][: 500 - len(where)] + where), type="FlightCheckError"
            )
            f.text = c["message"] + where
        else:
            ET.SubElement(case, "system-out").text = c["message"]
    ET.SubElement(suite, "system-out").text = "\n".join(lines)
    tree = ET.ElementTree(suites)
    ET.indent(tree)
    tmp = path.with_name(path.name + ".tmp")
    tree.write(tmp, encoding="utf-8", xml_declaration=True)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="trisitl check", description=__doc__.split("\n\n")[0])
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
