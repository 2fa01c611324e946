"""What the compiled kernels cost and save (trisitl_foundation/compiled.py, docs/performance.md).

- :func:`per_call`: one plant step (``Plant.step``, motor lag and servo slew on, hover trim, in
  the air) and one control step (``GeometricController.update``, closed form, on the states and
  references of the paper's trajectory flight), compiled and interpreted in the same process,
  interleaved block by block: the interpreted side is the same kernels' Python source
  (``kernel.py_func``) on Python lists, what ``TRISITL_NO_COMPILE=1`` runs. Medians of the blocks
  in us per call, and a batch of ``batch_size`` vehicles stepped by one call
  (:func:`sitl_plant.batch.plant_step_batch`): us per vehicle step.
- :func:`compile_cost`: a child process that builds a plant and a controller and steps each once,
  with an empty machine-code cache (the first run of a fresh installation: numba compiles every
  kernel) and then again on that cache (every run after); seconds from the process's start, and
  the import of numba alone.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import cast

REPO = Path(__file__).resolve().parents[2]


def _median(values: list[float]) -> float:
    v = sorted(values)
    return v[len(v) // 2]


def per_call(airframe, calls: int = 5000, blocks: int = 5, flight=None, batch_size: int = 64) -> dict:
    """us per call, compiled and interpreted, interleaved (see the module docstring)."""
    from autopilot.control.allocation import AllocationModel, hover_trim
    from autopilot.control.controller import GeometricController, control_step, output_from
    from sitl_plant.actuators import ActuatorCommand
    from sitl_plant.batch import plant_step_batch
    from sitl_plant.dynamics import Plant, PlantConfig, RigidBodyState, plant_step
    from trisitl.bench.suite import paper_flight_inputs
    from trisitl_foundation import compiled

    trim = hover_trim(AllocationModel.from_airframe(airframe), airframe.weight)
    speeds = cast(tuple[float, float, float], tuple(math.sqrt(f / airframe.c_T) for f in trim[:3]))
    cmd = ActuatorCommand(speeds, trim[3])
    plant = Plant(airframe, PlantConfig(dt=0.004, ground=False), RigidBodyState(position=(0.0, 0.0, -10.0)))
    plant.actuators.reset(speeds, trim[3])
    py_plant_step = getattr(plant_step, "py_func", plant_step)
    S0, P0 = compiled.as_floats(plant.S), compiled.as_floats(plant.P)
    inputs, _, dt = flight or paper_flight_inputs(airframe)
    ctrl = GeometricController(airframe)
    py_control_step = getattr(control_step, "py_func", control_step)
    CS, CP, CO = compiled.as_floats(ctrl.S), compiled.as_floats(ctrl.P), compiled.as_floats(ctrl.O)
    n = len(inputs)

    def plant_compiled():
        step = plant.step
        t0 = time.perf_counter()
        for _ in range(calls):
            step(cmd)
        return (time.perf_counter() - t0) / calls * 1e6

    def plant_interpreted():
        S, P = list(S0), list(P0)
        c1, c2, c3 = speeds
        a = trim[3]
        t0 = time.perf_counter()
        for _ in range(calls):
            py_plant_step(S, P, c1, c2, c3, a)
        return (time.perf_counter() - t0) / calls * 1e6

    def control_compiled():
        update = ctrl.update
        ctrl.reset()
        t0 = time.perf_counter()
        for i in range(calls):
            s, r = inputs[i % n]
            update(s, r, dt)
        return (time.perf_counter() - t0) / calls * 1e6

    def control_interpreted():
        S, P, out = list(CS), list(CP), list(CO)
        t0 = time.perf_counter()
        for i in range(calls):
            s, r = inputs[i % n]
            py_control_step(
                S, P, out, s.position, s.velocity, s.R, s.angular_velocity, r.position, r.velocity,
                r.acceleration, r.yaw, dt, False,
            )  # fmt: skip
            output_from(out)  # what update() returns is built from the outputs, as here
        return (time.perf_counter() - t0) / calls * 1e6

    out: dict = {"compiled": compiled.COMPILED, "calls_per_block": calls, "blocks": blocks}
    runs: dict[str, list[float]] = {k: [] for k in ("plant", "plant_py", "control", "control_py", "batch")}
    batch_S, batch_P, C = (compiled.matrix(batch_size, n) for n in (len(S0), len(P0), 4))
    for k in range(batch_size):
        for i, x in enumerate(S0):
            batch_S[k][i] = x
        for i, x in enumerate(P0):
            batch_P[k][i] = x
        for i, x in enumerate((*speeds, trim[3])):
            C[k][i] = x
    plant_step_batch(batch_S, batch_P, C)
    steps = max(1, calls // batch_size)
    for _ in range(blocks):  # interleaved: compiled, interpreted, compiled, ...
        runs["plant"].append(plant_compiled())
        runs["plant_py"].append(plant_interpreted())
        runs["control"].append(control_compiled())
        runs["control_py"].append(control_interpreted())
        t0 = time.perf_counter()
        for _ in range(steps):
            plant_step_batch(batch_S, batch_P, C)
        runs["batch"].append((time.perf_counter() - t0) / (steps * batch_size) * 1e6)
    out["plant_step_us"] = _median(runs["plant"])
    out["plant_step_interpreted_us"] = _median(runs["plant_py"])
    out["control_step_us"] = _median(runs["control"])
    out["control_step_interpreted_us"] = _median(runs["control_py"])
    out["batch_plant_step_us"] = _median(runs["batch"])
    out["batch_size"] = batch_size
    out["runs"] = runs
    return out


CHILD = """
import json, time
t0 = time.perf_counter()
import numba
t_numba = time.perf_counter() - t0
from trisitl_foundation import compiled
from trisitl_foundation.airframe import load_airframe
from autopilot.control.controller import GeometricController, ReferenceSample, VehicleState
from sitl_plant.actuators import ActuatorCommand
from sitl_plant.dynamics import Plant, PlantConfig
t_import = time.perf_counter() - t0
af = load_airframe()
p = Plant(af, PlantConfig(ground=False))
p.step(ActuatorCommand((4000.0, 4000.0, 4000.0), 0.05))
p.outputs()
t_plant = time.perf_counter() - t0
c = GeometricController(af)
I = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
c.update(VehicleState((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), I, (0.0, 0.0, 0.0)), ReferenceSample((0.0, 0.0, -1.0)), 0.004)
t_control = time.perf_counter() - t0
print(json.dumps({"numba_import_s": t_numba, "import_s": t_import, "first_plant_step_s": t_plant,
                  "first_control_step_s": t_control, "report": compiled.compile_report()}))
"""


def _child(cache_dir: str | None) -> dict:
    """The CHILD in a fresh process on ``cache_dir`` (None: the installation's own cache)."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "TRISITL_NO_COMPILE": "0"}
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, timeout=600)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"kernel compile child failed: {r.stderr[-600:]}")
    out = json.loads(r.stdout.strip().splitlines()[-1])
    out["process_wall_s"] = wall
    return out


def compile_cost(afresh: bool = True) -> dict:
    """The first run on an empty cache (compiling) and the next (loading), each in a fresh process;
    ``afresh`` False: one run loading from the installation's cache (``kernel_compile_s`` None)."""
    if afresh:
        with tempfile.TemporaryDirectory(prefix="trisitl-kernels-") as d:
            cold = _child(d)
            warm = _child(d)
    else:
        cold, warm = None, _child(None)
    return {
        "kernel_compile_s": None if cold is None else cold["first_control_step_s"] - cold["import_s"],
        "kernel_cache_load_s": warm["first_control_step_s"] - warm["import_s"],
        "numba_import_s": warm["numba_import_s"],
        "cold": cold,
        "warm": warm,
        "when": "at the first call of each kernel in a process: compiled and cached on a fresh installation's "
        "first run, loaded from the cache (beside the sources, else the user's cache) after that",
    }
