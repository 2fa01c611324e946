"""trisitl.rl: the tri-rotor as Gymnasium environments (docs/rl.md), in-process.

Gymnasium's own checks on every environment and control mode, seeded reproducibility, two hovers
held to what the physics says (the whole controller on a position setpoint, the plant's inputs at
the hover trim of docs/flight-model.md), the campaign spec's randomisation and refusals, the
replay of an episode's draw by ``trisitl campaign replay``, the rendered frame.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import trisitl.rl  # noqa: E402  (registers the environments)
from gymnasium.utils.env_checker import check_env  # noqa: E402
from scipy.linalg import expm  # noqa: E402

from autopilot.control.allocation import AllocationModel, hover_trim  # noqa: E402
from autopilot.control.controller import Gains  # noqa: E402
from sitl_plant.dynamics import rotor_wrench  # noqa: E402
from trisitl.campaign.results import load_results  # noqa: E402
from trisitl.campaign.spec import SpecError, parse_spec, sample  # noqa: E402
from trisitl.campaign.trials import setup  # noqa: E402
from trisitl.cli import main  # noqa: E402
from trisitl.rl.action_layers import CONTROL_MODES  # noqa: E402
from trisitl.rl.envs import HoverEnv  # noqa: E402
from trisitl_foundation.airframe import load_airframe  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ENVS = tuple(trisitl.rl.ENVIRONMENTS)
DRAWN = """
[airframe]
mass = { uniform = [1.0, 1.25] }
Jxx = { normal = [0.0095, 0.0004] }
drag_coefficient = 0.05
[gains]
k_x = { uniform = [4.5, 6.5] }
[wind]
speed = { uniform = [0.0, 3.0] }
direction_deg = { uniform = [0, 360] }
[initial]
x = { uniform = [-0.3, 0.3] }
yaw_deg = { uniform = [-20, 20] }
"""


def _no_gymnasium_warnings(record) -> None:
    said = [str(w.message) for w in record if "gymnasium" in w.filename or "WARN" in str(w.message)]
    assert not said, said


def _thrust_tilt() -> float:
    """delta, the tilt of the trimmed thrust from -b3 (docs/flight-model.md, "Hover trim")."""
    af = load_airframe()
    f1, f2, f3, a = hover_trim(AllocationModel.from_airframe(af), af.weight)
    F, _ = rotor_wrench(af, f1, f2, f3, a)
    return math.atan2(F[1], -F[2])


@pytest.mark.parametrize("env_id", ENVS)
@pytest.mark.parametrize("mode", CONTROL_MODES)
def test_gymnasium_checks_pass(env_id, mode):
    """check_env on the environment, and its passive checker (gymnasium.make's wrapper) over steps,
    without a single warning."""
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        env = gymnasium.make(env_id, control_mode=mode)
        check_env(env.unwrapped)
        env.reset(seed=0)
        env.action_space.seed(0)
        for _ in range(5):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            assert env.observation_space.contains(obs) and math.isfinite(reward)
        env.close()
    _no_gymnasium_warnings(record)


def test_gymnasium_checks_pass_on_the_ekf():
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        env = gymnasium.make("trisitl/Hover-v0", observation="ekf", ekf_settle_s=1.0)
        check_env(env.unwrapped)
        _, info = env.reset(seed=0)
        assert info["draw"]["sensors.estimator"] == "ekf"
        _, _, _, _, info = env.step(env.unwrapped.hold_action())
        assert 0.0 < info["estimator_position_error_m"] < 0.5
    _no_gymnasium_warnings(record)


def test_gymnasium_makes_it_from_the_module_prefix_in_a_fresh_process():
    """Gymnasium 1.x reads no plugin entry points: the "module:id" form imports trisitl.rl itself."""
    code = (
        "import gymnasium, sys\n"
        "assert 'trisitl.rl' not in sys.modules\n"
        "env = gymnasium.make('trisitl.rl:trisitl/Hover-v0')\n"
        "print(env.reset(seed=1)[0].shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(24,)"  # 21 entries and the position layer's 3


@pytest.mark.parametrize("mode", CONTROL_MODES)
def test_the_same_seed_gives_the_same_observations(mode):
    def fly(seed):
        env = gymnasium.make("trisitl/Waypoint-v0", control_mode=mode, randomise=DRAWN)
        obs, info = env.reset(seed=seed)
        actions = np.random.default_rng(42).uniform(-0.3, 0.3, (40, env.action_space.shape[0]))
        seen = [obs]
        for a in actions:
            seen.append(env.step(a.astype(np.float32))[0])
        return np.array(seen), info["draw"]

    a, draw_a = fly(7)
    b, draw_b = fly(7)
    c, draw_c = fly(8)
    assert np.array_equal(a, b) and draw_a == draw_b
    assert draw_c != draw_a and not np.array_equal(a, c)


def _linear_hover_errors(steps: int, dt: float, gains: Gains, d: float) -> np.ndarray:
    """The error of the linearised position loop with its integrator, chi' = e and
    e'' = -k_x e - k_v e' - k_i chi + d, from rest, under a constant specific force d (m/s^2),
    at ``dt, 2 dt, ..., steps dt``."""
    A = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [-gains.k_i, -gains.k_x, -gains.k_v, d], [0, 0, 0, 0]])
    step, x, out = expm(A * dt), np.array([0.0, 0.0, 0.0, 1.0]), []
    for _ in range(steps):
        x = step @ x
        out.append(x[1])
    return np.array(out)


@pytest.mark.parametrize("ideal", (False, True))
def test_a_position_setpoint_on_the_hover_point_holds_it_as_the_linear_loop_says(ideal):
    """Started level at the hover point, the vehicle feels the tail's thrust tilt delta as a side
    force g sin(delta) until the integrator takes it over; the error follows the linearised loop
    s^3 + k_v s^2 + k_x s + k_i under that step (docs/flight-model.md: 49 mm without the integrator)."""
    env = gymnasium.make("trisitl/Hover-v0", control_mode="position", ideal_actuators=ideal)
    env.reset(seed=0)
    hold = env.unwrapped.hold_action()
    assert np.array_equal(hold, np.zeros(3, np.float32))
    errors = [env.step(hold)[4]["position_error_m"] for _ in range(600)]  # 10 s at 60 Hz
    d = 9.81 * math.sin(_thrust_tilt())
    linear = _linear_hover_errors(600, 1 / 60, Gains(), d)
    assert max(errors) <= 1.05 * linear.max()  # about 50 mm, at 1 to 1.5 s
    assert linear.max() < 1.02 * d / Gains().k_x  # below the 49 mm offset without the integrator, just
    assert errors[-1] == pytest.approx(linear[-1], rel=0.03)  # 5.6 mm after 10 s
    assert errors[299] == pytest.approx(linear[299], rel=0.03)


def test_the_plant_inputs_at_the_documented_trim_hold_the_hover():
    """docs/flight-model.md's trim: 6078.0 rpm (rotor 1), 4301.2 rpm (rotors 2, 3), 0.056161 rad,
    the env's own to those digits; from the equilibrium roll -0.028058 rad it holds for a second;
    from level the tilted thrust pushes the vehicle sideways at g sin(delta): 0.5 g sin(delta) t^2."""
    text = (ROOT / "docs" / "flight-model.md").read_text()
    assert "6078.0 rpm (rotor 1), 4301.2 rpm (rotors 2, 3)" in text and "0.056161 rad" in text
    assert "roll at equilibrium | -0.028058 rad" in text
    delta = _thrust_tilt()
    for roll_deg, seconds in ((math.degrees(-0.028058), 1.0), (0.0, 2.0)):
        env = gymnasium.make("trisitl/Hover-v0", control_mode="motors", randomise={"initial": {"roll_deg": roll_deg}})
        env.reset(seed=0)
        layer = env.unwrapped.layer
        trim = layer.encode((6078.0, 4301.2, 4301.2), 0.056161)
        computed = layer.command(layer.hold(), env.unwrapped.state, 1 / 60)  # the trim the env computes
        np.testing.assert_allclose(computed.rotor_speeds, (6078.0, 4301.2, 4301.2), atol=0.05)  # the docs' digits
        assert computed.servo_angle == pytest.approx(0.056161, abs=5e-7)
        action = trim if roll_deg else layer.hold()  # (the docs' digits tilt it by 3 mrad in 2 s: their rounding)
        for _ in range(int(seconds * 60)):
            _, _, terminated, _, info = env.step(action)
            assert not terminated
        n, e, down = env.unwrapped.plant.state.position
        R = env.unwrapped.plant.R
        if roll_deg:
            assert math.hypot(n, e, down) < 2e-3 and math.acos(R[2][2]) == pytest.approx(0.028058, abs=2e-3)
        else:
            assert e == pytest.approx(0.5 * 9.81 * math.sin(delta) * seconds**2, rel=0.01)  # 0.550 m east
            assert abs(n) < 1e-3 and abs(down) < 0.01


def test_each_episode_is_a_trial_of_the_spec():
    env = gymnasium.make("trisitl/Hover-v0", randomise=DRAWN)
    _, info_a = env.reset(seed=1)
    mass_a = env.unwrapped.plant.af.mass
    _, info_b = env.reset(seed=2)
    _, info_c = env.reset()  # the seeded generator goes on: another trial
    trials = {info_a["trial"], info_b["trial"], info_c["trial"]}
    assert len(trials) == 3
    assert info_a["draw"] != info_b["draw"] and env.unwrapped.plant.af.mass != mass_a
    assert 1.0 <= mass_a <= 1.25
    assert info_a["draw"]["airframe.mass"] == mass_a
    _, again = env.reset(options={"trial": info_a["trial"]})  # a draw flown again from its info
    assert again["draw"] == info_a["draw"] and env.unwrapped.plant.af.mass == mass_a


@pytest.mark.parametrize(
    "tables",
    (
        "[wind]\nspeed = 3.0\n",  # the shipped vehicle has no drag: wind cannot act
        "[airframe]\nmass = -1.0\n",
        "[gains]\nc1 = 0.5\n",
        "[airframe]\nmass = { uniform = [1.3, 1.0] }\n",
        "[initial]\nroll_deg = { normal = [0, 50] }\n",
    ),
)
def test_a_bad_spec_is_refused_with_the_campaigns_message(tables):
    with pytest.raises(SpecError) as campaign:
        parse_spec(tables + '[scenario]\nkind = "paper_hover"\n[campaign]\ntrials = 1\n', "<randomise>")
    with pytest.raises(SpecError) as env:
        HoverEnv(randomise=tables)
    assert str(env.value) == str(campaign.value)


def test_the_environment_is_the_scenario():
    with pytest.raises(SpecError, match=r"\[scenario\]: the environment is the scenario"):
        HoverEnv(randomise='[scenario]\nkind = "mission"\n')
    with pytest.raises(SpecError, match="sensors.estimator and observation='truth' at once"):
        HoverEnv(randomise='[sensors]\nestimator = "ekf"\n', observation="truth")


def test_an_episodes_draw_replays_with_trisitl_campaign_replay(tmp_path, capsys):
    """The info's campaign.json is a results folder's: replay samples the same values and sets up
    the same flight (vehicle, gains, wind, initial state), and flies it with the paper's figures."""
    env = HoverEnv(randomise=DRAWN, episode_s=3.0)
    _, info = env.reset(seed=11)
    folder = trisitl.rl.write_replay(info, tmp_path / "episode")
    spec, rows = load_results(folder)
    assert rows == [] and spec.scenario.kind == "paper_hover" and spec.scenario.duration_s == 3.0
    values = sample(spec, info["trial"])
    assert values == info["draw"]
    replayed, flown = setup(spec, values), env.unwrapped.episode.setup
    assert replayed.truth == flown.truth and replayed.belief == flown.belief and replayed.gains == flown.gains
    assert replayed.plant.wind == flown.plant.wind and replayed.initial_state == flown.initial_state
    assert env.unwrapped.plant.af == replayed.truth
    out = tmp_path / "replay"
    assert main(["campaign", "replay", str(folder), str(info["trial"]), "--out", str(out)]) == 0
    result = json.loads((out / "metrics.json").read_text())
    assert result["values"] == info["draw"] and result["outcome"] == "completed"
    assert (out / f"trial_{info['trial']}.csv").exists() and list(out.glob("*.png"))


def test_the_waypoints_are_reached_in_turn_on_position_setpoints():
    env = gymnasium.make("trisitl/Waypoint-v0", control_mode="position", episode_s=60.0)
    env.reset(seed=3)
    u = env.unwrapped
    bonus, steps = 0.0, 0
    while True:
        target = np.array(u.reference(u.t).position) / u.scales.position_range
        _, _, terminated, truncated, info = env.step(target.astype(np.float32))
        bonus += info["reward_terms"]["waypoint"]
        steps += 1
        if terminated or truncated:
            break
    assert terminated and not info["lost"] and info["waypoint"] == 4
    assert bonus == 4 * u.weights.waypoint


def test_the_reward_is_the_sum_of_its_weighted_terms():
    env = gymnasium.make("trisitl/Hover-v0", reward={"alive": 2.0, "position": 0.0, "velocity": 0.0})
    env.reset(seed=0)
    _, reward, _, _, info = env.step(env.unwrapped.hold_action())
    assert info["reward_terms"]["alive"] == 2.0 / 60.0 and info["reward_terms"]["position"] == 0.0
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    with pytest.raises(ValueError, match="unknown reward term 'speed'"):
        HoverEnv(reward={"speed": 1.0})


def test_the_frame_draws_the_vehicle_and_its_path():
    env = gymnasium.make("trisitl/TrackPaperTrajectory-v0", control_mode="motors", render_mode="rgb_array")
    env.reset(seed=0)
    hold = env.unwrapped.hold_action()
    hold[3] = 0.75  # the tail tilted 30 deg
    for _ in range(15):
        env.step(hold)
    frame = env.render()
    assert frame.shape == (320, 960, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 50  # not blank
    close_up = frame[:, 650:].astype(int)
    tail = (np.abs(close_up - (214, 39, 40)).sum(axis=2) < 60).sum()  # the tail rotor's red
    arms = (close_up.sum(axis=2) < 60).sum()
    assert tail > 30 and arms > 100
    path = frame[:, 40:320].astype(int)
    assert (np.abs(path - (31, 119, 180)).sum(axis=2) < 60).sum() > 5  # the path's blue
