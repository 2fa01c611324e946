"""Smoke test of the benchmark suite (``trisitl bench --quick``).

Checks that the quick suite runs and its JSON has every key with a sane,
finite value, or, for the RotorPy figures when RotorPy is not installed,
null with a reason. No speed is asserted: every number here is only checked
to be a number that makes sense (positive, ordered percentiles, iterations
within the cap), never against a time limit.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from trisitl.bench import rotorpy_reference
from trisitl.bench.suite import (
    EXTRA_KEYS,
    QUICK_NOT_MEASURED,
    REQUIRED_KEYS,
    ROTORPY_KEYS,
    SIZES,
    bench_rotorpy,
    goals,
    missing_figures,
)

REPO = Path(__file__).resolve().parent.parent


def _finite_positive(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0


@pytest.fixture(scope="module")
def quick_result(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    proc = subprocess.run(
        [sys.executable, "-m", "trisitl.cli", "bench", "--quick", "--json", str(out)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=240,
        stdin=subprocess.DEVNULL,
    )
    assert proc.returncode == 0, f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    assert "goals" in proc.stdout  # the readable table was printed
    return json.loads(out.read_text())


@pytest.mark.sitl
def test_quick_suite_has_every_key(quick_result):
    r = quick_result
    assert r["quick"] is True
    for k in REQUIRED_KEYS + EXTRA_KEYS:
        assert k in r, k
    for k in REQUIRED_KEYS + EXTRA_KEYS:
        v = r[k]
        if k in ROTORPY_KEYS and v is None:
            reason = r["null_reasons"].get(k)
            assert isinstance(reason, str) and reason, f"{k} is null without a reason"
            continue
        if k in QUICK_NOT_MEASURED:  # --quick does not measure these (the full suite does), and says so
            assert v is None and r["null_reasons"][k] == QUICK_NOT_MEASURED[k], (k, v)
            continue
        assert _finite_positive(v) or (k == "newton_mean_iterations" and v == 0), f"{k} = {v!r}"


@pytest.mark.sitl
def test_quick_suite_values_are_sane(quick_result):
    r = quick_result
    assert 0.0 <= r["newton_mean_iterations"] <= r["details"]["allocation"]["newton_iteration_cap"]
    assert r["autopilot_step_p99_us"] >= r["autopilot_step_p50_us"]
    assert r["autopilot_answer_p99_us"] >= r["autopilot_answer_p50_us"]
    assert r["control_step_p99_us"] >= r["control_step_us"]
    assert r["control_step_newton_p99_us"] >= r["control_step_newton_us"]
    # the answer is produced inside the step it belongs to (per sample, so per percentile too)
    assert r["autopilot_answer_p50_us"] <= r["autopilot_step_p50_us"]
    # the plant step and its realtime factor describe the same thing
    assert r["plant_step_us"] * 1e-6 * r["plant_realtime_factor"] == pytest.approx(0.004, rel=1e-6)
    # the measurements ran on what they claim: a hovering, armed vehicle; a lockstep run of the quick length
    ap = r["details"]["autopilot_step"]
    assert ap["armed"] is True and "HOLD" in ap["mode"].upper() and ap["altitude_m"] > 1.0
    assert r["details"]["plant"]["altitude_drift_m"] < 1.0
    assert r["details"]["lockstep"]["simulated_s"] >= SIZES["quick"]["lockstep_s"]
    ekf = r["details"]["lockstep_ekf"]
    assert ekf["simulated_s"] >= SIZES["quick"]["lockstep_s"]
    assert (ekf["estimator"], ekf["sensor_noise"]) == ("ekf", "default")
    assert r["details"]["control_step"]["closed_form"]["calls"] == SIZES["quick"]["calls"]


@pytest.mark.sitl
def test_quick_suite_records_machine_and_goals(quick_result):
    r = quick_result
    m = r["machine"]
    for k in ("cpu_model", "cores", "python", "numpy", "pymavlink"):
        assert m.get(k), k
    assert set(r["goals"]) == {
        "control_step_vs_rotorpy_se3",
        "plant_vs_rotorpy_realtime",
        "lockstep_speed_factor",
        "autopilot_step_p99_us",
        "fleet_1_pair_ekf",
        "fleet_2_pairs_vs_1",
        "fleet_4_pairs_vs_1",
        "vector_env_256_vs_rotorpy_se3",
        "vector_env_4096_vs_rotorpy_se3",
        "vector_env_256_one_thread_vs_rotorpy_se3",
        "vector_env_4096_one_thread_vs_rotorpy_se3",
    }
    # the vector environment's figures: vehicle-steps within an episode, on one thread
    for d in r["details"]["vector_env"]["serial"]:
        assert d["threads"] == 1 and d["episodes_ended"] == 0 and d["steps"] > 0, d
    for name, g in r["goals"].items():
        assert g["met"] in (True, False, None), name
        assert (g["met"] is None) == (g["value"] is None), name
    assert r["command"].startswith("trisitl bench --quick")
    assert missing_figures(r) == []


def test_rotorpy_missing_gives_nulls_with_reason(monkeypatch):
    monkeypatch.setitem(sys.modules, "rotorpy", None)  # import rotorpy now raises ImportError
    r = rotorpy_reference.measure(calls=10, record_seconds=0.1, plant_seconds=0.1)
    for k in ROTORPY_KEYS:
        assert r[k] is None
    assert "rotorpy" in r["reason"]
    out = bench_rotorpy(SIZES["quick"])
    assert all(out[k] is None for k in ROTORPY_KEYS)
    assert all(out["null_reasons"][k] for k in ROTORPY_KEYS)


def test_goals_and_missing_figures_with_rotorpy_absent():
    r = {k: 1.0 for k in REQUIRED_KEYS}
    r.update({k: None for k in ROTORPY_KEYS})
    r["null_reasons"] = {k: "rotorpy cannot be imported" for k in ROTORPY_KEYS}
    g = goals(r)
    assert g["control_step_vs_rotorpy_se3"]["met"] is None and g["plant_vs_rotorpy_realtime"]["met"] is None
    assert g["autopilot_step_p99_us"]["met"] is True
    assert missing_figures(r) == []
    r["null_reasons"] = {}
    assert sorted(missing_figures(r)) == sorted(ROTORPY_KEYS)
    r["lockstep_speed_factor"] = None
    assert "lockstep_speed_factor" in missing_figures(r)


def test_what_quick_does_not_measure_is_an_extra_figure_and_its_goal_unknown():
    assert set(QUICK_NOT_MEASURED) <= set(EXTRA_KEYS)  # never a required figure
    r = {k: 1.0 for k in REQUIRED_KEYS + EXTRA_KEYS}
    r["fleet_speed_total_4"] = None
    r["null_reasons"] = {"fleet_speed_total_4": QUICK_NOT_MEASURED["fleet_speed_total_4"]}
    assert missing_figures(r) == []
    assert goals(r)["fleet_4_pairs_vs_1"] == {"value": None, "goal": ">= 0.8", "met": None}
