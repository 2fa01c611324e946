"""examples/rl (docs/rl.md, "From the environment to the autopilot"), in-process, without
Stable-Baselines3 or PyTorch: the observation a policy is given from an autopilot's telemetry is the
environment's own for the same state, and an action means the same setpoint on both sides.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("gymnasium")

import gymnasium  # noqa: E402

import trisitl.rl  # noqa: E402, F401  (registers the environments)
from autopilot.control.controller import ReferenceSample, VehicleState  # noqa: E402
from trisitl.rl import observation  # noqa: E402
from trisitl.rl.action_layers import position_action, position_setpoint  # noqa: E402
from trisitl.rl.observation import observation_from_telemetry, observation_vector  # noqa: E402
from trisitl_foundation.rotations import quat_to_rot, rot_from_euler, rot_to_quat  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# a start off the reference, moving, tilted and yawed
DRAWN = {"initial": {"x": 1.2, "y": -0.7, "z": 0.4, "vx": 0.3, "roll_deg": 5.0, "yaw_deg": 20.0}}


def _example(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / "rl" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("env_id", ["trisitl/Hover-v0", "trisitl/TrackPaperTrajectory-v0"])
def test_the_observation_from_telemetry_is_the_environments_after_every_step(env_id):
    """The plant's truth as an autopilot reports it (local NED position and velocity, the attitude
    quaternion, the body rates) gives, bit for bit, the observation the environment returned."""
    env = gymnasium.make(env_id, control_mode="position", observation="truth", randomise=DRAWN)
    obs, _ = env.reset(seed=4)
    u = env.unwrapped
    rng = np.random.default_rng(1)
    last = u.hold_action()
    for _ in range(90):
        s = u.plant.state
        ref = u.reference(u.t)
        mine = observation_from_telemetry(
            s.position, s.velocity, s.quaternion, s.angular_velocity, ref.position, ref.velocity, last
        )
        assert mine.dtype == np.float32 and obs.dtype == np.float32
        np.testing.assert_array_equal(mine, obs)
        a = np.clip(last + rng.normal(0.0, 0.05, 3), -1.0, 1.0).astype(np.float32)
        obs, _, terminated, truncated, _ = env.step(a)
        assert not (terminated or truncated)
        last = a
    assert np.any(obs[18:21] != 0.0) == (env_id != "trisitl/Hover-v0")  # the trajectory's velocity is observed


def test_the_environments_observation_is_the_one_function_clipped_to_its_bounds():
    env = gymnasium.make("trisitl/Hover-v0", control_mode="position")
    env.reset(seed=0)
    u = env.unwrapped
    R = rot_from_euler(0.3, -0.2, 2.5)
    state = VehicleState((30.0, -1.0, 2.0), (0.5, -25.0, 0.1), R, (0.1, -0.2, 21.0))
    ref = ReferenceSample((1.0, 2.0, -3.0), (0.2, 0.0, -0.4))
    u._last_action = np.array([0.1, -0.5, 1.0], np.float32)
    got = u._observation(state, ref)
    expected = observation_from_telemetry(
        state.position, state.velocity, rot_to_quat(R), state.angular_velocity, ref.position, ref.velocity,
        u._last_action,
    )  # fmt: skip
    np.testing.assert_allclose(got, expected, atol=1e-6)  # R through a quaternion and back
    np.testing.assert_array_equal(
        got,
        observation_vector(
            state.position, state.velocity, R, state.angular_velocity, ref.position, ref.velocity, u._last_action
        ),
    )
    assert got[0] == 20.0 and got[4] == -20.0 and got[17] == 20.0  # clipped to the table's bounds
    np.testing.assert_array_equal(got[6:15], np.float32(np.clip(np.array(R).ravel(), -1.0, 1.0)))
    assert env.observation_space.contains(got)
    np.testing.assert_array_equal(u._high, observation.observation_bounds(3))


def test_the_quaternion_is_body_frd_to_ned():
    """A vehicle yawed 90 deg east: its nose (body x) points east in NED, as MAVLink's quaternion says."""
    q = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
    x = observation_from_telemetry((0, 0, 0), (0, 0, 0), q, (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0))
    R = x[6:15].reshape(3, 3)
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-7)
    np.testing.assert_allclose(R, np.array(quat_to_rot(q), np.float32))


def test_the_position_layer_flies_the_setpoint_the_mapping_gives():
    """What the position layer hands its setpoint tracker is position_setpoint(a, origin, range), at
    any origin and range; position_action is its inverse and the hold action's."""
    env = gymnasium.make("trisitl/Hover-v0", control_mode="position", action_scales={"position_range": 2.5})
    env.reset(seed=0)
    layer = env.unwrapped.layer
    layer.origin = (10.0, -4.0, -3.0)
    asked = []
    step = layer.tracker.step

    def spy(dt, position, velocity, acceleration):
        asked.append(position)
        return step(dt, position, velocity, acceleration)

    layer.tracker.step = spy
    for a in ([0.0, 0.0, 0.0], [0.4, -1.0, 0.25], [1.0, 0.3, -0.8]):
        env.step(np.array(a, np.float32))
        expected = position_setpoint(np.array(a, np.float32), layer.origin, 2.5)
        assert asked[-1] == expected
        assert expected == pytest.approx((10.0 + 2.5 * a[0], -4.0 + 2.5 * a[1], -3.0 + 2.5 * a[2]))
        np.testing.assert_allclose(position_action(expected, layer.origin, 2.5), a, atol=1e-7)
    np.testing.assert_array_equal(
        layer.hold((11.0, -4.5, -3.0)), position_action((11.0, -4.5, -3.0), layer.origin, 2.5)
    )


def test_the_flight_script_builds_the_environments_observation_and_setpoints():
    """fly_policy_mavsdk.py calls the functions the environment itself uses (no copy), and its
    flight in Hover-v0 starts at its offset from the hover point."""
    fly = _example("fly_policy_mavsdk")
    assert fly.observation_from_telemetry is observation_from_telemetry
    assert fly.position_setpoint is position_setpoint and fly.position_action is position_action
    args = argparse.Namespace(offset=(1.5, -1.0, 0.5), duration=3.0, position_range=5.0)
    flight = fly.fly_in_env(lambda obs: np.zeros(3, np.float32), args)  # the hold action: the hover point
    np.testing.assert_allclose(flight["error"][0], args.offset, atol=1e-6)
    assert flight["t"][-1] == pytest.approx(3.0)
    assert np.linalg.norm(flight["error"][-1]) < 0.5 * np.linalg.norm(args.offset)
    rows = [
        {"phase": "offset", "t_s": 0.0, "error_m": 9.0},
        {"phase": "policy", "t_s": 1.0, "error_m": 0.5},
        {"phase": "policy", "t_s": 9.0, "error_m": 0.03},
        {"phase": "policy", "t_s": 10.0, "error_m": 0.05},
    ]
    e = fly.hover_error(rows, 8.0)
    assert e["samples"] == 2 and e["mean_m"] == pytest.approx(0.04) and e["max_m"] == 0.05


def test_the_training_scripts_evaluation_flies_the_hold_action_back_from_the_drawn_start():
    train = _example("train_hover")
    result = train.evaluate(lambda obs, env: env.unwrapped.hold_action(), seeds=[3])
    assert result["episodes"] == 1 and result["lost"] == 0
    assert result["mean_hover_error_m"] < 0.05 and 0.0 < result["mean_return"] < 10.0
