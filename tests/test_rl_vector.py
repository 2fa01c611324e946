"""trisitl.rl.vector: N vehicles stepped by compiled kernels (docs/rl.md, "Many vehicles at once"), in-process.

The native vector environment is held to Gymnasium's own vectorisation of the single environment
(``SyncVectorEnv`` over ``gymnasium.make``): for the same seeds and actions every observation,
reward, termination, truncation and info is the same to the bit, through episodes that end by a
loss of control, by truncation and by the task's completion, in every autoreset mode, on every
action layer, with a drawn airframe, wind and turbulence; threads and interpreted kernels fly the
same bits; bad input is refused with a reason.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import trisitl.rl  # noqa: E402  (registers the environments)
from gymnasium.vector import AutoresetMode  # noqa: E402

from trisitl.rl.action_layers import CONTROL_MODES  # noqa: E402
from trisitl.rl.vector import TriRotorVectorEnv  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
WINDY = """
[airframe]
mass = { uniform = [1.0, 1.25] }
drag_coefficient = 0.05
[gains]
k_x = { uniform = [4.5, 6.5] }
[wind]
speed = { uniform = [0.0, 3.0] }
direction_deg = { uniform = [0, 360] }
turbulence_w20 = { choice = [0.0, 5.0] }
[initial]
x = { uniform = [-0.3, 0.3] }
yaw_deg = { uniform = [-20, 20] }
"""


def _actions(envs, rng, spread: float, bias: float) -> np.ndarray:
    """Each vehicle's hover action, noise, and a push (``bias`` on the second entry of vehicle 0's
    action: a rotor or a rate that loses control)."""
    hold = np.stack([e.unwrapped.hold_action() for e in envs])
    hold[0, 1] += bias
    return np.clip(hold + spread * rng.standard_normal(hold.shape), -1.0, 1.0).astype(np.float32)


def _same(a, b, where: str) -> None:
    """Two infos (or values) equal to the bit, key by key, masks included."""
    if isinstance(a, dict) or isinstance(b, dict):
        assert isinstance(a, dict) and isinstance(b, dict), where
        assert set(a) == set(b), f"{where}: keys {sorted(set(a) ^ set(b))}"
        for key in a:
            _same(a[key], b[key], f"{where}.{key}")
        return
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype, f"{where}: {a.shape} {a.dtype} vs {b.shape} {b.dtype}"
    if a.dtype == object:
        assert all(_equal_objects(x, y) for x, y in zip(a.ravel(), b.ravel())), where
    else:
        assert np.array_equal(a, b, equal_nan=True), f"{where}: {a} vs {b}"


def _equal_objects(x, y) -> bool:
    if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
        return np.array_equal(x, y)
    return x == y


def _fly_both(env_id, n, steps, seed=3, spread=0.3, bias=0.0, autoreset=AutoresetMode.NEXT_STEP, **options):
    """The vector environment and SyncVectorEnv side by side; what ended, counted."""
    vec = gymnasium.make_vec(env_id, num_envs=n, autoreset_mode=autoreset, **options)
    sync = gymnasium.make_vec(
        env_id, num_envs=n, vectorization_mode="sync", vector_kwargs={"autoreset_mode": autoreset}, **options
    )
    assert isinstance(vec.unwrapped, TriRotorVectorEnv)
    o1, i1 = vec.reset(seed=seed)
    o2, i2 = sync.reset(seed=seed)
    assert o1.dtype == np.float32 and vec.observation_space.contains(o1)
    _same(o1, o2, "reset obs")
    _same(i1, i2, "reset info")
    rng = np.random.default_rng(seed)
    ended = {"lost": 0, "truncated": 0, "complete": 0}
    for k in range(steps):
        a = _actions(sync.envs, rng, spread, bias)
        r1, r2 = vec.step(a), sync.step(a)
        for name, x, y in zip(("obs", "reward", "terminated", "truncated"), r1[:4], r2[:4]):
            _same(x, y, f"step {k} {name}")
        _same(r1[4], r2[4], f"step {k} info")
        info = r2[4]
        lost = info.get("lost", np.array([]))
        ended["lost"] += int(sum(1 for x in lost if x))
        ended["truncated"] += int(np.sum(r2[3]))
        ended["complete"] += int(np.sum(r2[2])) - int(sum(1 for x in lost if x))
    vec.close()
    sync.close()
    return ended


@pytest.mark.parametrize("mode", CONTROL_MODES)
def test_every_layer_flies_what_gymnasiums_own_vectorisation_flies(mode):
    spread = {"motors": 0.02, "rates": 0.15}.get(mode, 0.4)
    ended = _fly_both("trisitl/Hover-v0", 3, 150, control_mode=mode, episode_s=1.0, spread=spread)
    assert ended["truncated"] >= 3  # every vehicle ran into the autoreset at least once


def test_lost_episodes_end_and_restart_as_the_single_environment_does():
    for mode in ("motors", "rates"):
        ended = _fly_both("trisitl/Hover-v0", 3, 300, control_mode=mode, episode_s=5.0, spread=0.01, bias=0.5)
        assert ended["lost"] >= 2, (mode, ended)  # tilted or strayed: terminated with the reason, then reset


def test_waypoints_reached_and_completed_episodes_autoreset():
    ended = _fly_both(
        "trisitl/Waypoint-v0", 3, 400, control_mode="position", waypoints=2, extent_m=0.6, acceptance_m=0.35,
        spread=0.05,
    )  # fmt: skip
    assert ended["complete"] >= 2, ended


def test_the_paper_trajectory_with_a_drawn_airframe_wind_and_turbulence():
    """The drawn vehicles fly their own wind fields (moved in Python between the plant steps)."""
    ended = _fly_both(
        "trisitl/TrackPaperTrajectory-v0", 3, 140, control_mode="velocity", episode_s=2.0, randomise=WINDY
    )
    assert ended["truncated"] >= 3


@pytest.mark.parametrize("autoreset", [AutoresetMode.SAME_STEP])
def test_same_step_autoreset_gives_the_final_observation_and_info(autoreset):
    ended = _fly_both("trisitl/Hover-v0", 3, 130, control_mode="attitude", episode_s=1.0, autoreset=autoreset)
    assert ended["truncated"] >= 3


def test_disabled_autoreset_asks_the_caller_to_reset_what_ended():
    env = gymnasium.make_vec("trisitl/Hover-v0", num_envs=2, autoreset_mode="Disabled", episode_s=0.05)
    env.reset(seed=0)
    a = np.stack([e.hold_action() for e in env.unwrapped.envs])
    for _ in range(3):
        _, _, terminated, truncated, _ = env.step(a)
    assert truncated.all() and not terminated.any()
    with pytest.raises(ValueError, match="ended their episodes"):
        env.step(a)
    obs, info = env.reset(options={"reset_mask": np.array([True, False])})
    assert info["_trial"].tolist() == [True, False]
    with pytest.raises(ValueError, match="ended their episodes"):
        env.step(a)  # vehicle 1 still has to be reset
    env.reset(options={"reset_mask": np.array([False, True])})
    env.step(a)


def test_each_vehicle_is_the_single_environment_of_its_seed():
    vec = gymnasium.make_vec("trisitl/Hover-v0", num_envs=3, randomise=WINDY, control_mode="position")
    _, info = vec.reset(seed=11)
    for i in range(3):
        one = gymnasium.make("trisitl/Hover-v0", randomise=WINDY, control_mode="position")
        _, single = one.reset(seed=11 + i)
        assert info["trial"][i] == single["trial"]
        assert info["draw"]["airframe.mass"][i] == single["draw"]["airframe.mass"]
    assert len(set(info["trial"].tolist())) == 3  # each its own draw


def flight_digest(n: int, steps: int, episode_s: float, mode: str = "position", threads: int | None = None) -> str:
    """A digest of every observation, reward and end of ``steps`` noisy steps of ``n`` vehicles."""
    env = gymnasium.make_vec("trisitl/Hover-v0", num_envs=n, control_mode=mode, threads=threads, episode_s=episode_s)
    obs, _ = env.reset(seed=5)
    assert threads is None or env.unwrapped.threads == threads
    rng = np.random.default_rng(0)
    hold = np.stack([e.hold_action() for e in env.unwrapped.envs])
    h = hashlib.sha256(obs.tobytes())
    for _ in range(steps):
        o, r, te, tr, _ = env.step(np.clip(hold + 0.3 * rng.standard_normal(hold.shape), -1, 1))
        for x in (o, r, te, tr):
            h.update(np.ascontiguousarray(x).tobytes())
    env.close()
    return h.hexdigest()


def test_threads_fly_the_same_bits(monkeypatch):
    monkeypatch.setattr(trisitl.rl.vector, "MIN_BLOCK", 128)
    n = 300  # two blocks of at least MIN_BLOCK vehicles
    assert flight_digest(n, 20, 0.2, threads=1) == flight_digest(n, 20, 0.2, threads=2)


_CHILD = """
import sys
sys.path.insert(0, {tests!r})
from test_rl_vector import flight_digest
from trisitl_foundation import compiled
print(compiled.COMPILED, *(flight_digest(2, 40, 0.5, mode) for mode in ("position", "rates")))
"""


def test_interpreted_kernels_fly_the_same_bits():
    """The tracker (position) and the body-rate integration (rates) as plain Python and compiled."""
    out = []
    for flag in ("1", "0"):
        env = {**os.environ, "TRISITL_NO_COMPILE": flag, "PYTHONPATH": str(ROOT)}
        code = _CHILD.format(tests=str(ROOT / "tests"))
        r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=240)
        assert r.returncode == 0, r.stderr
        out.append(r.stdout.split())
    assert out[0][0] == "False" and out[1][0] == "True"
    assert out[0][1:] == out[1][1:] and len(out[0]) == 3


def test_bad_input_is_refused_with_a_reason():
    with pytest.raises(ValueError, match="EKF"):
        gymnasium.make_vec("trisitl/Hover-v0", num_envs=2, observation="ekf")
    with pytest.raises(ValueError, match="num_envs"):
        TriRotorVectorEnv.__new__(trisitl.rl.vector.HoverVectorEnv).__init__(num_envs=0)
    with pytest.raises(ValueError, match="threads"):
        gymnasium.make_vec("trisitl/Hover-v0", num_envs=2, threads=0)
    with pytest.raises(ValueError, match="frames"):
        gymnasium.make_vec("trisitl/Hover-v0", num_envs=2, render_mode="rgb_array")
    env = gymnasium.make_vec("trisitl/Hover-v0", num_envs=3)
    env.reset(seed=0)
    a = np.zeros((3, 3), np.float32)
    a[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"vehicles \[1\]"):
        env.step(a)
    obs, *_ = env.step(np.zeros((3, 3), np.float32))  # nothing was lost by the refusal
    assert np.isfinite(obs).all()
    with pytest.raises(ValueError, match="seeds"):
        env.reset(seed=[1, 2])
