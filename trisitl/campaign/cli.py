"""``trisitl campaign``: run a spec, replay one trial, or write the report (docs/campaigns.md).

trisitl campaign SPEC.toml --out DIR [--workers N] [--scheduler ADDRESS] [--trials N] [--no-progress]
trisitl campaign replay DIR TRIAL [--out DIR2] [--view [--view-port P] [--speed F]]
trisitl campaign report DIR
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

USAGE = __doc__.split("\n\n", 1)[1]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.usage = USAGE
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = "running a spec:\n" + _run_parser().format_help().split("options:", 1)[1]
    p.add_argument("words", nargs=argparse.REMAINDER, help="SPEC.toml and options, or replay / report (see usage)")


def _run_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="trisitl campaign", usage=USAGE)
    p.add_argument("spec", metavar="SPEC.toml")
    p.add_argument(
        "--out", required=True, metavar="DIR", help="results folder (resumed when it holds this spec's trials)"
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="local worker processes (default: one per core; 0 flies in this process)",
    )
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="a Dask scheduler, tcp://HOST:PORT")
    p.add_argument("--trials", type=int, default=None, metavar="N", help="fly only the first N trials")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--report", action="store_true", help="write the report when the trials are done")
    return p


def _replay(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="trisitl campaign replay")
    p.add_argument("dir", metavar="DIR")
    p.add_argument("trial", type=int, metavar="TRIAL")
    p.add_argument("--out", default=None, metavar="DIR2", help="where the trial's log, figures and metrics go")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument(
        "--view",
        action="store_true",
        help="then play the trial in the 3-D view on 127.0.0.1 (docs/view.md) until interrupted",
    )
    p.add_argument(
        "--view-port",
        type=int,
        default=None,
        metavar="PORT",
        help="with --view: its HTTP port (default the first free from 8470)",
    )
    p.add_argument("--speed", type=float, default=1.0, metavar="F", help="with --view: the replay's speed")
    a = p.parse_args(argv)
    if a.out is None and not a.view:
        p.error("give --out DIR2, --view, or both")
    from trisitl.campaign.results import load_results
    from trisitl.campaign.trials import fly_trial

    spec, rows = load_results(Path(a.dir))
    if not 0 <= a.trial < spec.trials:
        print(f"trisitl: error: trial {a.trial} is outside 0..{spec.trials - 1}", file=sys.stderr)
        return 2
    values, log, row = fly_trial(spec, a.trial)
    code = 0 if a.out is None else _write_replay(a, spec, rows, values, log, row)
    if a.view:
        if log is None:
            print(f"trial {a.trial}: nothing to show ({row.get('outcome_detail', row['outcome'])})", file=sys.stderr)
            return 1
        from trisitl.campaign.trials import setup
        from trisitl_foundation.hil import DEFAULT_HOME
        from trisitl_foundation.view_wire import geometry_of
        from trisitl.view.cli import serve_replay
        from trisitl.view.replay import flight_log_events
        from trisitl.view.state import Fleet

        geometry = geometry_of(setup(spec, values).truth)  # the trial's drawn airframe: its truth
        serve_replay(flight_log_events(log, geometry, DEFAULT_HOME), Fleet(geometry), a.view_port, a.speed)
    return code


def _write_replay(a, spec, rows, values, log, row) -> int:
    from trisitl.campaign.results import same_numbers
    from trisitl.campaign.trials import METRIC_COLUMNS, paper_metrics
    from trisitl.paper import write_log_csv

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    result = {"trial": a.trial, "values": values, **row}
    if log is not None:
        result["paper_metrics"] = paper_metrics(log)
        write_log_csv(log, out / f"trial_{a.trial}.csv")
        if not a.no_plots:
            from trisitl.paper_figures import write_flight_figures

            for path in write_flight_figures(log, out, f"{spec.name} trial {a.trial}", f"trial_{a.trial}"):
                print(f"wrote {path}")
    stored = {r["trial"]: r for r in rows}.get(a.trial)
    code = 0
    if stored is not None:
        bad = same_numbers(stored, {**values, **row}, [*values, "outcome", *METRIC_COLUMNS])
        result["matches_table"] = not bad
        if bad:
            print(f"replay differs from {a.dir}'s row in: {', '.join(bad)}", file=sys.stderr)
            code = 1
        else:
            print(f"trial {a.trial}: the same numbers as {a.dir}'s row ({row['outcome']})")
    (out / "metrics.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out / 'metrics.json'}")
    return code


def run(args) -> int:
    from trisitl.campaign.spec import SpecError

    words = args.words
    try:
        if words and words[0] == "replay":
            return _replay(words[1:])
        if words and words[0] == "report":
            if len(words) != 2:
                print(f"usage: {USAGE}", file=sys.stderr)
                return 2
            from trisitl.campaign.report import write_report

            write_report(Path(words[1]))
            return 0
        a = _run_parser().parse_args(words)
        from trisitl.campaign.runner import run_campaign
        from trisitl.campaign.spec import load_spec

        spec = load_spec(a.spec)
        if a.trials is not None and a.trials < 1:
            raise SpecError("--trials must be >= 1")
        run_campaign(spec, Path(a.out), a.workers, a.scheduler, a.trials, progress=not a.no_progress)
        if a.report:
            from trisitl.campaign.report import write_report

            write_report(Path(a.out))
        return 0
    except (SpecError, ValueError, RuntimeError) as exc:
        print(f"trisitl: error: {exc}", file=sys.stderr)
        return 2
