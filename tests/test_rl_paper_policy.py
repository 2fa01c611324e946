"""The paper's controller as a policy through the lowest action layer (docs/rl.md).

A policy with privileged access flies ``trisitl/Hover-v0`` and ``trisitl/TrackPaperTrajectory-v0``
in ``control_mode="motors"``: the paper's controller (:class:`GeometricController`, Table 2's
gains, Newton capped at 12 iterations, the paper's vehicle) reads the plant's truth state and the
task's reference out of the environment and hands back its rotor speeds and tail angle, encoded as
the layer's float64 action (:meth:`MotorLayer.encode`). Flown for the paper's 40 s with ideal
actuators, as ``trisitl paper`` flies section 4's four cases, it scores the paper's metrics
(:func:`trisitl.paper.metrics`):

- to the bit as ``trisitl paper``'s own flight (:func:`trisitl.paper.fly_case`) whose commands go
  through the same scaling (encode, then the layer's command): the environment's loop is the
  paper's (the plant steps after the control, the command held over four of them, the actuators
  at the trim at t = 0, the reference sampled at the control instants);
- to 1e-9 relative, or 1e-9 absolute (m, rad, N), as docs/figures/paper/metrics.json; the rms
  error after 7 s, the final tail angle and the attitude error to 1e-9 relative alone. The
  scaling's rounding changes the command's last bit, and that is not nothing: the Newton resolver
  stops once its residual is below 1e-10, so a changed bit can change how many iterations it
  makes (in 119 of the 2401 steps of the hover without the integrator), which moves the hover by
  up to 5e-10 m; with the integrator the hover's final errors are 4e-6 m and 7e-8 m, where the
  bits' 1e-14 m are 1e-8 relative; the residual is of the tolerance's size whatever is flown.

And an episode that leaves the envelope ends there, with the reason in ``info["lost"]``.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import trisitl.paper  # noqa: E402
import trisitl.rl  # noqa: E402,F401  (registers the environments)
from autopilot.control.controller import Gains, GeometricController, ResolverConfig, VehicleState  # noqa: E402
from trisitl.headless import COLUMNS, FlightLog  # noqa: E402
from trisitl.paper import CONTROL_RATE_HZ, METRIC_KEYS, PaperSettings, case_name, fly_case, metrics  # noqa: E402
from trisitl.rl.action_layers import MotorLayer  # noqa: E402
from trisitl_foundation.airframe import load_airframe  # noqa: E402
from trisitl_foundation.rotations import attitude_record, quat_to_rot  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER = json.loads((ROOT / "docs" / "figures" / "paper" / "metrics.json").read_text())
SETTINGS = PaperSettings()  # `trisitl paper`'s: 40 s, Newton capped at 12 iterations, exact model, on the truth
ENV_IDS = {"hover": "trisitl/Hover-v0", "trajectory": "trisitl/TrackPaperTrajectory-v0"}
CASES = [(kind, ki) for kind in ENV_IDS for ki in trisitl.paper.KI_VALUES]


def paper_controller(k_i: float) -> GeometricController:
    resolver = ResolverConfig(
        kind=SETTINGS.resolver, exact_model=SETTINGS.exact_model, max_iterations=SETTINGS.max_iterations
    )
    return GeometricController(load_airframe(), Gains(k_i=k_i), resolver)


class PaperPolicy:
    """The paper's controller as a policy with privileged access: it reads the plant's truth state
    (``env.unwrapped.plant``) and the task's reference (``env.unwrapped.reference``), not the
    observation, and acts through the motors layer (:meth:`MotorLayer.encode`, float64). It
    records a FlightLog row per control step, as :func:`trisitl.headless.fly` does."""

    def __init__(self, env, k_i: float):
        self.env = env.unwrapped
        assert isinstance(self.env.layer, MotorLayer)
        self.controller = paper_controller(k_i)
        self.rows: list[tuple] = []

    def __call__(self) -> np.ndarray:
        u = self.env
        plant, t = u.plant, u.t
        s = plant.state
        R = quat_to_rot(s.quaternion)
        state = VehicleState(s.position, s.velocity, R, s.angular_velocity)
        ref = u.reference(t)
        out = self.controller.update(state, ref, u.Tc)
        alloc = out.allocation
        action = u.layer.encode(alloc.rotor_speeds, alloc.servo_angle)
        flown = u.layer.command(action, state, u.Tc)  # what the layer makes of it (pure for motors)
        act = plant.actuators
        euler, e_R_norm, angle = attitude_record(R, out.R_d, out.e_R)
        self.rows.append(
            (
                t,
                s.position,
                s.velocity,
                euler,
                s.angular_velocity,
                ref.position,
                ref.velocity,
                ref.acceleration,
                e_R_norm,
                angle,
                out.thrust,
                out.torque,
                out.chi,
                act.alpha,
                act.rotor_speeds,
                flown.servo_angle,
                flown.rotor_speeds,
                alloc.iterations,
                alloc.residual,
                alloc.saturated,
            )
        )
        return action

    def log(self) -> FlightLog:
        return FlightLog.from_rows(self.rows)


def fly_the_env(kind: str, k_i: float) -> tuple[FlightLog, MotorLayer]:
    """The paper's case through the environment: from the origin at rest (the paper's initial
    state, the episode's default), ideal actuators, for the paper's 40 s."""
    env = gymnasium.make(ENV_IDS[kind], control_mode="motors", ideal_actuators=True, episode_s=SETTINGS.duration_s)
    env.reset(seed=0)
    u = env.unwrapped
    assert u.Tc == 1.0 / CONTROL_RATE_HZ and u.plant.cfg.dt == trisitl.paper.PLANT_DT_S
    policy = PaperPolicy(env, k_i)
    while True:
        action = policy()
        assert action.dtype == np.float64
        _, _, terminated, truncated, info = env.step(action)
        assert not info["lost"], info["lost"]
        if terminated or truncated:
            break
    assert truncated and u.t == pytest.approx(SETTINGS.duration_s)
    policy()  # the row at t = 40 s (the paper's last control step, after which the plant is not stepped)
    return policy.log(), u.layer


class _ThroughTheLayer:
    """The paper's controller whose command goes through the motors layer's scaling (encode, then
    command), as the policy's does; the rest of the controller as it is."""

    def __init__(self, controller: GeometricController, layer: MotorLayer):
        self.controller, self.layer = controller, layer

    def __getattr__(self, name):
        return getattr(self.controller, name)

    def update(self, state, ref, dt):
        out = self.controller.update(state, ref, dt)
        a = out.allocation
        cmd = self.layer.command(self.layer.encode(a.rotor_speeds, a.servo_angle), state, dt)
        return out._replace(allocation=a._replace(rotor_speeds=cmd.rotor_speeds, servo_angle=cmd.servo_angle))


@pytest.mark.parametrize(("kind", "k_i"), CASES, ids=[case_name(k, ki) for k, ki in CASES])
def test_the_papers_controller_through_the_motors_layer_flies_the_papers_case(kind, k_i, monkeypatch):
    """The environment flies `trisitl paper`'s case: to the bit as its own flight on the same
    commands, to 1e-9 relative (and 1e-9 absolute) as the committed metrics.json."""
    log, layer = fly_the_env(kind, k_i)
    got = metrics(log)

    layered = lambda *args, **kwargs: _ThroughTheLayer(GeometricController(*args, **kwargs), layer)  # noqa: E731
    monkeypatch.setattr(trisitl.paper, "GeometricController", layered)
    paper_log = fly_case(load_airframe(), kind, Gains(k_i=k_i), SETTINGS)
    assert paper_log.status == "complete"
    for name in COLUMNS:
        np.testing.assert_array_equal(getattr(log, name), getattr(paper_log, name), err_msg=name)
    assert got == metrics(paper_log)

    committed = PAPER[case_name(kind, k_i)]
    assert set(got) == set(METRIC_KEYS) == set(committed)
    for key in METRIC_KEYS:
        a, b = np.atleast_1d(got[key]).astype(float), np.atleast_1d(committed[key]).astype(float)
        print(f"{case_name(kind, k_i)} {key}: relative {np.abs(a - b) / np.abs(b)}, absolute {np.abs(a - b)}")
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9, err_msg=key)
    assert got["newton_iterations_max"] == committed["newton_iterations_max"]
    for key in ("rms_position_error_after_7s_m", "tail_angle_final_rad", "attitude_error_max_after_2s_rad"):
        assert got[key] == pytest.approx(committed[key], rel=1e-9, abs=0.0), key


def test_the_motor_layers_encode_is_float64_and_its_command_inverts_it():
    """encode is float64 and the layer's command gives the speeds and angle back to a few bits;
    the float32 of the same action is off by up to 1e-4 rpm; the hold action is in the space."""
    env = gymnasium.make("trisitl/Hover-v0", control_mode="motors")
    env.reset(seed=0)
    layer = env.unwrapped.layer
    speeds, alpha = (6078.01234567891, 4301.2, 8999.5), 0.05616114805363251
    a = layer.encode(speeds, alpha)
    assert a.dtype == np.float64
    cmd = layer.command(a, env.unwrapped.state, env.unwrapped.Tc)
    np.testing.assert_allclose(cmd.rotor_speeds, speeds, rtol=4e-16)
    assert cmd.servo_angle == pytest.approx(alpha, rel=4e-16)
    cmd32 = layer.command(a.astype(np.float32), env.unwrapped.state, env.unwrapped.Tc)
    assert max(abs(x - y) for x, y in zip(cmd32.rotor_speeds, speeds)) > 1e-5
    hold = env.unwrapped.hold_action()
    assert hold.dtype == np.float32 and env.action_space.contains(hold)


@pytest.mark.parametrize(
    ("action", "reason"),
    (
        ((-1.0, -1.0, -1.0, 0.0), "tilt"),  # the rotors at their slowest: it falls, and tips over
        (None, "position"),  # the trim with the tail swung to its stop: pushed sideways, away
    ),
)
def test_an_episode_that_leaves_the_envelope_ends_with_the_reason(action, reason):
    env = gymnasium.make("trisitl/Hover-v0", control_mode="motors")
    env.reset(seed=0)
    u = env.unwrapped
    if action is None:
        a = u.hold_action()
        a[3] = 1.0
    else:
        a = np.array(action, np.float32)
    previous_tilt, previous_error = 0.0, 0.0
    for _ in range(600):
        _, reward, terminated, truncated, info = env.step(a)
        tilt = math.degrees(math.acos(u.plant.R[2][2]))
        if terminated or truncated:
            break
        assert not info["lost"]
        previous_tilt, previous_error = tilt, info["position_error_m"]
    assert terminated and not truncated and info["t"] < 10.0
    assert info["reward_terms"]["lost"] == -u.weights.lost
    if reason == "tilt":
        m = re.fullmatch(r"tilt (\S+) deg > 80", info["lost"])
        assert m, info["lost"]
        assert float(m.group(1)) == pytest.approx(tilt, abs=0.05) and tilt > 80.0 >= previous_tilt
    else:
        m = re.fullmatch(r"position error (\S+) m > 5", info["lost"])
        assert m, info["lost"]
        assert float(m.group(1)) == pytest.approx(info["position_error_m"], abs=0.005)
        assert info["position_error_m"] > 5.0 >= previous_error and tilt < 80.0
