"""RotorPy measured in the same process as trisitl: the reference of the suite.

RotorPy (``pip install rotorpy``, or ``pip install -e .[bench]``) is optional.
When it cannot be imported, or a measurement fails, every RotorPy figure is
``None`` and ``reason`` says why; the rest of the suite runs regardless.

What is measured, on RotorPy's own Crazyflie (``crazyflie_params.quad_params``):

- ``rotorpy_se3_update_us``: ``SE3Control.update(t, state, flat_output)``, the
  geometric SE(3) controller of Lee et al. that RotorPy ships. Its inputs are
  recorded from a closed-loop RotorPy flight of a 3-D circle (its
  ``ThreeDCircularTraj``), then replayed in a loop timed per call with
  ``time.perf_counter_ns`` exactly as :mod:`trisitl.bench.suite` times trisitl's
  control step: median (and p99) over the same number of calls.
- ``rotorpy_realtime_factor``: ``Multirotor.step(state, control, dt)`` at the
  plant's default step (0.004 s) with RotorPy's motor dynamics (its state
  carries the rotor speeds, first-order lag ``tau_m``) and its default
  integrator (``solve_ivp`` RK45), commanded to hover trim, in the air
  (ground contact off): simulated seconds per wall second.
"""

from __future__ import annotations

import math
import time
from typing import Any

ROTORPY_KEYS = ("rotorpy_se3_update_us", "rotorpy_realtime_factor")


def _import():
    """(modules, None) or (None, reason)."""
    try:
        import numpy as np
        import rotorpy
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
        from rotorpy.vehicles.crazyflie_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
    except Exception as exc:  # ImportError, or anything its import chain raises
        return None, f"rotorpy cannot be imported ({type(exc).__name__}: {exc}); install it with pip install rotorpy"
    return {
        "np": np,
        "rotorpy": rotorpy,
        "SE3Control": SE3Control,
        "ThreeDCircularTraj": ThreeDCircularTraj,
        "quad_params": quad_params,
        "Multirotor": Multirotor,
    }, None


def version() -> str | None:
    try:
        from importlib.metadata import version as v

        return v("rotorpy")
    except Exception:
        return None


def _percentile(sorted_values, q: float) -> float:
    i = min(len(sorted_values) - 1, max(0, math.ceil(q * len(sorted_values)) - 1))
    return sorted_values[i]


def _hover_speeds(m, qp):
    np = m["np"]
    w = math.sqrt(qp["mass"] * 9.81 / (qp["num_rotors"] * qp["k_eta"]))
    return np.full(qp["num_rotors"], w)


def _initial_state(m, qp, x0=(0.0, 0.0, 0.0)):
    np = m["np"]
    return {
        "x": np.array(x0, dtype=float),
        "v": np.zeros(3),
        "q": np.array([0.0, 0.0, 0.0, 1.0]),
        "w": np.zeros(3),
        "wind": np.zeros(3),
        "rotor_speeds": _hover_speeds(m, qp),
    }


def _copy_state(state):
    return {k: v.copy() for k, v in state.items()}


def record_se3_inputs(m, seconds: float, dt: float = 0.004):
    """Fly RotorPy's SE3Control on its Crazyflie around a 3-D circle; return the
    (t, state, flat_output) of every control step."""
    np = m["np"]
    qp = m["quad_params"]
    traj = m["ThreeDCircularTraj"](
        center=np.array([0.0, 0.0, 0.0]), radius=np.array([1.0, 1.0, 0.3]), freq=np.array([0.2, 0.2, 0.1])
    )
    vehicle = m["Multirotor"](qp, initial_state=_initial_state(m, qp, (1.0, 0.0, 0.0)))
    ctrl = m["SE3Control"](qp)
    state = _copy_state(vehicle.initial_state)
    inputs = []
    for i in range(int(round(seconds / dt))):
        t = i * dt
        flat = traj.update(t)
        inputs.append((t, _copy_state(state), flat))
        cmd = ctrl.update(t, state, flat)
        state = vehicle.step(state, cmd, dt)
    return inputs


def time_se3_update(m, inputs, calls: int) -> list[int]:
    """Nanoseconds of each of ``calls`` SE3Control.update calls, cycling through ``inputs``."""
    ctrl = m["SE3Control"](m["quad_params"])
    pc = time.perf_counter_ns
    update = ctrl.update
    n = len(inputs)
    out = [0] * calls
    for i in range(calls):
        t, state, flat = inputs[i % n]
        t0 = pc()
        update(t, state, flat)
        out[i] = pc() - t0
    return out


def multirotor_realtime_factor(m, sim_seconds: float, dt: float = 0.004, blocks: int = 3) -> dict:
    """Multirotor.step at ``dt``, hover-trim motor speeds, in the air: simulated s per wall s
    (median over ``blocks`` runs of ``sim_seconds`` each)."""
    qp = m["quad_params"]
    vehicle = m["Multirotor"](qp, initial_state=_initial_state(m, qp, (0.0, 0.0, 10.0)))
    control = {"cmd_motor_speeds": _hover_speeds(m, qp)}
    steps = max(1, int(round(sim_seconds / dt)))
    factors = []
    for _ in range(blocks):
        state = _copy_state(vehicle.initial_state)
        t0 = time.perf_counter()
        for _ in range(steps):
            state = vehicle.step(state, control, dt)
        wall = time.perf_counter() - t0
        factors.append(steps * dt / wall)
    if not all(math.isfinite(float(c)) for c in state["x"]):
        raise RuntimeError("RotorPy's state went non-finite while hovering")
    factors.sort()
    return {
        "realtime_factor": factors[len(factors) // 2],
        "step_us": dt / factors[len(factors) // 2] * 1e6,
        "steps_per_block": steps,
        "blocks": blocks,
        "dt_s": dt,
    }


def measure(
    calls: int = 20000, record_seconds: float = 10.0, plant_seconds: float = 10.0, dt: float = 0.004, blocks: int = 3
) -> dict:
    """Both RotorPy figures, or ``None`` for each with ``reason`` saying why."""
    result: dict[str, Any] = {k: None for k in ROTORPY_KEYS}
    result.update(reason=None, version=None, details={})
    m, reason = _import()
    if m is None:
        result["reason"] = reason
        return result
    result["version"] = version()
    reasons = []
    try:
        inputs = record_se3_inputs(m, record_seconds, dt)
        ns = sorted(time_se3_update(m, inputs, calls))
        result["rotorpy_se3_update_us"] = _percentile(ns, 0.5) / 1000.0
        result["details"]["se3_update"] = {
            "p50_us": _percentile(ns, 0.5) / 1000.0,
            "p99_us": _percentile(ns, 0.99) / 1000.0,
            "mean_us": sum(ns) / len(ns) / 1000.0,
            "calls": calls,
            "distinct_inputs": len(inputs),
            "trajectory": "ThreeDCircularTraj r=(1,1,0.3) m, f=(0.2,0.2,0.1) Hz",
            "vehicle": "crazyflie_params.quad_params",
        }
    except Exception as exc:
        reasons.append(f"SE3Control.update failed ({type(exc).__name__}: {exc})")
    try:
        rt = multirotor_realtime_factor(m, plant_seconds, dt, blocks)
        result["rotorpy_realtime_factor"] = rt["realtime_factor"]
        result["details"]["multirotor_step"] = {
            **rt,
            "integrator": "solve_ivp RK45 (RotorPy default)",
            "aero": True,
            "vehicle": "crazyflie_params.quad_params",
        }
    except Exception as exc:
        reasons.append(f"Multirotor.step failed ({type(exc).__name__}: {exc})")
    if reasons:
        result["reason"] = "; ".join(reasons)
    return result


if __name__ == "__main__":
    import json

    print(json.dumps(measure(calls=5000, record_seconds=4.0, plant_seconds=2.0), indent=1))
