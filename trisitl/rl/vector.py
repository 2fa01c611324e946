"""Many tri-rotors stepped in one call: the native vector environments (docs/rl.md, "Many vehicles at once").

``gymnasium.make_vec("trisitl/Hover-v0", num_envs=N)`` (``vectorization_mode="vector_entry_point"``,
the default for these ids) makes a :class:`TriRotorVectorEnv`: N vehicles of the same task and
options, each with its own episode draw, seed and state, stepped by three compiled kernels a
step (:func:`command_kernel`: every vehicle's action layer; :func:`plants_kernel`: the plant steps
of a control period; :func:`outcome_kernel`: the observation, the reward and the end of every
episode). The kernels call the functions the single environment's step calls (the controller and
resolver, the setpoint tracker, the body-rate integration, the plant, :mod:`trisitl.rl.rewards`),
so vehicle ``i`` of ``make_vec(..., num_envs=N)`` reset with ``seed`` flies the flight of
``gymnasium.make(...)`` reset with ``seed + i``, to the bit, autoresets included
(tests/test_rl_vector.py).

An episode starts as the single environment starts it: vehicle ``i``'s own
:class:`~trisitl.rl.envs.TriRotorEnv` draws the trial, builds the plant, the controller and the
layer, and gives the first observation and the reset's ``info``; then its plant, controller and
layer state become rows of the batch. Autoreset follows Gymnasium 1.x (``autoreset_mode``:
``NextStep``, the default, ``SameStep`` or ``Disabled``). The observation is the truth: the EKF
is not a batch kernel, so ``observation="ekf"`` is refused here (the single environment has it).
A vehicle with a wind field (turbulence, gusts) or a battery has those moved in Python between
its plant steps, as the single plant moves them.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from trisitl.rl.action_layers import from_unit, position_setpoint
from trisitl.rl.envs import HoverEnv, TrackPaperTrajectoryEnv, TriRotorEnv, WaypointEnv
from trisitl.rl.observation import OBSERVATION_SIZE, clipped, observation_row
from trisitl.rl.rewards import TERMS, action_change, dist3, lost_message, step_outcome, step_terms, weight_tuple
from trisitl_foundation.compiled import COMPILED, kernel, matrix
from trisitl_foundation.rotations import quat_to_rot, rot_from_euler

from autopilot.control.controller import attitude_step, control_step
from autopilot.control.layout import OUTPUT_SIZE, ROTOR_SPEEDS, SERVO_ANGLE
from autopilot.control.layout import PARAM_SIZE as CONTROL_PARAMS
from autopilot.control.layout import STATE_SIZE as CONTROL_STATE
from autopilot.motion_planning.body_rates import integrate_body_rates
from autopilot.motion_planning.setpoint_tracker import tracker_step
from sitl_plant.dynamics import plant_step
from sitl_plant.layout import OMEGA, POS, QUAT, VEL
from sitl_plant.layout import PARAM_SIZE as PLANT_PARAMS
from sitl_plant.layout import STATE_SIZE as PLANT_STATE

MODES = ("motors", "rates", "attitude", "position", "velocity")  # the kernels' mode numbers, in order
ZERO = (0.0, 0.0, 0.0)
MIN_BLOCK = 1024  # vehicles: fewer a thread cost more in handing them over than the thread saves (256: no gain)


@kernel
def command_kernel(mode, A, active, PS, CS, CP, CO, TR, lim, RA, ML, scales, dt, C):
    """Every active vehicle's action ``A[k]`` through its layer into the plant command ``C[k]``
    (rotor speeds 1-3 in rpm, tail angle in rad), as the single environment's layer makes it.
    ``scales``: position_range, velocity_max, rate_max, tilt_max, the layer's origin (3), its yaw,
    MPC_TILTMAX_AIR (rad). Rows: ``TR`` the setpoint tracker's (p, v, a), ``RA`` the integrated
    body-rate attitude (row-major), ``ML`` the believed rotor speed range and servo limit."""
    for k in range(len(A)):
        if not active[k]:
            continue
        a = A[k]
        if mode == 0:  # motors
            lo, hi = ML[k][0], ML[k][1]
            C[k][0] = from_unit(a[0], lo, hi)
            C[k][1] = from_unit(a[1], lo, hi)
            C[k][2] = from_unit(a[2], lo, hi)
            C[k][3] = a[3] * ML[k][2]
            continue
        S = PS[k]
        x = (S[POS], S[POS + 1], S[POS + 2])
        v = (S[VEL], S[VEL + 1], S[VEL + 2])
        R = quat_to_rot((S[QUAT], S[QUAT + 1], S[QUAT + 2], S[QUAT + 3]))
        w = (S[OMEGA], S[OMEGA + 1], S[OMEGA + 2])
        cs, cp, co = CS[k], CP[k], CO[k]
        if mode >= 3:  # position, velocity: the setpoint tracker, then the whole controller
            T = TR[k]
            p0, v0, a0 = (T[0], T[1], T[2]), (T[3], T[4], T[5]), (T[6], T[7], T[8])
            if mode == 3:
                sp = position_setpoint(a, (scales[4], scales[5], scales[6]), scales[0])
                _, p1, v1, a1 = tracker_step(lim, p0, v0, a0, dt, True, sp, False, ZERO, False, ZERO, 0.0)
            else:
                s = scales[1]
                vs = (a[0] * s, a[1] * s, a[2] * s)
                _, p1, v1, a1 = tracker_step(lim, p0, v0, a0, dt, False, ZERO, True, vs, False, ZERO, 0.0)
            for j in range(3):
                T[j], T[3 + j], T[6 + j] = p1[j], v1[j], a1[j]
            control_step(cs, cp, co, x, v, R, w, p1, v1, a1, scales[7], dt, False)
        else:  # rates, attitude: the attitude controller on the setpoint's attitude
            thrust = from_unit(a[0], 0.0, 1.0)
            if mode == 2:
                t = scales[3]
                R_d = rot_from_euler(a[1] * t, a[2] * t, a[3] * math.pi)
                omega_d = ZERO
            else:
                r = scales[2]
                Q = RA[k]
                R_prev = ((Q[0], Q[1], Q[2]), (Q[3], Q[4], Q[5]), (Q[6], Q[7], Q[8]))
                R_d, omega_d = integrate_body_rates(R_prev, R, (a[1] * r, a[2] * r, a[3] * r), dt, scales[8])
            for i in range(3):
                for j in range(3):
                    RA[k][3 * i + j] = R_d[i][j]
            attitude_step(cs, cp, co, R, w, R_d, omega_d, thrust, False)
        C[k][0], C[k][1], C[k][2] = co[ROTOR_SPEEDS], co[ROTOR_SPEEDS + 1], co[ROTOR_SPEEDS + 2]
        C[k][3] = co[SERVO_ANGLE]


@kernel
def plants_kernel(PS, PP, C, active, sub):
    """``sub`` plant steps of every active vehicle toward its command ``C[k]``."""
    for k in range(len(PS)):
        if active[k]:
            c = C[k]
            for _ in range(sub):
                plant_step(PS[k], PP[k], c[0], c[1], c[2], c[3])


@kernel
def outcome_kernel(
    waypoint_task, active, PS, steps, Tc, refs, WP, WI, acceptance, lost_tilt, lost_error, weights, A, LA, OBS, TM, OUT
):
    """After the plant steps, every active vehicle's step count, task progress, reward terms
    ``TM[k]`` (in TERMS' order), observation ``OBS[k]`` (before its clipping) and previous action
    ``LA[k]`` (the action, rounded to float32). ``OUT[k]``: t, the reward, why control is lost
    (rewards.step_outcome's code), the position error, the tilt, the task complete (1.0), the
    waypoints reached. The reference: row ``steps[k]`` of ``refs`` (position, velocity,
    acceleration, yaw a control step), or with ``waypoint_task`` the vehicle's waypoint ``WI[k]``
    of ``WP[k]``."""
    for k in range(len(PS)):
        if not active[k]:
            continue
        S = PS[k]
        steps[k] += 1
        t = steps[k] * Tc
        x = (S[POS], S[POS + 1], S[POS + 2])
        v = (S[VEL], S[VEL + 1], S[VEL + 2])
        R = quat_to_rot((S[QUAT], S[QUAT + 1], S[QUAT + 2], S[QUAT + 3]))
        w = (S[OMEGA], S[OMEGA + 1], S[OMEGA + 2])
        reached, complete = 0, False
        if waypoint_task:
            i = WI[k]
            n = len(WP[k]) // 3
            if i < n and dist3(x[0], x[1], x[2], WP[k][3 * i], WP[k][3 * i + 1], WP[k][3 * i + 2]) < acceptance:
                i += 1
                reached, complete = 1, i == n
                WI[k] = i
            j = 3 * (i if i < n else n - 1)
            ref_x = (WP[k][j], WP[k][j + 1], WP[k][j + 2])
            ref_v = ZERO
        else:
            r = refs[steps[k] if steps[k] < len(refs) else len(refs) - 1]
            ref_x, ref_v = (r[0], r[1], r[2]), (r[3], r[4], r[5])
        e_x, e_v, tilt, wn, code = step_outcome(x, v, R, w, ref_x, ref_v, lost_tilt, lost_error)
        terms = step_terms(weights, Tc, e_x, e_v, tilt, wn, code, action_change(A[k], LA[k]), reached, lost_error)
        total = 0.0
        for j in range(len(terms)):
            TM[k][j] = terms[j]
            total += terms[j]
        la = LA[k]
        for j in range(len(la)):
            la[j] = A[k][j]  # (a float32 row: rounded as astype(float32) rounds)
        observation_row(OBS[k], x, v, R, w, ref_x, ref_v, la)
        out = OUT[k]
        out[0], out[1], out[2], out[3], out[4] = t, total, code, e_x, tilt
        out[5] = 1.0 if complete else 0.0
        out[6] = WI[k]


COMMAND, PLANTS, OUTCOME = 1, 2, 4  # vector_step's phases
ALL_PHASES = COMMAND | PLANTS | OUTCOME


@kernel
def vector_step(
    phases, mode, waypoint_task, A, active, PS, PP, CS, CP, CO, TR, lim, RA, ML, scales, Tc, C, sub, steps, refs, WP,
    WI, limits, weights, LA, OBS, TM, OUT,
):  # fmt: skip
    """A control period of every active vehicle in one call: the ``phases`` asked (a sum of
    COMMAND, PLANTS, OUTCOME): :func:`command_kernel`, :func:`plants_kernel` (``sub`` steps),
    :func:`outcome_kernel`. ``limits``: the waypoint acceptance (m), the lost tilt (rad) and the
    lost position error (m)."""
    if phases & COMMAND:
        command_kernel(mode, A, active, PS, CS, CP, CO, TR, lim, RA, ML, scales, Tc, C)
    if phases & PLANTS:
        plants_kernel(PS, PP, C, active, sub)
    if phases & OUTCOME:
        outcome_kernel(
            waypoint_task, active, PS, steps, Tc, refs, WP, WI, limits[0], limits[1], limits[2], weights, A, LA, OBS,
            TM, OUT,
        )  # fmt: skip


class TriRotorVectorEnv(VectorEnv):
    """``num_envs`` vehicles of one task (``task``: a :class:`~trisitl.rl.envs.TriRotorEnv` subclass)
    with the single environment's options (``**options``), stepped together. ``autoreset_mode``:
    an :class:`~gymnasium.vector.AutoresetMode` or its value ("NextStep", "SameStep", "Disabled")."""

    task: type[TriRotorEnv] = TriRotorEnv

    def __init__(
        self,
        num_envs: int = 1,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        threads: int | None = None,
        **options,
    ):
        if not (isinstance(num_envs, (int, np.integer)) and num_envs >= 1):
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if options.get("observation") == "ekf":
            raise ValueError(
                "observation='ekf' is not available in the vector environment (the EKF is not a batch kernel): "
                "use gymnasium.make_vec(..., vectorization_mode='sync') over the single environment"
            )
        if options.get("render_mode") is not None:
            raise ValueError("the vector environment draws no frames: render a single environment (render_mode=None)")
        options.pop("max_episode_steps", None)  # (make_vec passes the spec's; the episode length is episode_s)
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        if threads is not None and not (isinstance(threads, (int, np.integer)) and threads >= 1):
            raise ValueError(f"threads must be an integer >= 1 or None, got {threads!r}")
        self.metadata = {"autoreset_mode": self.autoreset_mode, "render_modes": []}
        self.render_mode = None
        self.num_envs = N = int(num_envs)
        first = self.task(**options)
        # the vehicles' single environments: one spec parsed, copied (each its own generator and episode)
        self.envs: list[TriRotorEnv] = [first] + [first.copy_for_vector() for _ in range(N - 1)]
        self.single_action_space = first.action_space
        self.single_observation_space = first.observation_space
        self.action_space = batch_space(first.action_space, N)
        self.observation_space = batch_space(first.observation_space, N)
        self.mode = MODES.index(first.control_mode)
        self.n_action = int(first.layer_class.size)
        self.Tc, self.sub = first.Tc, first.sub
        self.waypoint_task = isinstance(first, WaypointEnv)
        self._high = first._high.astype(np.float64)
        self._weights = weight_tuple(first.weights)
        self._scales: tuple = ()  # the layer's scales, origin, yaw and MPC_TILTMAX_AIR, set by the first reset
        self._lim: tuple = (5.0, 2.0, 1.0, 2.0, 2.0, 8.0)  # the tracker's limits, set by the first reset's layer
        n_wp = getattr(first, "n_waypoints", 1)
        self.PS, self.PP = matrix(N, PLANT_STATE), matrix(N, PLANT_PARAMS)
        self.CS, self.CP, self.CO = matrix(N, CONTROL_STATE), matrix(N, CONTROL_PARAMS), matrix(N, OUTPUT_SIZE)
        self.TR, self.RA, self.ML, self.C = matrix(N, 9), matrix(N, 9), matrix(N, 3), matrix(N, 4)
        self.WP = matrix(N, 3 * n_wp)
        self.LA = np.zeros((N, self.n_action), np.float32)
        self.TM = matrix(N, len(TERMS))
        self.OUT = matrix(N, 7)
        self.OBS = matrix(N, OBSERVATION_SIZE + self.n_action)
        self.steps = np.zeros(N, np.int64) if COMPILED else [0] * N
        self.WI = np.zeros(N, np.int64) if COMPILED else [0] * N
        self._refs: Any = None
        self._packed: dict[tuple, np.ndarray] = {}
        self._python: list[int] = []  # vehicles whose wind field or battery moves in Python
        self._autoreset = np.zeros(N, dtype=bool)
        self._trial = np.zeros(N, dtype=np.int64)
        self._obs = np.zeros((N, OBSERVATION_SIZE + self.n_action), np.float32)
        # the vehicles cut into one block a thread (the kernels release the GIL): blocks of at least
        # MIN_BLOCK vehicles, one a core this process may use unless ``threads`` says
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        n_blocks = max(1, min(threads or cores, N // MIN_BLOCK)) if COMPILED else 1
        self.threads = n_blocks
        edges = np.linspace(0, N, n_blocks + 1).astype(int)
        self._blocks = [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]
        self._pool = ThreadPoolExecutor(n_blocks, thread_name_prefix="trisitl-vector") if n_blocks > 1 else None

    # ------------------------------------------------------------- episodes
    def _start(self, k: int, seed: int | None, options: dict | None) -> tuple[np.ndarray, dict]:
        """Vehicle ``k``'s new episode: its single environment's reset, its state moved into the rows."""
        env = self.envs[k]
        obs, info = env.reset(seed=seed, options=options)
        if env.sensors is not None:  # (the spec's [sensors] estimator, drawn or fixed)
            raise ValueError(
                f"trial {env.episode.trial} flies the EKF (the spec's sensors.estimator): the vector environment "
                "observes the truth only"
            )
        self._trial[k] = env.episode.trial
        plant = env.plant
        assert plant is not None
        plant.bind(self.PS[k], self.PP[k])
        layer = env.layer
        controller = getattr(layer, "controller", None)
        if controller is not None:
            controller.bind(self.CS[k], self.CP[k], self.CO[k])
        tracker = getattr(layer, "tracker", None)
        if tracker is not None:
            for j, c in enumerate((*tracker.p, *tracker.v, *tracker.a)):
                self.TR[k][j] = c
            self._lim = tracker.limits
        attitude = getattr(layer, "attitude", None)
        if attitude is not None:
            for j, c in enumerate(c for row in attitude.R_d for c in row):
                self.RA[k][j] = c
        sc, o = layer.scales, layer.origin
        self._scales = (
            sc.position_range, sc.velocity_max, sc.rate_max, sc.tilt_max, o[0], o[1], o[2], layer.yaw,
            math.radians(float(env.params["MPC_TILTMAX_AIR"])),
        )  # fmt: skip
        act = layer.af.actuators
        self.ML[k][0], self.ML[k][1], self.ML[k][2] = act.rotor_speed_min, act.rotor_speed_max, act.servo_angle_max
        if self.waypoint_task:
            for j, c in enumerate(np.asarray(env.waypoints, dtype=np.float64).ravel()):  # type: ignore[attr-defined]  # a WaypointEnv
                self.WP[k][j] = float(c)
        self.WI[k] = 0
        self.steps[k] = 0
        self.LA[k] = env._last_action
        if self._refs is None and not self.waypoint_task:
            self._refs = self._reference_table(env)
        in_python = plant._wind_field is not None or plant.battery is not None
        if in_python and k not in self._python:
            self._python.append(k)
        elif not in_python and k in self._python:
            self._python.remove(k)
        return obs, info

    def _reference_table(self, env: TriRotorEnv):
        """The task's reference at every control step of an episode (the same for every vehicle:
        Hover-v0's point, the paper's trajectory)."""
        n = int(math.ceil(env.episode_s / self.Tc - 1e-9)) + 2
        refs = matrix(n, 10)
        for i in range(n):
            r = env.reference(i * self.Tc)
            for j, c in enumerate((*r.position, *r.velocity, *r.acceleration, r.yaw)):
                refs[i][j] = float(c)
        return refs

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Every vehicle's new episode (``seed``: an int seeds vehicle ``i`` with ``seed + i``, or a
        list of one seed a vehicle); ``options["reset_mask"]`` resets only the vehicles it marks,
        the others keep flying (what ``autoreset_mode="Disabled"`` asks of a caller)."""
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        N = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * N
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(N)]
        else:
            seeds = list(seed)
            if len(seeds) != N:
                raise ValueError(f"reset: {len(seeds)} seeds for {N} vehicles")
        which = np.ones(N, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if which.shape != (N,):
            raise ValueError(f"reset_mask must be {N} booleans, got shape {which.shape}")
        infos: dict[str, Any] = {}
        for k in np.flatnonzero(which):
            self._obs[k], info = self._start(int(k), seeds[k], options or None)
            infos = self._add_info(infos, info, int(k))
        self._autoreset[which] = False
        return self._obs.copy(), infos

    # ------------------------------------------------------------------ step
    def step(self, actions):
        N, n = self.num_envs, self.n_action
        A = np.asarray(actions, dtype=np.float64)
        if A.shape != (N, n):
            A = A.reshape(N, n)
        infos: dict[str, Any] = {}
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            active = ~self._autoreset
            for k in np.flatnonzero(self._autoreset):
                self._obs[k], info = self._start(int(k), None, None)
                infos = self._add_info(infos, info, int(k))
        else:
            if self.autoreset_mode == AutoresetMode.DISABLED and self._autoreset.any():
                raise ValueError(
                    f"vehicles {np.flatnonzero(self._autoreset).tolist()} ended their episodes: "
                    "reset them (options={'reset_mask': ...}) before stepping (autoreset_mode Disabled)"
                )
            active = np.ones(N, dtype=bool)
        bad = active & ~np.all(np.isfinite(A), axis=1)
        if bad.any():
            raise ValueError(f"the actions must be finite: vehicles {np.flatnonzero(bad).tolist()} are not")
        A = np.clip(A, -1.0, 1.0)
        if self._refs is None and not self.waypoint_task:
            raise RuntimeError("step() before reset()")
        self._kernels(A, active)
        out = np.asarray(self.OUT)
        obs = clipped(np.asarray(self.OBS), self._high)
        self._obs[active] = obs[active]
        t = out[:, 0]
        code = out[:, 2].astype(np.int64)
        rewards = np.where(active, out[:, 1], 0.0)
        complete = out[:, 5] != 0.0
        terminated = active & ((code != 0) | complete)
        truncated = active & ~terminated & (t >= self.envs[0].episode_s - 1e-9)
        ended = terminated | truncated
        if self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            # the ended episodes' last observation and info under final_obs and final_info, the new
            # episodes' reset info where their step's would be (as SyncVectorEnv gathers them)
            done = np.flatnonzero(ended)
            last = self._step_infos({}, active, out, code)
            final_obs = np.full(N, None, dtype=object)
            final_info: dict[str, Any] = {}
            for k in done:
                final_obs[k] = self._obs[k].copy()
                final_info = self._add_info(final_info, self._one_info(last, int(k)), int(k))
            infos = self._step_infos(infos, active & ~ended, out, code)
            infos["final_obs"], infos["_final_obs"] = final_obs, ended.copy()
            infos["final_info"], infos["_final_info"] = final_info, ended.copy()
            for k in done:
                self._obs[k], info = self._start(int(k), None, None)
                infos = self._add_info(infos, info, int(k))
        else:
            infos = self._step_infos(infos, active, out, code)
            if self.autoreset_mode != AutoresetMode.SAME_STEP:
                self._autoreset = ended
        return self._obs.copy(), rewards, terminated, truncated, infos

    def _kernels(self, A, active) -> None:
        e = self.envs[0]
        refs = self._refs if self._refs is not None else self.WP  # (the waypoint task reads WP)
        limits = self._pack((getattr(e, "acceptance_m", 0.0), e.lost_tilt, e.lost_error_m))
        lim, scales, weights = self._pack(self._lim), self._pack(self._scales), self._pack(self._weights)
        N = self.num_envs

        def block(lo: int, hi: int, phases: int = ALL_PHASES, sub: int = self.sub) -> None:
            def r(x):  # the block's rows (all of them as they are: interpreted lists sliced would be copies)
                return x if (lo, hi) == (0, N) else x[lo:hi]

            vector_step(
                phases, self.mode, self.waypoint_task, r(A), r(active), r(self.PS), r(self.PP), r(self.CS),
                r(self.CP), r(self.CO), r(self.TR), lim, r(self.RA), r(self.ML), scales, self.Tc, r(self.C), sub,
                r(self.steps), refs, r(self.WP), r(self.WI), limits, weights, r(self.LA), r(self.OBS), r(self.TM),
                r(self.OUT),
            )  # fmt: skip

        if self._python:  # a wind field or a battery moved in Python around each plant step, as Plant.step moves them
            block(0, N, COMMAND)
            plants = [self.envs[k].plant for k in self._python]
            for _ in range(self.sub):
                for k, p in zip(self._python, plants):
                    if active[k] and p._wind_field is not None:  # type: ignore[union-attr]
                        p.move_wind()  # type: ignore[union-attr]
                block(0, N, PLANTS, 1)
                for k, p in zip(self._python, plants):
                    if active[k] and p.battery is not None:  # type: ignore[union-attr]
                        p.drain_battery()  # type: ignore[union-attr]
            block(0, N, OUTCOME)
        elif self._pool is None:
            block(0, N)
        else:
            for f in [self._pool.submit(block, lo, hi) for lo, hi in self._blocks]:
                f.result()

    def _pack(self, values: tuple):
        """A tuple of floats as a kernel takes it cheaply: an array when compiled (kept per tuple)."""
        if not COMPILED:
            return values
        arr = self._packed.get(values)
        if arr is None:
            arr = self._packed[values] = np.array(values, dtype=np.float64)
        return arr

    def _step_infos(self, infos: dict, active: np.ndarray, out: np.ndarray, code: np.ndarray) -> dict:
        """The step's ``info`` of every stepped vehicle as SyncVectorEnv gathers the single
        environment's: each key an array, ``_key`` the vehicles that have it."""

        every = bool(active.all())

        def put(d: dict, key: str, values: np.ndarray, empty) -> None:
            if every and key not in d:  # (every vehicle stepped: the values as they are)
                d[key], d["_" + key] = values, active.copy()
            elif key in d:
                arr = d[key]
                arr[active] = values[active]
                d["_" + key] = d["_" + key] | active
            else:
                arr = (
                    np.full(len(active), empty, dtype=values.dtype) if values.dtype == object else np.zeros_like(values)
                )
                arr[active] = values[active]
                d[key], d["_" + key] = arr, active.copy()

        N = self.num_envs
        if not active.any():
            return infos
        put(infos, "t", out[:, 0].copy(), 0.0)
        put(infos, "trial", self._trial.copy(), 0)
        terms = infos.get("reward_terms", {})
        TM = np.asarray(self.TM)
        for j, name in enumerate(TERMS):
            put(terms, name, TM[:, j].copy(), 0.0)
        infos["reward_terms"], infos["_reward_terms"] = terms, active.copy()
        put(infos, "position_error_m", out[:, 3].copy(), 0.0)
        lost = np.full(N, "", dtype=object)
        e = self.envs[0]
        for k in np.flatnonzero(active & (code != 0)):
            lost[k] = lost_message(
                int(code[k]), float(out[k, 0]), float(out[k, 4]), float(out[k, 3]), e.lost_tilt, e.lost_error_m
            )
        put(infos, "lost", lost, None)
        if self.waypoint_task:
            put(infos, "waypoint", out[:, 6].astype(np.int64), 0)
        return infos

    def _one_info(self, infos: dict, k: int) -> dict:
        """Vehicle ``k``'s step info out of the batch's (SameStep's ``final_info``)."""
        one: dict[str, Any] = {}
        for key, value in infos.items():
            if key.startswith("_"):
                continue
            if isinstance(value, dict):
                one[key] = self._one_info(value, k)
            elif infos.get("_" + key) is not None and infos["_" + key][k]:
                item = value[k]
                one[key] = item.item() if isinstance(item, np.generic) else item
        return one

    def close_extras(self, **kwargs) -> None:
        if self._pool is not None:
            self._pool.shutdown()
        for env in self.envs:
            env.close()


class HoverVectorEnv(TriRotorVectorEnv):
    task = HoverEnv


class WaypointVectorEnv(TriRotorVectorEnv):
    task = WaypointEnv


class TrackPaperTrajectoryVectorEnv(TriRotorVectorEnv):
    task = TrackPaperTrajectoryEnv


__all__ = ["HoverVectorEnv", "TrackPaperTrajectoryVectorEnv", "TriRotorVectorEnv", "WaypointVectorEnv"]
