"""Run a campaign's trials: in this process (``workers=0``), on local worker processes
(``concurrent.futures.ProcessPoolExecutor``, the default) or on a Dask cluster
(``scheduler="tcp://HOST:PORT"``). docs/campaigns.md says why the local pool is the
standard library's. A worker flies a chunk of trials at a time (paper scenarios: up to
BATCH_TRIALS, those on the truth in one compiled batch; others: one); results are written as
each chunk finishes; trials already in the folder are skipped.
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

from trisitl.campaign.results import ResultsFolder
from trisitl.campaign.spec import PAPER_SCENARIOS, CampaignSpec
from trisitl.campaign.trials import BATCH_TRIALS, run_trials


def _progress(total: int, initial_failures: int, enabled: bool):
    try:
        from tqdm import tqdm
    except ImportError:  # the campaign extra brings tqdm; without it, no bar
        return None
    bar = tqdm(total=total, unit="trial", disable=not enabled, file=sys.stderr, dynamic_ncols=True, desc="campaign")
    bar.set_postfix(failures=initial_failures)
    return bar


def _chunks(spec, todo, workers: int = 1) -> list[list[int]]:
    """The trials in the chunks a worker flies at once: paper scenarios BATCH_TRIALS at a time (those on
    the truth are flown together, :func:`~trisitl.campaign.trials.run_trials`), each worker one chunk at
    least; every other scenario one trial at a time."""
    size = 1
    if spec.scenario.kind in PAPER_SCENARIOS:
        size = max(1, min(BATCH_TRIALS, math.ceil(len(todo) / max(1, workers))))
    return [todo[i : i + size] for i in range(0, len(todo), size)]


def _serial(spec, todo):
    for chunk in _chunks(spec, todo):
        yield from run_trials(spec, chunk)


def _pool(spec, todo, workers: int):
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=workers) as ex:
        futures = [ex.submit(run_trials, spec, chunk) for chunk in _chunks(spec, todo, workers)]
        try:
            for f in as_completed(futures):
                yield from f.result()
        finally:
            for f in futures:
                f.cancel()


def _dask(spec, todo, address: str, timeout: float = 30.0):
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise RuntimeError("--scheduler needs Dask: pip install 'trisitl[campaign]'") from None
    with Client(address, timeout=timeout) as client:
        spec_f = client.scatter(spec, broadcast=True)  # sent once to each worker, not with every trial
        workers = max(1, len(client.scheduler_info().get("workers", {})))
        futures = [
            client.submit(
                run_trials, spec_f, chunk, pure=False, key=f"trials-{chunk[0]}-{os.getpid()}-{time.time_ns()}"
            )
            for chunk in _chunks(spec, todo, workers)
        ]
        try:
            for f in as_completed(futures):
                yield from f.result()
        finally:
            client.cancel(futures)


def run_campaign(
    spec: CampaignSpec,
    out: Path,
    workers: int | None = None,
    scheduler: str | None = None,
    trials: int | None = None,
    progress: bool = True,
    say=print,
) -> dict:
    """Fly the spec's first ``trials`` trials (all by default) not yet in ``out``; returns the summary."""
    folder = ResultsFolder(out, spec)
    n = spec.trials if trials is None else min(trials, spec.trials)
    done = folder.done
    todo = [i for i in range(n) if i not in done]
    if scheduler:
        runner, source, kind = "dask", _dask(spec, todo, scheduler), f"dask {scheduler}"
    else:
        workers = (os.cpu_count() or 1) if workers is None else workers
        if workers <= 0 or len(todo) <= 1:
            runner, source, kind = "serial", _serial(spec, todo), "in-process"
        else:
            runner, source, kind = "pool", _pool(spec, todo, workers), f"{workers} local worker processes"
    failures = sum(1 for r in folder.rows if r["outcome"] != "completed" and r["trial"] < n)
    if done:
        say(f"resuming: {len(done)} trials already in {out}, {len(todo)} to fly")
    say(f"{spec.name}: {len(todo)} trials of {spec.scenario.kind} on {kind}")
    bar = _progress(len(todo), failures, progress)
    t0 = time.perf_counter()
    flown = 0
    interrupted = False
    try:
        for result in source:
            folder.add(result)
            flown += 1
            if result["row"]["outcome"] != "completed":
                failures += 1
            if bar is not None:
                bar.set_postfix(failures=failures, refresh=False)
                bar.update(1)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if bar is not None:
            bar.close()
        source.close()
    wall = time.perf_counter() - t0
    rows = [r for r in folder.rows if r["trial"] < n]
    outcomes: dict[str, int] = {}
    for r in rows:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    summary = {
        "campaign": spec.name,
        "scenario": spec.scenario.kind,
        "trials_in_spec": spec.trials,
        "trials_run_for": n,
        "trials_done": len(rows),
        "flown_now": flown,
        "outcomes": outcomes,
        "runner": runner,
        "where": kind,
        "wall_s": round(wall, 3),
        "trials_per_minute": round(60.0 * flown / wall, 2) if flown and wall > 0 else None,
        "trial_wall_s_sum": round(sum(r["wall_s"] for r in folder.rows[-flown:]) if flown else 0.0, 3),
        "workers_peak_rss_mb": round(max((r["worker_rss_mb"] for r in rows), default=0.0), 1),
        # flat memory: the workers' peak RSS after their first and after their last trials of this run
        "workers_rss_mb_first_last": [
            round(r["worker_rss_mb"], 1)
            for r in (folder.rows[-flown:][:2] + folder.rows[-flown:][-2:] if flown else [])
        ],
        "interrupted": interrupted,
    }
    folder.finish(summary)
    say(
        f"{len(rows)}/{n} trials in {out}: {outcomes}; {summary['trials_per_minute']} trials/min now, "
        f"workers' peak RSS {summary['workers_peak_rss_mb']} MB"
    )
    if interrupted:
        raise KeyboardInterrupt
    return summary
