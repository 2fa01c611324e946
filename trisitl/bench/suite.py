"""The benchmark suite behind ``trisitl bench [--json FILE] [--quick]``.

Every measurement is a function that returns a dict; :func:`run_suite` runs
them all in one process (RotorPy, the reference, included: see
:mod:`trisitl.bench.rotorpy_reference`) and returns one flat dict whose keys are
:data:`REQUIRED_KEYS` (plus :data:`EXTRA_KEYS`, ``machine``, ``details``,
``goals``, ``null_reasons``). ``--quick`` makes fewer calls and shorter runs,
with the same keys. Speed is reported, never asserted: the goals of the
benchmarks issue are printed as met / not met and the exit status is 0
unless a measurement could not be made at all.

    python -m trisitl.bench.suite [--quick] [--json FILE] [--profile N]

What each figure is (docs/performance.md has the numbers and the command):

- ``control_step_us``: median of one ``GeometricController.update`` (position
  controller + attitude controller + closed-form resolver, the default) on
  the states and references of a headless flight of the paper trajectory
  (``trisitl.paper.run_case(af, "trajectory", 1.2)``), timed per call with
  ``time.perf_counter_ns``. ``control_step_newton_us``: the same with the
  Newton resolver.
- ``newton_allocation_us``, ``closed_form_allocation_us``: ``resolve(torque,
  thrust)`` alone over the commands of that flight;
  ``newton_mean_iterations``: mean ``Allocation.iterations`` (warm started, as
  in flight).
- ``plant_realtime_factor``: ``sitl_plant.dynamics.Plant.step`` at its default
  step (0.004 s) with motor lag and servo slew on, hover trim, in the air:
  simulated seconds per wall second.
- ``lockstep_speed_factor``: :func:`trisitl.bench.lockstep_speed.measure`: the two
  processes over UDP, ``--speed max``, default preset (HIL_SENSOR and
  controller at 250 Hz), hovering, the median of three runs (one with
  ``--quick``). ``lockstep_speed_factor_ekf``: the same
  with ``--estimator ekf --sensor-noise default`` (the EKF on the plant's
  noisy sensors instead of the ground truth).
- ``autopilot_step_p50_us`` / ``_p99_us``: an in-process harness with no wire:
  a real ``AutopilotNode`` fed the packed HIL datagrams of a ``PlantCore``;
  the whole work per HIL_SENSOR from parsing the datagram to the end of the
  step (estimator, flight controller, answer, telemetry, GCS poll).
  ``autopilot_answer_p50_us`` / ``_p99_us``: from parsing to the
  HIL_ACTUATOR_CONTROLS answer being packed.
- ``headless_speed_factor``: one whole flight stack on the pure plant in one
  process (``trisitl.headless.SimulatedVehicle``, plant and controller at
  250 Hz), armed and flying a takeoff: simulated seconds per wall second of
  20 s of flight (4 s with ``--quick``), the median of three runs (one with
  ``--quick``); ground truth, sensor noise off. ``headless_speed_factor_ekf``:
  the same with ``estimator="ekf", sensor_noise="default"`` (what a campaign
  flies).
- ``wire_round_trip_us``: :func:`trisitl.bench.wire_pingpong.measure`, the reference of the lockstep
  figures: two processes that only exchange HIL_SENSOR and HIL_ACTUATOR_CONTROLS over loopback UDP
  (raw non-blocking sockets polled, plain pymavlink), median round trip; ``wire_ceiling_factor``:
  one 250 Hz step (4 ms) over it, the most a lockstep pair could reach with nothing but the wire.
- ``plant_step_interpreted_us``, ``control_step_interpreted_us``: :func:`trisitl.bench.kernel_cost.per_call`,
  the same kernels' Python source on lists (what ``TRISITL_NO_COMPILE=1`` runs), interleaved in the same
  process with their compiled calls; ``batch_plant_step_us``: 64 plants stepped by one call, per vehicle.
- ``kernel_compile_s``, ``kernel_cache_load_s``: :func:`trisitl.bench.kernel_cost.compile_cost`, a fresh
  process's first plant and control step with an empty machine-code cache (the first run of a fresh
  installation: numba compiles the kernels), then on that cache (every later run); ``details.kernels``
  says where the cache is and the import of numba alone (``--quick``: the cache's load only).
"""

from __future__ import annotations

import argparse
import datetime
import gc
import json
import math
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, cast

from trisitl.bench.rotorpy_reference import ROTORPY_KEYS  # the figures that may be null (with a reason)
from trisitl.bench.vector_env import VECTOR_KEYS

REQUIRED_KEYS = (
    "control_step_us",
    "rotorpy_se3_update_us",
    "newton_allocation_us",
    "closed_form_allocation_us",
    "newton_mean_iterations",
    "plant_realtime_factor",
    "rotorpy_realtime_factor",
    "lockstep_speed_factor",
    "autopilot_step_p50_us",
    "autopilot_step_p99_us",
)
EXTRA_KEYS = (
    "control_step_p99_us",
    "control_step_newton_us",
    "control_step_newton_p99_us",
    "plant_step_us",
    "autopilot_answer_p50_us",
    "autopilot_answer_p99_us",
    "lockstep_speed_factor_ekf",
    "fleet_speed_total_1",
    "fleet_speed_total_2",
    "fleet_speed_total_4",
    "headless_speed_factor",
    "headless_speed_factor_ekf",
    "wire_round_trip_us",
    "wire_ceiling_factor",
    "plant_step_interpreted_us",
    "control_step_interpreted_us",
    "batch_plant_step_us",
    "kernel_compile_s",
    "kernel_cache_load_s",
    *VECTOR_KEYS,
)
UNITS = {
    "control_step_us": "us",
    "control_step_p99_us": "us",
    "control_step_newton_us": "us",
    "control_step_newton_p99_us": "us",
    "rotorpy_se3_update_us": "us",
    "newton_allocation_us": "us",
    "closed_form_allocation_us": "us",
    "newton_mean_iterations": "it",
    "plant_realtime_factor": "x",
    "plant_step_us": "us",
    "rotorpy_realtime_factor": "x",
    "lockstep_speed_factor": "x",
    "autopilot_step_p50_us": "us",
    "autopilot_step_p99_us": "us",
    "autopilot_answer_p50_us": "us",
    "autopilot_answer_p99_us": "us",
    "lockstep_speed_factor_ekf": "x",
    "fleet_speed_total_1": "x",
    "fleet_speed_total_2": "x",
    "fleet_speed_total_4": "x",
    "headless_speed_factor": "x",
    "headless_speed_factor_ekf": "x",
    "wire_round_trip_us": "us",
    "wire_ceiling_factor": "x",
    "plant_step_interpreted_us": "us",
    "control_step_interpreted_us": "us",
    "batch_plant_step_us": "us",
    "kernel_compile_s": "s",
    "kernel_cache_load_s": "s",
    **{k: "us" for k in VECTOR_KEYS},
}

# calls and run lengths: the quick suite (CI smoke test) keeps the keys and shortens everything
SIZES: dict[str, dict[str, Any]] = {
    "full": {
        "calls": 20000,
        "plant_sim_s": 20.0,
        "plant_blocks": 5,
        "rotorpy_record_s": 10.0,
        "rotorpy_plant_s": 4.0,
        "rotorpy_blocks": 3,
        "autopilot_steps": 10000,
        "lockstep_s": 20.0,
        "lockstep_runs": 3,
        "fleet_window_s": 8.0,
        "profile_s": 10.0,
        "headless_s": 20.0,
        "headless_runs": 3,
        "wire_round_trips": 20000,
        "fleet_pairs": (1, 2, 4),
        "compile_afresh": True,
    },
    "quick": {
        "calls": 5000,
        "plant_sim_s": 5.0,
        "plant_blocks": 3,
        "rotorpy_record_s": 1.0,
        "rotorpy_plant_s": 0.5,
        "rotorpy_blocks": 2,
        "autopilot_steps": 1500,
        "lockstep_s": 3.0,
        "lockstep_runs": 1,
        "fleet_window_s": 1.5,
        "profile_s": 0.0,
        "headless_s": 2.0,
        "headless_runs": 1,
        "wire_round_trips": 1500,
        "fleet_pairs": (1,),  # the 2 and 4 pairs' figures are null with the reason (their start-ups: seconds)
        "compile_afresh": False,  # kernel_compile_s null with the reason (a fresh compile: 10 s)
    },
}
QUICK_NOT_MEASURED = {
    **{f"fleet_speed_total_{n}": "--quick flies 1 pair only; trisitl bench flies 2 and 4" for n in (2, 4)},
    "kernel_compile_s": "--quick loads the kernels from their cache only; trisitl bench compiles them afresh",
    **{
        f"vector_env_wall_us_{n}": "--quick steps the vector env on one thread; trisitl bench on its threads too"
        for n in (256, 4096)
    },
    "vector_env_step_us_4096": "--quick steps 1 and 256 vehicles; trisitl bench 4096 too",
}
PLANT_DT_S = 0.004  # PlantConfig's default step (250 Hz)
# SITL instances: the tests take 20..99 and 150..199; these (and their local ports 14580 + N, 18570 + N)
# stay clear of those instances' ports
LOCKSTEP_INSTANCE = 106
HARNESS_INSTANCES = range(100, 105)
REPO = Path(__file__).resolve().parents[2]


# ====================================================================== helpers
def percentile(sorted_values, q: float) -> float:
    """Nearest-rank percentile of an already sorted sequence."""
    i = min(len(sorted_values) - 1, max(0, math.ceil(q * len(sorted_values)) - 1))
    return sorted_values[i]


def summarize_ns(ns: list[int]) -> dict:
    s = sorted(ns)
    return {
        "p50_us": percentile(s, 0.5) / 1e3,
        "p99_us": percentile(s, 0.99) / 1e3,
        "mean_us": sum(s) / len(s) / 1e3,
        "max_us": s[-1] / 1e3,
        "calls": len(s),
    }


def timer_overhead_ns(calls: int = 20000) -> float:
    """Median cost of the timing itself (two perf_counter_ns calls and a store)."""
    pc = time.perf_counter_ns
    out = [0] * calls
    for i in range(calls):
        t0 = pc()
        out[i] = pc() - t0
    out.sort()
    return float(percentile(out, 0.5))


def _dist_version(name: str) -> str | None:
    try:
        from importlib.metadata import version

        return version(name)
    except Exception:
        return None


def machine_info() -> dict:
    cpu = None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = None
    commit = dirty = None
    try:
        commit = (
            subprocess.run(
                ["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=10
            ).stdout.strip()
            or None
        )
        st = subprocess.run(
            ["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        dirty = bool(st.stdout.strip()) if st.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        pass
    return {
        "cpu_model": cpu or platform.processor() or None,
        "cores": os.cpu_count(),
        "usable_cores": usable,
        "platform": platform.platform(),
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "numpy": _dist_version("numpy"),
        "scipy": _dist_version("scipy"),
        "pymavlink": _dist_version("pymavlink"),
        "rotorpy": _dist_version("rotorpy"),
        "trisitl": _dist_version("trisitl"),
        "git_commit": commit,
        "git_dirty": dirty,
        "loadavg_at_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }


# ============================================================ the paper flight
def paper_flight_inputs(airframe):
    """States, references and commands of a headless flight of the paper trajectory.

    Returns ``(inputs, commands, dt)``: ``inputs`` a list of ``(VehicleState,
    ReferenceSample)``, ``commands`` a list of ``(torque, thrust)``, all plain
    Python floats (numpy scalars would slow the scalar code down)."""
    from autopilot.control.controller import ReferenceSample, VehicleState
    from trisitl.paper import CONTROL_RATE_HZ, paper_reference, run_case
    from trisitl_foundation.rotations import rot_from_euler

    log = run_case(airframe, "trajectory", 1.2)
    if log.status != "complete":
        raise RuntimeError(f"paper trajectory flight stopped early: {log.status}")
    yaw = paper_reference().yaw
    P, V, E, W = (log.position.tolist(), log.velocity.tolist(), log.euler.tolist(), log.angular_velocity.tolist())
    RP, RV, RA = log.ref_position.tolist(), log.ref_velocity.tolist(), log.ref_acceleration.tolist()
    inputs = [
        (
            VehicleState(tuple(P[i]), tuple(V[i]), rot_from_euler(*E[i]), tuple(W[i])),
            ReferenceSample(tuple(RP[i]), tuple(RV[i]), tuple(RA[i]), yaw),
        )
        for i in range(len(P))
    ]
    commands = [(tuple(tq), float(f)) for tq, f in zip(log.torque.tolist(), log.thrust.tolist())]
    return inputs, commands, 1.0 / CONTROL_RATE_HZ


# ================================================================ measurements
def bench_control_step(airframe, calls: int, flight=None) -> dict:
    """GeometricController.update per call, closed-form (default) and Newton resolvers."""
    from autopilot.control.controller import Gains, GeometricController, ResolverConfig

    inputs, _, dt = flight or paper_flight_inputs(airframe)
    n = len(inputs)
    out = {}
    for kind in ("closed_form", "newton"):
        ctrl = GeometricController(airframe, Gains(), ResolverConfig(kind=kind))
        update = ctrl.update
        pc = time.perf_counter_ns
        ns = [0] * calls
        for i in range(calls):
            j = i % n
            if j == 0:
                ctrl.reset()  # the flight starts again: no jump in the filters and the integrator
            s, r = inputs[j]
            t0 = pc()
            update(s, r, dt)
            ns[i] = pc() - t0
        out[kind] = summarize_ns(ns)
    return {
        "control_step_us": out["closed_form"]["p50_us"],
        "control_step_p99_us": out["closed_form"]["p99_us"],
        "control_step_newton_us": out["newton"]["p50_us"],
        "control_step_newton_p99_us": out["newton"]["p99_us"],
        "details": {
            "control_step": {
                **out,
                "distinct_inputs": n,
                "dt_s": dt,
                "flight": "trisitl.paper.run_case(af, 'trajectory', 1.2), 60 Hz, 40 s",
                "gains": "Gains() (Table 2)",
            }
        },
    }


def bench_allocation(airframe, calls: int, flight=None) -> dict:
    """The resolver alone over the (torque, thrust) commands of the paper flight."""
    from autopilot.control.allocation import ActuatorLimits, AllocationModel, ClosedFormResolver, NewtonResolver
    from autopilot.control.controller import ResolverConfig

    _, commands, _ = flight or paper_flight_inputs(airframe)
    rc = ResolverConfig()
    model = AllocationModel.from_airframe(airframe, exact=rc.exact_model, thrust=rc.thrust_condition)
    limits = ActuatorLimits.from_airframe(airframe)
    resolvers: dict[str, ClosedFormResolver | NewtonResolver] = {
        "closed_form": ClosedFormResolver(model, limits),
        "newton": NewtonResolver(model, limits, airframe.weight, rc.max_iterations, rc.tolerance),
    }
    n = len(commands)
    out = {}
    iterations = []
    for name, resolver in resolvers.items():
        resolve = resolver.resolve
        pc = time.perf_counter_ns
        ns = [0] * calls
        its = [0] * calls
        for i in range(calls):
            j = i % n
            if j == 0:
                resolver.reset()
            tq, f = commands[j]
            t0 = pc()
            a = resolve(tq, f)
            ns[i] = pc() - t0
            its[i] = a.iterations
        out[name] = summarize_ns(ns)
        if name == "newton":
            iterations = its
    return {
        "closed_form_allocation_us": out["closed_form"]["p50_us"],
        "newton_allocation_us": out["newton"]["p50_us"],
        "newton_mean_iterations": sum(iterations) / len(iterations),
        "details": {
            "allocation": {
                **out,
                "newton_max_iterations": max(iterations),
                "newton_iteration_cap": rc.max_iterations,
                "tolerance": rc.tolerance,
                "distinct_inputs": n,
            }
        },
    }


def bench_plant(airframe, sim_seconds: float, blocks: int, dt: float = PLANT_DT_S) -> dict:
    """Plant.step at ``dt`` with motor dynamics on, hover trim, in the air."""
    from autopilot.control.allocation import AllocationModel, hover_trim
    from sitl_plant.actuators import ActuatorCommand
    from sitl_plant.dynamics import Plant, PlantConfig, RigidBodyState

    trim = hover_trim(AllocationModel.from_airframe(airframe), airframe.weight)
    speeds = cast(tuple[float, float, float], tuple(math.sqrt(f / airframe.c_T) for f in trim[:3]))
    cmd = ActuatorCommand(speeds, trim[3])
    steps = max(1, int(round(sim_seconds / dt)))
    factors = []
    drift = 0.0
    for _ in range(blocks):
        plant = Plant(
            airframe,
            PlantConfig(dt=dt, ideal_actuators=False, ground=False),
            RigidBodyState(position=(0.0, 0.0, -10.0)),
        )
        plant.actuators.reset(speeds, trim[3])
        step = plant.step
        t0 = time.perf_counter()
        for _ in range(steps):
            step(cmd)
        wall = time.perf_counter() - t0
        factors.append(steps * dt / wall)
        p = plant.state.position
        if not all(math.isfinite(c) for c in p):
            raise RuntimeError("plant state went non-finite at hover trim")
        # at the trim the torque is zero but the thrust is tilted by the tail (lateral force f1 sin a), so the
        # vehicle drifts sideways at about 0.27 m/s^2 while its altitude and attitude stay put
        drift = max(drift, abs(p[2] + 10.0))
    factors.sort()
    f = factors[len(factors) // 2]
    return {
        "plant_realtime_factor": f,
        "plant_step_us": dt / f * 1e6,
        "details": {
            "plant": {
                "dt_s": dt,
                "steps_per_block": steps,
                "blocks": blocks,
                "realtime_factors": factors,
                "altitude_drift_m": drift,
                "config": "PlantConfig(dt=0.004, ideal_actuators=False, ground=False)",
            }
        },
    }


def bench_rotorpy(sizes: dict, dt: float = PLANT_DT_S) -> dict:
    from trisitl.bench import rotorpy_reference

    r = rotorpy_reference.measure(
        calls=sizes["calls"],
        record_seconds=sizes["rotorpy_record_s"],
        plant_seconds=sizes["rotorpy_plant_s"],
        dt=dt,
        blocks=sizes["rotorpy_blocks"],
    )
    out = {k: r[k] for k in ROTORPY_KEYS}
    out["details"] = {"rotorpy": {**r["details"], "version": r["version"], "reason": r["reason"]}}
    if r["reason"]:
        out["null_reasons"] = {k: r["reason"] for k in ROTORPY_KEYS if r[k] is None}
    return out


# -------------------------------------------------------- the autopilot harness
class AutopilotHarness:
    """A real AutopilotNode fed by a PlantCore through packed/parsed datagrams, no wire.

    Mirrors ``HilLink.service`` + the ``GcsLinks.service`` that follows it
    in ``AutopilotNode.run``; ``node.plant.send`` is replaced so
    the answer is captured (packed exactly as the real link packs it) instead
    of sent."""

    def __init__(self, airframe, instances=HARNESS_INSTANCES):
        from autopilot.mavlink.node import AutopilotNode
        from sitl_plant.bridge import PlantCore
        from trisitl_foundation.hil import PLANT_COMPONENT_ID, ports_for
        from trisitl_foundation.mavlink_io import mavlink

        self._tmp = tempfile.TemporaryDirectory(prefix="trisitl-bench-")
        self.core = PlantCore(airframe)
        node = None
        last = None
        for inst in instances:  # the GCS/API links bind real ports: take the first free instance
            try:
                node = AutopilotNode(airframe, instance=inst, state_dir=Path(self._tmp.name), log_path=None, quiet=True)
                break
            except OSError as exc:
                last = exc
        if node is None:
            raise RuntimeError(f"no free instance for the autopilot harness: {last}")
        self.node = node
        self.instance = node.ports.instance
        self.pc = time.perf_counter_ns
        self.answer_ns = 0
        self.plant_ns = 0
        self.answers: list[bytes] = []
        link = node.plant

        def send(msg, addr=None):
            buf = msg.pack(link.mav)
            self.answer_ns = self.pc()
            self.answers.append(buf)
            return buf

        link.send = send
        self.packer = mavlink.MAVLink(None, ports_for(self.instance).system_id, PLANT_COMPONENT_ID)
        self.answer_parser = mavlink.MAVLink(None, 0, 0)
        self.answer_parser.robust_parsing = True
        hil = node.hil
        self.handlers = {
            "HIL_SENSOR": hil.on_hil_sensor,
            "HIL_STATE_QUATERNION": hil.on_hil_state_quaternion,
            "HIL_GPS": hil.on_hil_gps,
        }

    def close(self) -> None:
        self.node.close()
        self._tmp.cleanup()

    def step(self, profiler=None) -> tuple[int, int]:
        """One plant step through the autopilot: (answer ns, whole-step ns).

        ``profiler`` (a cProfile.Profile) is enabled over the autopilot's part only; the
        plant's side (sensors, messages, packing, the answer's parse, physics) is timed
        apart into ``plant_ns``."""
        core, node = self.core, self.node
        tp = self.pc()
        data = b"".join([m.pack(self.packer) for m in core.wire_messages()])  # the plant's datagram
        plant_ns = self.pc() - tp
        handlers = self.handlers
        if profiler is not None:
            profiler.enable()
        t0 = self.pc()
        for msg in node.plant.parse_datagram(data):
            h = handlers.get(msg.get_type())
            if h is not None:
                h(msg)
        node.links.service()
        t2 = self.pc()
        if profiler is not None:
            profiler.disable()
        if not self.answers:
            raise RuntimeError("the autopilot did not answer HIL_SENSOR")
        answer_ns = self.answer_ns - t0
        tp = self.pc()
        for m in self.answer_parser.parse_buffer(self.answers.pop()) or []:
            core.apply_controls(m.controls)
        self.answers.clear()
        core.advance()
        self.plant_ns = plant_ns + self.pc() - tp
        return answer_ns, t2 - t0

    def take_off(self, max_steps: int = 12500) -> int:
        """Settle on the ground, arm, take off and wait for Hold; return steps used."""
        from autopilot.system.modes import Mode

        fc = self.node.fc
        used = 0
        for _ in range(250):
            self.step()
            used += 1
        r = fc.arm()
        if not r.ok:
            raise RuntimeError(f"arming refused: {r.reason}")
        r = fc.nav_commands.takeoff()
        if not r.ok:
            raise RuntimeError(f"takeoff refused: {r.reason}")
        for _ in range(50):
            self.step()
            used += 1
        while fc.mode is not Mode.HOLD and used < max_steps:
            self.step()
            used += 1
        if fc.mode is not Mode.HOLD or not fc.armed:
            raise RuntimeError(f"vehicle not hovering in Hold after {used} steps (mode {fc.mode}, armed {fc.armed})")
        for _ in range(250):  # a second of hover before timing
            self.step()
            used += 1
        return used


def bench_autopilot_step(airframe, steps: int) -> dict:
    h = AutopilotHarness(airframe)
    try:
        warm = h.take_off()
        answer = [0] * steps
        whole = [0] * steps
        plant = [0] * steps
        step = h.step
        for i in range(steps):
            answer[i], whole[i] = step()
            plant[i] = h.plant_ns
        z = h.core.plant.state.position[2]
        mode = h.node.fc.mode
        armed = h.node.fc.armed
    finally:
        h.close()
    a, w = summarize_ns(answer), summarize_ns(whole)
    return {
        "autopilot_step_p50_us": w["p50_us"],
        "autopilot_step_p99_us": w["p99_us"],
        "autopilot_answer_p50_us": a["p50_us"],
        "autopilot_answer_p99_us": a["p99_us"],
        "details": {
            "autopilot_step": {
                "whole_step": w,
                "answer": a,
                "warmup_steps": warm,
                "timed_steps": steps,
                # the plant process's share of a lockstep step, for the budget
                "plant_side": summarize_ns(plant),
                "mode": str(mode),
                "armed": armed,
                "altitude_m": -z,
                "preset": "default (controller 250 Hz, closed form)",
                "harness": "in-process AutopilotNode + PlantCore, no wire",
            }
        },
    }


def profile_autopilot_step(airframe, steps: int = 5000, top: int = 20) -> list[dict]:
    """cProfile of the harness while hovering: the top functions by own time."""
    import cProfile
    import pstats

    h = AutopilotHarness(airframe)
    try:
        h.take_off()
        prof = cProfile.Profile()
        step = h.step
        for _ in range(steps):
            step(prof)
    finally:
        h.close()
    st = pstats.Stats(prof)
    rows = []
    for (file, line, fn), (_cc, nc, tt, ct, _callers) in st.stats.items():  # type: ignore[attr-defined]  # (Stats keeps its table there; the stubs have no entry)
        if fn == "<method 'enable' of '_lsprof.Profiler' objects>" or "_lsprof" in fn:
            continue
        rows.append(
            {
                "function": f"{_short(file)}:{line}({fn})",
                "calls_per_step": nc / steps,
                "tottime_us_per_step": tt / steps * 1e6,
                "cumtime_us_per_step": ct / steps * 1e6,
            }
        )
    rows.sort(key=lambda r: -r["tottime_us_per_step"])
    return rows[:top]


def _short(file: str) -> str:
    for marker in ("site-packages/", str(REPO) + "/"):
        if marker in file:
            return file.split(marker, 1)[1]
    return file


def portable(value):
    """``value`` (the result, nested) with this machine's folders replaced by their role: the checkout by
    ``.``, the temporary folder by ``$TMPDIR``, the home by ``~``; a JSON to commit names no machine path."""
    if isinstance(value, dict):
        return {k: portable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [portable(v) for v in value]
    if isinstance(value, str) and "/" in value:
        for folder, role in ((str(REPO), "."), (tempfile.gettempdir(), "$TMPDIR"), (str(Path.home()), "~")):
            value = value.replace(folder + "/", role + "/")
    return value


def _lockstep(key: str, detail: str, seconds: float, instance: int, runs: int, **options) -> dict:
    """The median of ``runs`` measurements (the VM's scheduling spreads a single one by 10-20 %); the
    details are the median run's, with every run's factor."""
    from trisitl.bench.lockstep_speed import measure

    rs = sorted(
        (measure(seconds=seconds, instance=instance, **options) for _ in range(runs)),
        key=lambda r: r["lockstep_speed_factor"],
    )
    factors = [r["lockstep_speed_factor"] for r in rs]
    median = rs[len(rs) // 2]  # runs is odd
    return {key: median["lockstep_speed_factor"], "details": {detail: {**median, "factors": factors}}}


def bench_lockstep(seconds: float, instance: int = LOCKSTEP_INSTANCE, runs: int = 1) -> dict:
    return _lockstep("lockstep_speed_factor", "lockstep", seconds, instance, runs)


def bench_lockstep_ekf(seconds: float, instance: int = LOCKSTEP_INSTANCE, runs: int = 1) -> dict:
    return _lockstep(
        "lockstep_speed_factor_ekf", "lockstep_ekf", seconds, instance, runs, estimator="ekf", sensor_noise="default"
    )


def bench_fleet(window: float, pairs=(1, 2, 4), hover: bool = True) -> dict:
    """``fleet_speed_total_N``: N pairs at --speed max hovering side by side (``hover`` False: on the
    ground, disarmed) on the EKF default, the sum of each plant's own simulated seconds per wall second
    (:mod:`trisitl.bench.fleet_speed`)."""
    from trisitl.bench.fleet_speed import measure

    out: dict = {"details": {"fleet_speed": {}}}
    for n in pairs:
        r = measure(n, window, hover=hover)
        out[f"fleet_speed_total_{n}"] = r["total"]
        out["details"]["fleet_speed"][str(n)] = r
    return out


def bench_vector_env(quick: bool) -> dict:
    from trisitl.bench import vector_env

    return vector_env.measure(quick)


def bench_wire(round_trips: int) -> dict:
    """The wire's ping-pong limit, the lockstep figures' reference (:mod:`trisitl.bench.wire_pingpong`)."""
    from trisitl.bench.wire_pingpong import measure

    return measure(round_trips)


def bench_lockstep_profile(seconds: float) -> dict:
    """Where one lockstep step goes, per stage in both processes (:mod:`trisitl.bench.lockstep_profile`)."""
    from trisitl.bench.lockstep_profile import measure

    return {"details": {"lockstep_profile": measure(seconds)}}


def bench_lockstep_timeline(seconds: float) -> dict:
    """The serial path of a lockstep step piece by piece, both processes on one clock
    (:mod:`trisitl.bench.lockstep_timeline`)."""
    from trisitl.bench.lockstep_timeline import measure

    return {"details": {"lockstep_timeline": measure(seconds)}}


def bench_headless(airframe, seconds: float, runs: int = 1) -> dict:
    """SimulatedVehicle flying (2 s on the ground, arm, takeoff, then ``seconds`` timed), ground truth and
    the EKF on the default sensors: simulated s per wall s, the median of ``runs``."""
    from trisitl.headless import SimulatedVehicle

    out: dict = {"details": {}}
    for key, est, noise in (
        ("headless_speed_factor", "groundtruth", "off"),
        ("headless_speed_factor_ekf", "ekf", "default"),
    ):
        factors = []
        for _ in range(runs):
            v = SimulatedVehicle(airframe, estimator=est, sensor_noise=noise, seed=1)
            v.run(2.0)
            v.commander.arm()
            v.commander.nav_commands.takeoff(None)
            t0 = time.perf_counter()
            v.run(seconds)
            factors.append(seconds / (time.perf_counter() - t0))
        factors.sort()
        out[key] = factors[len(factors) // 2]
        out["details"][key] = {
            "estimator": est,
            "sensor_noise": noise,
            "flown_s": seconds,
            "factors": factors,
            "plant_dt_s": PLANT_DT_S,
        }
    return out


def bench_kernels(airframe, calls: int, flight=None, afresh: bool = True) -> dict:
    """The compiled kernels against their interpreted source, and what compiling them costs (``afresh``
    False: what loading them from the installation's cache costs only, ``kernel_compile_s`` None)."""
    from trisitl.bench import kernel_cost
    from trisitl_foundation import compiled

    r = kernel_cost.per_call(airframe, calls=max(500, calls // 4), blocks=5, flight=flight)
    c = kernel_cost.compile_cost(afresh=afresh)
    return {
        "plant_step_interpreted_us": r["plant_step_interpreted_us"],
        "control_step_interpreted_us": r["control_step_interpreted_us"],
        "batch_plant_step_us": r["batch_plant_step_us"],
        "kernel_compile_s": c["kernel_compile_s"],
        "kernel_cache_load_s": c["kernel_cache_load_s"],
        "details": {
            "kernels": {
                "per_call": r,
                "compile": c,
                "this_process": compiled.compile_report(),
            }
        },
    }


# ======================================================================= suite
def goals(result: dict) -> dict:
    """The goals of the benchmarks issue (ratios in one run), met / not met / None (unknown)."""

    def ratio(a, b):
        va, vb = result.get(a), result.get(b)
        if va is None or vb is None or not vb:
            return None
        return va / vb

    r1 = ratio("control_step_us", "rotorpy_se3_update_us")
    r2 = ratio("plant_realtime_factor", "rotorpy_realtime_factor")
    lk = result.get("lockstep_speed_factor")
    p99 = result.get("autopilot_step_p99_us")
    f1 = result.get("fleet_speed_total_1")
    shares = {n: ratio(f"fleet_speed_total_{n}", "fleet_speed_total_1") for n in (2, 4)}
    # a vehicle-step: the wall time on the default threads (vector_env_step_us_N: one thread, its CPU cost)
    vec = {n: ratio(f"vector_env_wall_us_{n}", "rotorpy_se3_update_us") for n in (256, 4096)}
    vec_cpu = {n: ratio(f"vector_env_step_us_{n}", "rotorpy_se3_update_us") for n in (256, 4096)}
    return {
        "control_step_vs_rotorpy_se3": {"value": r1, "goal": "<= 0.25", "met": None if r1 is None else r1 <= 0.25},
        "plant_vs_rotorpy_realtime": {"value": r2, "goal": ">= 20", "met": None if r2 is None else r2 >= 20.0},
        "lockstep_speed_factor": {"value": lk, "goal": ">= 20", "met": None if lk is None else lk >= 20.0},
        "autopilot_step_p99_us": {"value": p99, "goal": "< 1000", "met": None if p99 is None else p99 < 1000.0},
        "fleet_1_pair_ekf": {"value": f1, "goal": ">= 40", "met": None if f1 is None else f1 >= 40.0},
        **{
            f"fleet_{n}_pairs_vs_1": {"value": v, "goal": ">= 0.8", "met": None if v is None else v >= 0.8}
            for n, v in shares.items()
        },
        **{
            f"vector_env_{n}_vs_rotorpy_se3": {"value": v, "goal": "<= 0.01", "met": None if v is None else v <= 0.01}
            for n, v in vec.items()
        },
        **{
            f"vector_env_{n}_one_thread_vs_rotorpy_se3": {
                "value": v,
                "goal": "<= 0.01",
                "met": None if v is None else v <= 0.01,
            }
            for n, v in vec_cpu.items()
        },
    }


def run_suite(quick: bool = False, lockstep_instance: int = LOCKSTEP_INSTANCE, progress=None) -> dict:
    """Run every measurement; a failed one leaves its keys null with the reason."""
    from trisitl_foundation.airframe import load_airframe

    sizes = SIZES["quick" if quick else "full"]
    say = progress or (lambda text: None)
    started = time.perf_counter()
    result: dict = {k: None for k in REQUIRED_KEYS + EXTRA_KEYS}
    result.update(
        quick=quick,
        sizes=sizes,
        machine=machine_info(),
        details={},
        null_reasons={},
        timestamp_utc=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    )
    airframe = load_airframe()
    result["details"]["airframe"] = airframe.source
    result["details"]["timer_overhead_ns"] = timer_overhead_ns()
    cache = {}

    def flight():
        if "flight" not in cache:
            cache["flight"] = paper_flight_inputs(airframe)
        return cache["flight"]

    steps = [
        (
            "control step",
            ("control_step_us", "control_step_p99_us", "control_step_newton_us", "control_step_newton_p99_us"),
            lambda: bench_control_step(airframe, sizes["calls"], flight()),
        ),
        (
            "resolver alone",
            ("newton_allocation_us", "closed_form_allocation_us", "newton_mean_iterations"),
            lambda: bench_allocation(airframe, sizes["calls"], flight()),
        ),
        (
            "plant alone",
            ("plant_realtime_factor", "plant_step_us"),
            lambda: bench_plant(airframe, sizes["plant_sim_s"], sizes["plant_blocks"]),
        ),
        ("RotorPy reference", ROTORPY_KEYS, lambda: bench_rotorpy(sizes)),
        (
            "autopilot step",
            ("autopilot_step_p50_us", "autopilot_step_p99_us", "autopilot_answer_p50_us", "autopilot_answer_p99_us"),
            lambda: bench_autopilot_step(airframe, sizes["autopilot_steps"]),
        ),
        (
            "headless flight",
            ("headless_speed_factor", "headless_speed_factor_ekf"),
            lambda: bench_headless(airframe, sizes["headless_s"], sizes["headless_runs"]),
        ),
        (
            "compiled kernels",
            (
                "plant_step_interpreted_us",
                "control_step_interpreted_us",
                "batch_plant_step_us",
                "kernel_compile_s",
                "kernel_cache_load_s",
            ),
            lambda: bench_kernels(airframe, sizes["calls"], flight(), afresh=sizes["compile_afresh"]),
        ),
        (
            "vector environment (N vehicles in one env)",
            VECTOR_KEYS,
            lambda: bench_vector_env(quick),
        ),
        (
            "the wire alone (ping-pong)",
            ("wire_round_trip_us", "wire_ceiling_factor"),
            lambda: bench_wire(sizes["wire_round_trips"]),
        ),
        (
            "lockstep over UDP",
            ("lockstep_speed_factor",),
            lambda: bench_lockstep(sizes["lockstep_s"], lockstep_instance, sizes["lockstep_runs"]),
        ),
        (
            "lockstep over UDP with the EKF",
            ("lockstep_speed_factor_ekf",),
            lambda: bench_lockstep_ekf(sizes["lockstep_s"], lockstep_instance, sizes["lockstep_runs"]),
        ),
        (
            "pairs side by side",
            ("fleet_speed_total_1", "fleet_speed_total_2", "fleet_speed_total_4"),
            lambda: bench_fleet(sizes["fleet_window_s"], pairs=sizes["fleet_pairs"], hover=not quick),
        ),
    ]
    if sizes["profile_s"] > 0:  # --quick: no stage profile (a takeoff to 20 simulated s first)
        steps.append(("lockstep stages (the critical path)", (), lambda: bench_lockstep_profile(sizes["profile_s"])))
        steps.append(("lockstep critical path (timeline)", (), lambda: bench_lockstep_timeline(4.0)))
    for name, keys, fn in steps:
        say(f"measuring {name} ...")
        t0 = time.perf_counter()
        gc.collect()
        try:
            r = fn()
        except Exception as exc:
            reason = f"{name} failed: {type(exc).__name__}: {exc}"
            say(reason)
            for k in keys:
                result["null_reasons"][k] = reason
            continue
        result["details"].update(r.pop("details", {}))
        result["null_reasons"].update(r.pop("null_reasons", {}))
        result.update(r)
        if quick:
            result["null_reasons"].update({k: why for k, why in QUICK_NOT_MEASURED.items() if k in keys})
        result["details"].setdefault("wall_s", {})[name] = round(time.perf_counter() - t0, 2)
    result["goals"] = goals(result)
    result["machine"]["loadavg_at_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    result["wall_s"] = round(time.perf_counter() - started, 1)
    return result


def format_table(result: dict) -> str:
    m = result["machine"]
    lines = [
        f"trisitl bench{' --quick' if result.get('quick') else ''}  ({result.get('timestamp_utc')}, "
        f"{result.get('wall_s')} s)",
        f"machine: {m.get('cpu_model')}, {m.get('cores')} cores; {m.get('python')}, numpy {m.get('numpy')}, "
        f"pymavlink {m.get('pymavlink')}, rotorpy {m.get('rotorpy') or 'not installed'}; "
        f"commit {m.get('git_commit')}{' (dirty)' if m.get('git_dirty') else ''}; "
        f"load {_fmt_load(m.get('loadavg_at_start'))}",
        "",
        f"{'figure':30s} {'value':>12s}  unit",
    ]
    for k in REQUIRED_KEYS + EXTRA_KEYS:
        v = result.get(k)
        text = "null" if v is None else (f"{v:12.2f}" if abs(v) < 1e6 else f"{v:12.4g}")
        note = f"   ({result['null_reasons'][k]})" if v is None and k in result.get("null_reasons", {}) else ""
        lines.append(f"{k:30s} {text:>12s}  {UNITS.get(k, '')}{note}")
    prof = result.get("details", {}).get("lockstep_profile")
    if prof:
        lines += ["", "lockstep step by stage (us per step, hovering, EKF; trisitl/bench/lockstep_profile.py):"]
        for side in ("plant", "autopilot"):
            d = prof.get(side)
            if d:
                stages = ", ".join(f"{k} {v:g}" for k, v in d["stages_us"].items())
                lines.append(f"  {side:9s} {d['us_per_step']:7.1f} us/step ({d['factor']}x): {stages}")
    tl = result.get("details", {}).get("lockstep_timeline")
    if tl:
        pieces = (
            "hop_to_autopilot",
            "autopilot_read",
            "autopilot_answer",
            "hop_to_plant",
            "plant_apply",
            "plant_physics",
            "plant_send",
        )
        lines += [
            "",
            f"lockstep critical path (median us, one clock; trisitl/bench/lockstep_timeline.py): step "
            f"{tl['step_us'][0]:.1f} us = {4000.0 / tl['step_us'][0]:.1f}x; "
            + ", ".join(f"{k} {tl[k][0]:.1f}" for k in pieces)
            + f"; off the path: autopilot_after {tl['autopilot_after'][0]:.1f}, the autopilot still busy "
            f"at {tl['autopilot_late']['steps']} of {tl['steps']} samples",
        ]
    kc = result.get("details", {}).get("kernels")
    if kc:
        rep = kc["this_process"]
        comp = kc["compile"]
        lines += [
            "",
            "compiled kernels (trisitl_foundation/compiled.py): "
            + (f"numba {rep.get('numba')}, cache {rep.get('cache')}" if rep["compiled"] else f"off: {rep['reason']}")
            + (
                f"; a fresh installation's first run compiles them ({comp['kernel_compile_s']:.1f} s), every later run"
                if comp["kernel_compile_s"] is not None
                else "; a run"
            )
            + f" loads them ({comp['kernel_cache_load_s']:.2f} s, plus {comp['numba_import_s']:.2f} s to import numba)",
        ]
    lines += ["", "goals (ratios in this run):"]
    for name, g in result.get("goals", {}).items():
        state = "unknown" if g["met"] is None else ("met" if g["met"] else "NOT met")
        val = "null" if g["value"] is None else f"{g['value']:.3g}"
        lines.append(f"  {name:30s} {val:>10s}  goal {g['goal']:8s} {state}")
    return "\n".join(lines)


def _fmt_load(load) -> str:
    return "n/a" if not load else "/".join(f"{x:.2f}" for x in load)


def missing_figures(result: dict) -> list[str]:
    """Required figures that are null although they should not be (RotorPy's may be, with a reason)."""
    bad = []
    for k in REQUIRED_KEYS:
        if result.get(k) is None and not (k in ROTORPY_KEYS and result["null_reasons"].get(k)):
            bad.append(k)
    return bad


# ========================================================================= CLI
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", metavar="FILE", type=Path, help="also write the results as JSON to FILE")
    p.add_argument(
        "--quick",
        action="store_true",
        help="fewer calls and shorter runs, same keys (the CI smoke test; well under a minute)",
    )
    p.add_argument(
        "--instance",
        type=int,
        default=LOCKSTEP_INSTANCE,
        help=f"SITL instance of the lockstep measurement (UDP ports 4560/14550 + N; default {LOCKSTEP_INSTANCE})",
    )
    p.add_argument(
        "--profile",
        type=int,
        metavar="N",
        default=0,
        help="also cProfile the autopilot step harness and print its top N functions by own time",
    )


def run(args: argparse.Namespace) -> int:
    def say(text):
        print(text, file=sys.stderr, flush=True)

    result = run_suite(quick=args.quick, lockstep_instance=args.instance, progress=say)
    result["command"] = (
        "trisitl bench"
        + (" --quick" if args.quick else "")
        + (f" --json {shlex.quote(str(args.json))}" if args.json else "")
        + (f" --instance {args.instance}" if args.instance != LOCKSTEP_INSTANCE else "")
        + (f" --profile {args.profile}" if args.profile else "")
    )
    if args.profile:
        say("profiling the autopilot step ...")
        from trisitl_foundation.airframe import load_airframe

        result["details"]["autopilot_profile"] = profile_autopilot_step(load_airframe(), top=args.profile)
    print(format_table(result))
    if args.profile:
        print(f"\nautopilot step, top {args.profile} by own time (us per HIL_SENSOR, under cProfile):")
        for r in result["details"]["autopilot_profile"]:
            print(
                f"  {r['tottime_us_per_step']:8.1f} own {r['cumtime_us_per_step']:8.1f} cum "
                f"{r['calls_per_step']:6.1f}x  {r['function']}"
            )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(portable(result), indent=1, default=str) + "\n")
        print(f"\nwrote {args.json}")
    bad = missing_figures(result)
    if bad:
        print(f"\nnot measured: {', '.join(bad)}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="trisitl bench", description=__doc__.splitlines()[0])
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
