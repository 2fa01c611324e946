"""trisitl campaign: specs and their refusals, seeded trials that give the same numbers in-process,
through a local worker pool and through a Dask scheduler on loopback, replay, resume, the report."""

import json
import math
from pathlib import Path

import pytest

from trisitl.campaign.results import load_results
from trisitl.campaign.runner import run_campaign
from trisitl.campaign.spec import SpecError, parse_spec, sample
from trisitl.campaign.trials import run_trial
from trisitl.cli import main
from trisitl.paper import PaperSettings, metrics, run_case

BASE = """
[campaign]
seed = 7
trials = 3
[scenario]
kind = "paper_trajectory"
duration_s = 4
"""
VARIED = (
    BASE
    + """
[airframe]
mass = { uniform = [1.05, 1.2] }
Jxx = { normal = [0.0095, 0.0004] }
cg_x = { uniform = [-0.002, 0.002] }
drag_coefficient = 0.05
[gains]
k_x = { choice = [5.0, 5.6] }
[wind]
speed = { uniform = [0.0, 3.0] }
direction_deg = { uniform = [0, 360] }
turbulence_w20 = 5.0
"""
)
BOOKKEEPING = ("wall_s", "worker_rss_mb")


def flight_numbers(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in BOOKKEEPING}


def same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        (isinstance(x, float) and math.isnan(x) and isinstance(y, float) and math.isnan(y)) or x == y
        for x, y in ((a[k], b[k]) for k in a)
    )


@pytest.mark.parametrize(
    "extra, message",
    [
        ("[airframe]\nmas = 1.0\n", "unknown key airframe.mas"),
        ("[airframe]\nmass = { uniform = [1.2, 1.0] }\n", "airframe.mass: uniform needs low < high"),
        ("[airframe]\nmass = { gaussian = [1.0, 0.1] }\n", "airframe.mass: unknown distribution key 'gaussian'"),
        ("[airframe]\nmass = { uniform = [-1.0, 1.0] }\n", "airframe.mass: uniform low -1.0 is out of bounds"),
        ("[airframe]\nmass = { normal = [1.1, 0.3] }\n", "airframe.mass: normal mean - 5 sd"),
        ('[airframe]\nmass = "heavy"\n', "airframe.mass: value must be a finite number"),
        (
            '[sensors]\nestimator = { choice = ["ekf", "kalman"] }\n',
            "sensors.estimator: choice value 'kalman' is not one of",
        ),
        ("[sensors]\nnoise = { uniform = [0, 1] }\n", "sensors.noise: uniform needs a number key"),
        ("[gains]\nc1 = 2.0\n", "gains.c1: c1 and c2 are the Lyapunov function's constants"),
        ("[wind]\nspeed = 3.0\n", "wind.speed set but airframe.drag_coefficient is 0 in the nominal airframe"),
        (
            "[wind]\nturbulence_w20 = { uniform = [0, 5] }\n[airframe]\ndrag_coefficient = { uniform = [0, 0.1] }\n",
            "wind.turbulence_w20 set but airframe.drag_coefficient is allowed to be 0",
        ),
        ("[gains]\nk_x = { grid = { start = 1, stop = 2 } }\n", "gains.k_x: grid table needs exactly start, stop, num"),
        ("[windy]\nspeed = 1\n", "unknown key 'windy'"),
        ("[wind]\nmean = [1.0, 2.0]\n", "wind.mean must be [n, e, d]"),
        ("[wind]\nmean = [1.0, 2.0, 0.0]\n", "wind.mean_n, wind.mean_e set but airframe.drag_coefficient is 0"),
        ("[initial]\nroll_deg = 200\n", "initial.roll_deg: value 200 is out of bounds"),
    ],
)
def test_bad_specs_fail_naming_the_key(extra, message):
    with pytest.raises(SpecError) as exc:
        parse_spec(BASE + extra, "spec.toml")
    assert message in str(exc.value)


def test_scenario_refusals():
    with pytest.raises(SpecError, match="scenario.kind must be one of"):
        parse_spec('[campaign]\ntrials = 1\n[scenario]\nkind = "hover"\n')
    with pytest.raises(SpecError, match="scenario.mission .* missing"):
        parse_spec('[campaign]\ntrials = 1\n[scenario]\nkind = "mission"\n')
    with pytest.raises(SpecError, match="campaign.trials missing"):
        parse_spec('[scenario]\nkind = "paper_hover"\n')
    with pytest.raises(SpecError, match="initial.x: the initial state is for the paper scenarios"):
        parse_spec('[campaign]\ntrials = 1\n[scenario]\nkind = "offboard_step"\n[initial]\nx = 1.0\n')


def test_sampling_is_a_pure_function_of_seed_and_index_and_grids_span_the_product():
    spec = parse_spec(VARIED)
    assert sample(spec, 1) == sample(parse_spec(VARIED), 1)
    assert sample(spec, 0) != sample(spec, 1)
    assert 1.05 <= sample(spec, 2)["airframe.mass"] <= 1.2 and sample(spec, 2)["gains.k_x"] in (5.0, 5.6)
    grid = parse_spec(
        BASE.replace("trials = 3\n", "") + "[gains]\nk_x = { grid = [1.0, 2.0, 3.0] }\n"
        "k_v = { grid = { start = 1, stop = 2, num = 2 } }\n"
    )
    assert grid.trials == 6
    assert [(sample(grid, i)["gains.k_v"], sample(grid, i)["gains.k_x"]) for i in range(6)] == [
        (1.0, 1.0),
        (1.0, 2.0),
        (1.0, 3.0),
        (2.0, 1.0),
        (2.0, 2.0),
        (2.0, 3.0),
    ]
    # adding a varied key leaves the others' draws alone (one stream per key)
    more = parse_spec(VARIED + "[initial]\nx = { uniform = [0, 1] }\n")
    assert {k: v for k, v in sample(more, 1).items() if k != "initial.x"} == sample(spec, 1)


def test_nominal_paper_trajectory_trial_gives_trisitl_papers_metrics_exactly(airframe):
    spec = parse_spec(BASE.replace("duration_s = 4", "duration_s = 8"))
    row = run_trial(spec, 0)["row"]
    m = metrics(run_case(airframe, "trajectory", 1.2, PaperSettings(duration_s=8.0)))
    assert row["outcome"] == "completed"
    assert [row[f"final_position_error_{a}_m"] for a in "ned"] == m["final_position_error_m"]
    for k in (
        "rms_position_error_after_7s_m",
        "tail_angle_final_rad",
        "newton_iterations_max",
        "allocation_residual_max",
        "attitude_error_max_after_2s_rad",
    ):
        assert row[k] == m[k], k


def test_belief_stays_nominal_unless_the_spec_says_so():
    from trisitl.campaign.trials import setup

    spec = parse_spec(BASE + "[airframe]\nmass = 1.3\n")
    s = setup(spec, sample(spec, 0))
    assert s.truth.mass == 1.3 and s.belief.mass == 1.12
    spec = parse_spec(BASE + "[airframe]\nmass = 1.3\n[belief]\nsame_as_truth = true\n")
    assert setup(spec, sample(spec, 0)).belief.mass == 1.3
    spec = parse_spec(BASE + "[airframe]\nmass = 1.3\n[belief]\nmass = 1.2\n")
    assert setup(spec, sample(spec, 0)).belief.mass == 1.2


@pytest.mark.sitl  # worker processes and a Dask scheduler on loopback TCP (tests/README.md)
@pytest.mark.timeout(180)
def test_a_trial_gives_the_same_numbers_in_process_in_a_pool_and_on_dask(tmp_path):
    distributed = pytest.importorskip("distributed")
    spec = parse_spec(VARIED)
    here = [flight_numbers(run_trial(spec, i)["row"]) for i in range(3)]
    pool = run_campaign(spec, tmp_path / "pool", workers=2, progress=False, say=lambda *a: None)
    assert pool["runner"] == "pool" and pool["flown_now"] == 3
    _, rows = load_results(tmp_path / "pool")
    assert all(same(flight_numbers(r), h) for r, h in zip(rows, here))
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None, death_timeout=30
    ) as cluster:
        d = run_campaign(
            spec, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False, say=lambda *a: None
        )
    assert d["runner"] == "dask" and d["flown_now"] == 3
    _, rows = load_results(tmp_path / "dask")
    assert all(same(flight_numbers(r), h) for r, h in zip(rows, here))
    # and the Parquet table holds the same numbers
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / "dask" / "trials.parquet").to_pylist()
    assert all(same(flight_numbers(r), h) for r, h in zip(table, here))


ON_THE_TRUTH = (
    BASE.replace("trials = 3", "trials = 10")
    + """
[airframe]
mass = { choice = [1.05, 1.15, 1.2, 3.8] }
drag_coefficient = 0.05
[gains]
k_x = { uniform = [4.0, 7.0] }
[wind]
speed = { uniform = [0.0, 3.0] }
direction_deg = { uniform = [0, 360] }
[sensors]
estimator = { choice = ["groundtruth", "groundtruth", "groundtruth", "ekf"] }
[initial]
x = { uniform = [-0.5, 0.5] }
"""
)


def test_paper_trials_on_the_truth_fly_in_a_batch_each_to_its_own_row(monkeypatch):
    """run_trials flies the trials on the truth without a wind field in one compiled batch, the EKF's
    and the airframes that cannot lift themselves one by one: every row and track is run_trial's (the
    replay's) to the bit."""
    import numpy as np

    import trisitl.batch
    from trisitl.campaign.trials import run_trials

    spec = parse_spec(ON_THE_TRUTH)
    batched: list[int] = []
    fly_batch = trisitl.batch.fly_batch
    monkeypatch.setattr(
        trisitl.batch, "fly_batch", lambda vehicles, *a: batched.append(len(vehicles)) or fly_batch(vehicles, *a)
    )
    together = run_trials(spec, range(10))
    alone = [run_trial(spec, i) for i in range(10)]
    outcomes = [r["row"]["outcome_detail"] for r in alone]
    estimators = [r["row"]["sensors.estimator"] for r in alone]
    assert batched and sum(batched) == sum(e == "groundtruth" and "lift" not in o for e, o in zip(estimators, outcomes))
    assert "ekf" in estimators and any("lift" in o for o in outcomes)  # (the spec's draws cover every path)
    for a, b in zip(together, alone):
        assert same(flight_numbers(a["row"]), flight_numbers(b["row"])), a["row"]["trial"]
        if b["track"] is None:
            assert a["track"] is None
        else:
            assert all(np.array_equal(a["track"][k], b["track"][k]) for k in b["track"])


def test_resume_skips_done_trials_replay_equals_the_row_and_the_report_writes_its_figures(tmp_path, capsys):
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(
        VARIED.replace(
            "[gains]\nk_x = { choice = [5.0, 5.6] }",
            "[gains]\nk_x = { choice = [5.0, 5.6] }\nk_v = { uniform = [2.5, 3.0] }",
        )
    )
    out = tmp_path / "run"
    assert (
        main(["campaign", str(spec_file), "--out", str(out), "--trials", "2", "--workers", "0", "--no-progress"]) == 0
    )
    first = (out / "trials.csv").read_text()
    assert main(["campaign", str(spec_file), "--out", str(out), "--workers", "0", "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["flown_now"] == 1 and summary["trials_done"] == 3
    assert (out / "trials.csv").read_text().startswith(first)  # rows 0, 1 kept as they were
    assert main(["campaign", "replay", str(out), "2", "--out", str(tmp_path / "replay")]) == 0
    assert json.loads((tmp_path / "replay" / "metrics.json").read_text())["matches_table"] is True
    assert (tmp_path / "replay" / "trial_2_path.png").exists()
    assert main(["campaign", "report", str(out)]) == 0
    for name in ("outcome_vs_values", "histograms", "envelope", "gain_plane"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 10_000, name
    assert "![Gain plane](figures/gain_plane.png)" in (out / "summary.md").read_text()
    # a folder of another campaign is refused
    other = tmp_path / "other.toml"
    other.write_text(BASE)
    assert main(["campaign", str(other), "--out", str(out), "--workers", "0", "--no-progress"]) == 2
    assert "another campaign" in capsys.readouterr().err


def test_mission_and_offboard_step_fly_through_the_flight_stack(tmp_path):
    plan = Path(__file__).resolve().parents[1] / "examples" / "square.plan"
    spec = parse_spec(
        f'[campaign]\ntrials = 1\n[scenario]\nkind = "mission"\nmission = "{plan}"\n'
        "duration_s = 200\n[airframe]\nmass = 1.2\n"
    )
    row = run_trial(spec, 0)["row"]
    assert row["outcome"] == "completed" and row["flight_time_s"] > 30.0
    spec = parse_spec(
        '[campaign]\ntrials = 1\n[scenario]\nkind = "offboard_step"\nstep = [3.0, 0.0, 0.0]\nhold_s = 5\n'
    )
    row = run_trial(spec, 0)["row"]
    assert row["outcome"] == "completed" and abs(row["final_position_error_n_m"]) < 0.05
