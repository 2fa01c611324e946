"""The tri-rotor as Gymnasium environments: the exact plant, in-process, under an agent (docs/rl.md).

:class:`TriRotorEnv` couples an action layer (:mod:`trisitl.rl.action_layers`) to the plant
(:class:`sitl_plant.dynamics.Plant` with its motor lag and servo slew, wind, turbulence) at the
paper's rates: the layer runs every ``1 / control_rate`` s on the observed state and its command
is held over the plant steps in between, as :func:`trisitl.headless.fly` flies the paper. The
agent observes the truth or the EKF on the plant's sensor models
(:class:`trisitl.headless.OnSensors`); the reward (:mod:`trisitl.rl.rewards`) is worked out on the
truth. Every episode is one trial of a campaign spec (:mod:`trisitl.rl.randomisation`), its draw
in the reset's ``info``. Three tasks:

- :class:`HoverEnv` (``trisitl/Hover-v0``): hold the origin, 10 s;
- :class:`WaypointEnv` (``trisitl/Waypoint-v0``): reach four waypoints drawn per episode, 30 s;
- :class:`TrackPaperTrajectoryEnv` (``trisitl/TrackPaperTrajectory-v0``): track the paper's
  section 4.2 trajectory, 40 s.
"""

from __future__ import annotations

import copy
import math
from typing import Any, cast

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as exc:  # the rl extra
    raise ImportError(f"trisitl.rl needs Gymnasium: python3 -m pip install 'trisitl[rl]' ({exc})") from exc

from trisitl.headless import OnSensors
from trisitl.paper import PLANT_DT_S, paper_reference
from trisitl.rl.action_layers import ActionLayer, ActionScales, layer_class, trim_command
from trisitl.rl.observation import observation_bounds, observation_vector
from trisitl.rl.randomisation import Randomisation
from trisitl.rl.rewards import (
    TERMS,
    RewardWeights,
    action_change,
    dist3,
    lost_message,
    step_outcome,
    step_terms,
    weight_tuple,
)
from trisitl_foundation.rotations import Vec3, quat_to_rot

from autopilot.control.controller import ReferenceSample, ResolverConfig, VehicleState
from autopilot.motion_planning.reference import HoldReference
from autopilot.system.params import ParamStore
from sitl_plant.dynamics import Plant

OBSERVATIONS = ("truth", "ekf")


class TriRotorEnv(gymnasium.Env):
    """The tri-rotor under an agent; a task is a subclass (:class:`HoverEnv` and the others).

    ``control_mode``: motors, rates, attitude, position or velocity (:mod:`trisitl.rl.action_layers`).
    ``observation``: truth or ekf (None: the spec's sensors.estimator, else the truth).
    ``reward``: weights of the reward terms (:class:`~trisitl.rl.rewards.RewardWeights`, or a dict).
    ``randomise``: the campaign-spec tables of the episodes' draws (a TOML file or text, or a
    dict; :mod:`trisitl.rl.randomisation`). ``episode_s``: the episode's length (s; then
    truncated). ``control_rate`` (Hz) and ``plant_dt`` (s): the paper's 60 Hz and 1/240 s.
    ``ideal_actuators``: the paper's actuators (no motor lag, no servo slew). ``resolver``:
    closed_form (the autopilot's default) or newton (Table 2: 12 iterations). ``params``:
    autopilot parameter overrides (the MPC_* limits of the setpoint tracker, MPC_TILTMAX_AIR of
    body rates). ``action_scales``:
    :class:`~trisitl.rl.action_layers.ActionScales` or a dict. ``ekf_settle_s``: the EKF's time
    on the ground before the episode (it learns the gyro bias). ``lost_tilt_deg``,
    ``lost_error_m``: beyond them control is lost and the episode ends.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 60}  # a frame a control step (of the default rate)
    task = ""
    scenario_kind = "paper_hover"  # the campaign scenario that replays an episode's draw
    default_episode_s = 10.0
    default_lost_error_m = 5.0

    def __init__(
        self,
        control_mode: str = "position",
        observation: str | None = None,
        reward=None,
        randomise=None,
        episode_s: float | None = None,
        control_rate: float = 60.0,
        plant_dt: float = PLANT_DT_S,
        ideal_actuators: bool = False,
        resolver: str = "closed_form",
        params: dict | None = None,
        action_scales=None,
        ekf_settle_s: float = 30.0,
        lost_tilt_deg: float = 80.0,
        lost_error_m: float | None = None,
        render_mode: str | None = None,
    ):
        self.layer_class = layer_class(control_mode)
        self.control_mode = control_mode
        if observation is not None and observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {', '.join(OBSERVATIONS)}, got {observation!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or rgb_array, got {render_mode!r}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": max(1, round(float(control_rate)))}
        self.weights = RewardWeights.of(reward)
        self._weights = weight_tuple(self.weights)  # (what step_terms takes)
        self.scales = (
            action_scales if isinstance(action_scales, ActionScales) else ActionScales(**(action_scales or {}))
        )
        self.episode_s = float(episode_s if episode_s is not None else self.default_episode_s)
        self.Tc = 1.0 / float(control_rate)
        self.sub = max(1, round(self.Tc / plant_dt))
        if not (self.episode_s > 0.0 and math.isfinite(self.episode_s)):
            raise ValueError(f"episode_s must be a positive number, got {episode_s!r}")
        if abs(self.sub * plant_dt - self.Tc) > 1e-9 * self.Tc:
            raise ValueError(f"control period {self.Tc} s is not a whole number of plant steps {plant_dt} s")
        self.plant_dt, self.ideal_actuators, self.ekf_settle_s = plant_dt, ideal_actuators, ekf_settle_s
        self.lost_tilt = math.radians(lost_tilt_deg)
        self.lost_error_m = float(lost_error_m if lost_error_m is not None else self.default_lost_error_m)
        scenario = {
            "kind": self.scenario_kind,
            "duration_s": self.episode_s,
            "lost_tilt_deg": float(lost_tilt_deg),
            "lost_error_m": self.lost_error_m,
            "resolver": resolver,
        }
        self.randomisation = Randomisation(randomise, scenario, f"trisitl-{self.task}", observation)
        sc = self.randomisation.spec.scenario
        self.resolver = ResolverConfig(kind=sc.resolver, exact_model=sc.exact_model, max_iterations=12)
        self.params = ParamStore(1.0, None, params)  # (the mass is the gain check's: not read here)
        n = self.layer_class.size
        self.action_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        high = observation_bounds(n)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self._high = high
        self._renderer: Any = None
        self.plant: Plant | None = None

    # ------------------------------------------------------------------ tasks
    def _start_task(self) -> None:
        """A task's state at reset (drawn from ``self.np_random`` after the episode's trial)."""

    def reference(self, t: float) -> ReferenceSample:
        raise NotImplementedError

    def _progress(self, position: Vec3) -> tuple[int, bool]:
        """(waypoints reached in this step, task complete) after a step."""
        return 0, False

    def _scene_reference(self) -> dict:
        return {}

    # ------------------------------------------------------------- the loop
    def _truth(self) -> VehicleState:
        s = self.plant.state  # type: ignore[union-attr]  # reset() made it
        return VehicleState(s.position, s.velocity, quat_to_rot(s.quaternion), s.angular_velocity)

    def _observed(self, truth: VehicleState) -> VehicleState:
        return truth if self.sensors is None else self.sensors.vehicle_state(self.t, truth)

    def _observation(self, state: VehicleState, ref: ReferenceSample) -> np.ndarray:
        return observation_vector(
            state.position,
            state.velocity,
            state.R,
            state.angular_velocity,
            ref.position,
            ref.velocity,
            self._last_action,
            self._high,
        )

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """``options``: ``{"trial": i}`` flies trial ``i`` of the spec (a draw from an info, again)."""
        super().reset(seed=seed)
        options = options or {}
        ep = self.randomisation.draw(self.np_random, options.get("trial"))
        s = self.episode = ep
        cfg = s.setup.plant
        cfg.dt, cfg.ground, cfg.ideal_actuators = self.plant_dt, False, self.ideal_actuators
        self.plant = Plant(s.setup.truth, cfg, s.setup.initial_state)
        trim = trim_command(s.setup.belief, self.resolver.exact_model)
        self.plant.actuators.reset(trim.rotor_speeds, trim.servo_angle)
        self.sensors = None
        if s.setup.estimator == "ekf":
            self.sensors = OnSensors(s.setup.noise, s.setup.sensor_seed, settle_s=self.ekf_settle_s)
            self.sensors.start(self.plant)
        self.layer: ActionLayer = self.layer_class(
            s.setup.belief, s.setup.gains, self.resolver, self.params, self.scales
        )
        self.t, self.k = 0.0, 0
        self._start_task()
        truth = self._truth()
        self.state = self._observed(truth)
        self.layer.reset(self.state)
        self._last_action = self.layer.hold(self.reference(0.0).position)
        self.path = [truth.position]
        info = {
            "trial": ep.trial,
            "draw": ep.values,
            "campaign": self.randomisation.campaign_json,
            "skipped_trials": list(ep.skipped),
        }
        return self._observation(self.state, self.reference(0.0)), info

    def step(self, action):
        if self.plant is None:
            raise RuntimeError("step() before reset()")
        a = np.asarray(action, dtype=np.float64).reshape(self.action_space.shape)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"the action must be finite, got {action!r}")
        a = np.clip(a, -1.0, 1.0)
        cmd = self.layer.command(a, self.state, self.Tc)
        plant, sensors, t0, dt = self.plant, self.sensors, self.t, self.plant_dt
        for j in range(self.sub):
            if sensors is not None:
                sensors.feed(plant, t0 + j * dt)
            plant.step(cmd)
        self.k += 1
        self.t = t = self.k * self.Tc
        truth = self._truth()
        self.path.append(truth.position)
        ref = self.reference(t)
        reached, done = self._progress(truth.position)
        ref = self.reference(t) if reached else ref
        e_x, e_v, tilt, wn, code = step_outcome(
            truth.position,
            truth.velocity,
            truth.R,
            truth.angular_velocity,
            ref.position,
            ref.velocity,
            self.lost_tilt,
            self.lost_error_m,
        )
        lost = lost_message(code, t, tilt, e_x, self.lost_tilt, self.lost_error_m)
        terms = dict(
            zip(
                TERMS,
                step_terms(
                    self._weights,
                    self.Tc,
                    e_x,
                    e_v,
                    tilt,
                    wn,
                    code,
                    action_change(a, self._last_action),
                    reached,
                    self.lost_error_m,
                ),  # fmt: skip
            )
        )
        self._last_action = a.astype(np.float32)
        self.state = self._observed(truth) if not lost else truth
        obs = self._observation(self.state, ref)
        terminated = bool(lost) or done
        truncated = not terminated and t >= self.episode_s - 1e-9
        info: dict[str, Any] = {
            "t": t,
            "trial": self.episode.trial,
            "reward_terms": terms,
            "position_error_m": e_x,
            "lost": lost,
        }
        if self.sensors is not None and self.sensors.errors:
            _, info["estimator_attitude_error_rad"], info["estimator_position_error_m"] = self.sensors.errors[-1]
        return obs, float(sum(terms.values())), terminated, truncated, info

    def copy_for_vector(self) -> "TriRotorEnv":
        """Another vehicle of the same options for a vector environment (:mod:`trisitl.rl.vector`):
        the parsed spec, weights and parameters shared (read only), its own generator and episode."""
        other = copy.copy(self)
        other._np_random, other._np_random_seed = None, None
        other.plant, other._renderer = None, None
        return other

    def hold_action(self) -> np.ndarray:
        """The action that asks the current layer for a hover at the reference's start (after reset)."""
        return self.layer.hold(self.reference(0.0).position)

    # ------------------------------------------------------------- rendering
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self.plant is None:
            raise RuntimeError("render() before reset()")
        from trisitl.rl.render import Renderer, Scene

        if self._renderer is None:
            self._renderer = Renderer()
        af = self.episode.setup.truth
        act = self.plant.actuators
        scene = Scene(
            t=self.t,
            path=np.array(self.path),
            R=np.array(self.plant.R),
            rotor_speeds=act.rotor_speeds,
            servo_angle=act.alpha,
            l1=af.l1,
            l2=af.l2,
            l3=af.l3,
            c_T=af.c_T,
            target=np.array(self.reference(self.t).position),
            title=f"trisitl/{self.spec_id()} ({self.control_mode})",
            **self._scene_reference(),
        )
        return self._renderer.frame(scene)

    def spec_id(self) -> str:
        return self.spec.id.split("/", 1)[-1] if self.spec is not None else self.task

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class HoverEnv(TriRotorEnv):
    """Hold the origin (the paper's section 4.1) for 10 s."""

    task = "hover"

    def _start_task(self) -> None:
        self._hold = HoldReference()

    def reference(self, t: float) -> ReferenceSample:
        return self._hold.sample(t)


class WaypointEnv(TriRotorEnv):
    """Reach ``waypoints`` points in turn, drawn per episode within ``+-extent_m`` (north, east;
    half that down) of the origin; a waypoint counts as reached within ``acceptance_m``. The
    episode ends when the last is reached, or after 30 s."""

    task = "waypoint"
    default_episode_s = 30.0
    default_lost_error_m = 10.0

    def __init__(self, *args, waypoints: int = 4, extent_m: float = 3.0, acceptance_m: float = 0.3, **kwargs):
        if not (isinstance(waypoints, int) and waypoints >= 1):
            raise ValueError(f"waypoints must be an integer >= 1, got {waypoints!r}")
        if not (extent_m > 0.0 and acceptance_m > 0.0):
            raise ValueError("extent_m and acceptance_m must be positive")
        self.n_waypoints, self.extent_m, self.acceptance_m = waypoints, float(extent_m), float(acceptance_m)
        super().__init__(*args, **kwargs)

    def _start_task(self) -> None:
        e = self.extent_m
        self.waypoints = self.np_random.uniform((-e, -e, -0.5 * e), (e, e, 0.5 * e), (self.n_waypoints, 3))
        self.index = 0

    def reference(self, t: float) -> ReferenceSample:
        i = min(self.index, self.n_waypoints - 1)
        return ReferenceSample(cast(Vec3, tuple(float(c) for c in self.waypoints[i])))

    def _progress(self, position: Vec3) -> tuple[int, bool]:
        if self.index < self.n_waypoints and dist3(*position, *self.waypoints[self.index]) < self.acceptance_m:
            self.index += 1
            return 1, self.index == self.n_waypoints
        return 0, False

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        info["waypoint"] = self.index
        return obs, reward, terminated, truncated, info

    def _scene_reference(self) -> dict:
        return {"waypoints": self.waypoints, "waypoint_index": self.index}


class TrackPaperTrajectoryEnv(TriRotorEnv):
    """Track the paper's section 4.2 trajectory (its corners saturated at 2 m/s^2) for 40 s."""

    task = "track"
    scenario_kind = "paper_trajectory"
    default_episode_s = 40.0

    def _start_task(self) -> None:
        self._ref = paper_reference(sample_period=self.Tc)

    def reference(self, t: float) -> ReferenceSample:
        return self._ref.sample(t)

    def _scene_reference(self) -> dict:
        ts = np.arange(0.0, self.episode_s + 1e-9, 0.25)
        return {"reference": np.array([self._ref.sample(float(t)).position for t in ts])}
