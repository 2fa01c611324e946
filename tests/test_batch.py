"""The compiled hot path: a batch of vehicles flies what each flies alone, and compiled code flies
what the interpreted source flies (trisitl_foundation/compiled.py, docs/performance.md).

A batch (:mod:`trisitl.batch`, :mod:`sitl_plant.batch`, :mod:`autopilot.control.batch`) loops the
same kernels the single-vehicle classes call; these tests fly both from the same inputs and compare
them (to 1e-12, which they meet to the bit). One test flies one flight in a child process with
``TRISITL_NO_COMPILE=1`` and another compiled and compares their bits; the last ones check that
numba is imported only at a kernel's first call, and what loading the kernels leaves behind.
"""

from __future__ import annotations

import dataclasses
import math
import os
import random
import subprocess
import sys
from pathlib import Path

import numpy as np

from autopilot.control.allocation import AllocationModel, hover_trim
from autopilot.control.batch import ControllerBatch, input_row
from autopilot.control.controller import Gains, GeometricController, ReferenceSample, ResolverConfig, VehicleState
from autopilot.control.envelope import Envelope, max_collective_thrust
from autopilot.motion_planning.reference import HoldReference
from sitl_plant.actuators import ActuatorCommand
from sitl_plant.batch import PlantBatch
from sitl_plant.battery import BatteryConfig
from sitl_plant.dynamics import Plant, PlantConfig, RigidBodyState
from trisitl.batch import BatchVehicle, fly_batch
from trisitl.headless import fly
from trisitl.paper import paper_reference
from trisitl_foundation import compiled
from trisitl_foundation.rotations import rot_from_euler

ROOT = Path(__file__).resolve().parents[1]
TOL = 1e-12


def _trim(af):
    trim = hover_trim(AllocationModel.from_airframe(af), af.weight)
    return ActuatorCommand(tuple(math.sqrt(f / af.c_T) for f in trim[:3]), trim[3])  # type: ignore[arg-type]


def _vehicles(airframe):
    """Three different vehicles: airframe values, gains, resolver, envelope, reference, start, plant options."""
    heavy = dataclasses.replace(airframe, mass=airframe.mass * 1.15)
    cm = max_collective_thrust(airframe)
    env = Envelope(thrust_min=0.1 * cm, thrust_max=0.9 * cm, tilt_max=math.radians(30))
    return [
        dict(
            airframe=airframe,
            belief=airframe,
            gains=Gains(k_i=1.2),
            resolver=ResolverConfig(kind="newton"),
            envelope=None,
            reference=paper_reference(),
            plant=PlantConfig(dt=1 / 240, ideal_actuators=True, ground=False),
            start=None,
        ),
        dict(
            airframe=heavy,
            belief=airframe,
            gains=Gains(k_x=4.0, k_v=2.5, k_i=0.0, rates_tau=0.05),
            resolver=ResolverConfig(),
            envelope=env,
            reference=HoldReference((1.0, -0.5, -2.0), yaw=0.4),
            plant=PlantConfig(
                dt=1 / 240, ground=False, cg_offset=(0.01, 0.0, 0.005), disturbance_force=(0.2, 0.0, 0.0)
            ),
            start=RigidBodyState(position=(0.0, 0.0, -1.0), angular_velocity=(0.2, -0.1, 0.3)),
        ),
        dict(
            airframe=airframe,
            belief=heavy,
            gains=Gains(k_i=0.6, chi_max=1.0),
            resolver=ResolverConfig(kind="newton", desaturate=False),
            envelope=None,
            reference=HoldReference((0.0, 0.0, -3.0)),
            plant=PlantConfig(dt=1 / 240, ground=False, disturbance_torque=(0.0, 0.02, -0.01)),
            start=RigidBodyState(quaternion=(0.98, 0.1, -0.1, 0.1)),
        ),
    ]


def _controller(v):
    return GeometricController(v["belief"], v["gains"], v["resolver"], envelope=v["envelope"])


def test_a_batch_flies_what_each_vehicle_flies_alone(airframe):
    vehicles = _vehicles(airframe)
    duration = 8.0
    alone = [
        fly(
            v["airframe"],
            _controller(v),
            v["reference"],
            duration,
            60.0,
            dataclasses.replace(v["plant"]),
            initial_state=v["start"],
            initial_actuators=_trim(v["belief"]),
        )
        for v in vehicles
    ]
    batch = fly_batch(
        [
            BatchVehicle(v["airframe"], _controller(v), v["reference"], v["plant"], v["start"], _trim(v["belief"]))
            for v in vehicles
        ],
        duration,
        60.0,
    )
    for k, log in enumerate(alone):
        assert log.status == "complete"
        assert batch.rows[k] == len(log.t)
        for name in ("position", "velocity", "angular_velocity", "rotor_speeds", "torque", "chi", "cmd_rotor_speeds"):
            np.testing.assert_allclose(batch.field(k, name), getattr(log, name), rtol=TOL, atol=TOL, err_msg=name)
        for name in ("thrust", "tail_angle", "cmd_tail_angle", "residual"):
            np.testing.assert_allclose(batch.field(k, name)[:, 0], getattr(log, name), rtol=TOL, atol=TOL, err_msg=name)
        np.testing.assert_array_equal(batch.field(k, "iterations")[:, 0], log.iterations)
        assert np.array_equal(batch.field(k, "position"), log.position)  # to the bit, in fact
    # the vehicles differ (their own airframe, gains, reference): not one flight three times
    finals = [tuple(batch.field(k, "position")[-1]) for k in range(3)]
    assert len(set(finals)) == 3


def test_a_plant_batch_steps_what_each_plant_steps(airframe):
    configs = [
        PlantConfig(dt=0.004),
        PlantConfig(dt=0.004, ideal_actuators=True, cg_offset=(0.0, 0.01, 0.0)),
        PlantConfig(dt=0.004, battery=BatteryConfig(airframe.battery) if airframe.battery is not None else None),
    ]
    alone = [Plant(airframe, dataclasses.replace(c)) for c in configs]
    together = [Plant(airframe, dataclasses.replace(c)) for c in configs]
    batch = PlantBatch(together)
    rnd = random.Random(3)
    for _ in range(1500):
        cmds = [((4000 + rnd.uniform(0, 3000),) * 3, rnd.uniform(-0.5, 0.5)) for _c in configs]
        for k, (w, a) in enumerate(cmds):
            alone[k].step(ActuatorCommand((w[0] * 1.01, w[1], w[2] * 0.99), a))
            batch.C[k][0], batch.C[k][1], batch.C[k][2], batch.C[k][3] = w[0] * 1.01, w[1], w[2] * 0.99, a
        batch.step()
    for a, b in zip(alone, together):
        assert a.state == b.state
        assert a.outputs() == b.outputs()
        assert a.actuators.rotor_speeds == b.actuators.rotor_speeds


def test_a_controller_batch_commands_what_each_controller_commands(airframe):
    vehicles = _vehicles(airframe)
    alone = [_controller(v) for v in vehicles]
    batch = ControllerBatch([_controller(v) for v in vehicles])
    rnd = random.Random(5)
    for i in range(400):
        expected = []
        for k, c in enumerate(alone):
            s = VehicleState(
                (rnd.gauss(0, 1), rnd.gauss(0, 1), rnd.gauss(-2, 1)),
                (rnd.gauss(0, 1), rnd.gauss(0, 1), rnd.gauss(0, 1)),
                rot_from_euler(rnd.gauss(0, 0.3), rnd.gauss(0, 0.3), rnd.uniform(-3, 3)),
                (rnd.gauss(0, 1), rnd.gauss(0, 1), rnd.gauss(0, 1)),
            )
            ref = ReferenceSample((0.0, 0.0, -2.0), (0.5, 0.0, 0.0), (0.0, 0.1, 0.0), rnd.uniform(-3, 3))
            landing = i % 5 == 0
            expected.append(c.update(s, ref, 1 / 60, landing))
            input_row(batch.I[k], s, ref, 1 / 60, landing)
        batch.step()
        for k, c in enumerate(alone):
            assert batch.output(k) == expected[k]
            assert batch.controllers[k].position.chi == c.position.chi


def test_the_kernels_replay_cpythons_float_operations():
    """The kernels' hypot is CPython's algorithm (math.hypot is not libm's); checked on the source."""
    rnd = random.Random(11)
    for _ in range(20000):
        x = rnd.uniform(-10, 10) * 10 ** rnd.uniform(-8, 8)
        y = x * rnd.uniform(-2, 2) if rnd.random() < 0.3 else rnd.uniform(-10, 10) * 10 ** rnd.uniform(-8, 8)
        assert compiled._hypot(x, y) == math.hypot(x, y)
    for x, y in [(0.0, 0.0), (3.0, 4.0), (5e-324, 1e-320), (math.inf, math.nan), (math.nan, 1.0), (1e308, 1e308)]:
        a, b = compiled._hypot(x, y), math.hypot(x, y)
        assert a == b or (math.isnan(a) and math.isnan(b))


OPS_CHILD = """
import math, random
import numba
from trisitl_foundation import compiled
assert compiled.load(), compiled.REASON  # numba set up for kernels (a kernel's first call does it)

@numba.njit
def ops(x, y):
    return compiled.hypot(x, y), compiled.py_pow(abs(x), 2.0), compiled.py_pow(abs(y), 0.5)

rnd = random.Random(12)
for _ in range(20000):
    x = rnd.uniform(-10, 10) * 10 ** rnd.uniform(-6, 3)
    y = rnd.uniform(-10, 10) * 10 ** rnd.uniform(-6, 3)
    assert ops(x, y) == (math.hypot(x, y), abs(x) ** 2, abs(y) ** 0.5), (x, y)
print("ok")
"""


def test_compiled_hypot_and_pow_are_cpythons():
    """Inside a kernel, hypot and ** give CPython's floats (LLVM alone would give libm's hypot, and
    x * x for x ** 2): checked in a child process with the kernels compiled."""
    env = {**os.environ, "TRISITL_NO_COMPILE": "0", "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", OPS_CHILD], env=env, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]


CHILD = """
import json
from trisitl_foundation import compiled
from trisitl_foundation.airframe import load_airframe
from trisitl.paper import run_case
log = run_case(load_airframe(), "trajectory", 1.2, __import__("trisitl.paper").paper.PaperSettings(duration_s=6.0))
print(json.dumps({"compiled": compiled.COMPILED, "position": log.position.tolist(), "residual": log.residual.tolist()}))
"""


def test_compiled_and_interpreted_fly_the_same_flight_to_the_bit():
    """One paper case in a child process with TRISITL_NO_COMPILE=1 and in another with the kernels
    compiled: the same floats, bit for bit."""
    import json

    results = {}
    for flag in ("1", "0"):
        env = {**os.environ, "TRISITL_NO_COMPILE": flag, "PYTHONPATH": str(ROOT)}
        out = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, timeout=240)
        assert out.returncode == 0, out.stderr[-2000:]
        results[flag] = json.loads(out.stdout.strip().splitlines()[-1])
    assert results["1"]["compiled"] is False
    assert results["0"]["compiled"] is True  # numba is a dependency
    assert results["1"]["position"] == results["0"]["position"]
    assert results["1"]["residual"] == results["0"]["residual"]


LAZY_CHILD = """
import sys
import autopilot.mavlink.node, sitl_plant.bridge, sitl_plant.batch, trisitl.batch, trisitl.launcher
from sitl_plant import dynamics
from trisitl_foundation import compiled
assert compiled.COMPILED, compiled.REASON
assert not [m for m in sys.modules if m.startswith("numba")], "numba imported before any kernel was called"
stub = [dynamics.plant_step]  # (in a list: module-level names bound to a stub are rebound)
assert not hasattr(stub[0], "overloads")
assert compiled.load() and "numba" in sys.modules
assert dynamics.plant_step is not stub[0] and hasattr(dynamics.plant_step, "overloads")  # a dispatcher now
assert sitl_plant.batch.plant_step is dynamics.plant_step and trisitl.batch.plant_step is dynamics.plant_step
print("ok")
"""


def test_numba_is_imported_at_a_kernels_first_call_and_every_module_then_holds_the_dispatcher():
    """The launcher's, the plant's and the autopilot's modules imported: numba is not; loaded, every
    module that imported a kernel (sitl_plant.batch, trisitl.batch) holds its compiled dispatcher."""
    env = {**os.environ, "TRISITL_NO_COMPILE": "0", "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", LAZY_CHILD], env=env, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]


def test_loading_the_kernels_leaves_the_plant_and_the_controller_as_they_were(airframe):
    """Plant.load_kernels and GeometricController.load_kernels call their kernels on copies."""
    p = Plant(airframe, PlantConfig())
    p.step(ActuatorCommand((3000.0, 3000.0, 3000.0), 0.1))
    c = GeometricController(airframe)
    eye = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    state = VehicleState((0.1, 0.0, -1.0), (0.0, 0.2, 0.0), eye, (0.0, 0.0, 0.1))
    c.update(state, ReferenceSample((0.0, 0.0, -1.0)), 0.004)
    before = [compiled.as_floats(v) for v in (p.S, p.P, c.S, c.P, c.O)]
    p.load_kernels()
    c.load_kernels()
    assert [compiled.as_floats(v) for v in (p.S, p.P, c.S, c.P, c.O)] == before
