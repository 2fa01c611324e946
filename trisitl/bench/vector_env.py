"""The native vector environment's speed: what a vehicle-step costs for N vehicles in one env.

A vehicle-step is one environment step of one vehicle (1/60 s of flight: the action layer, four
plant steps, the observation, the reward and the episode's end). ``gymnasium.make_vec(
"trisitl/Hover-v0", num_envs=N)`` in its default ``position`` mode on the truth (the setpoint
tracker, the whole controller and the closed-form resolver), each vehicle asked for its hover
point with a little noise, within one episode (no vehicle's episode ends inside the time):

- ``vector_env_step_us_N``: wall time per vehicle-step on one thread (``threads=1``: its CPU
  cost), for N = 1, 256 and 4096;
- ``vector_env_wall_us_256``, ``vector_env_wall_us_4096``: the same on the default threads (one
  block of vehicles a core this process may use: the wall time a caller waits);
- ``vector_env_reset_us``: an episode's start, per vehicle (its trial drawn, its plant,
  controller and layer built, its rows filled): what an autoreset adds once an episode, 600
  vehicle-steps of Hover-v0.

    python3 -m trisitl.bench.vector_env            # and RotorPy's update before and after
    python3 -m trisitl.bench.vector_env --modes    # also every control mode and the Newton resolver, N = 4096
    python3 -m trisitl.bench.vector_env --single   # also one single environment's step in every mode

Measured, never asserted in a test.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

VECTOR_KEYS = (
    "vector_env_step_us_1",
    "vector_env_step_us_256",
    "vector_env_step_us_4096",
    "vector_env_wall_us_256",
    "vector_env_wall_us_4096",
    "vector_env_reset_us",
)
FULL_STEPS = {1: 590, 256: 590, 4096: 300}  # within Hover-v0's 600-step episode
QUICK_STEPS = {1: 200, 256: 60}  # (--quick: no N = 4096, whose 4096 episode starts take seconds)


def time_vector(n: int, steps: int, threads: int | None = 1, seed: int = 0, **options) -> dict:
    """An episode start of ``n`` vehicles, then ``steps`` steps after one untimed step; wall and CPU
    us per vehicle-step (and per vehicle's episode start)."""
    import gymnasium

    import trisitl.rl  # noqa: F401  (registers the environments)

    env = gymnasium.make_vec("trisitl/Hover-v0", num_envs=n, threads=threads, **options)
    t0 = time.perf_counter()
    env.reset(seed=seed)
    reset = time.perf_counter() - t0
    u = env.unwrapped
    hold = np.stack([e.hold_action() for e in u.envs]).astype(np.float32)  # type: ignore[attr-defined]
    rng = np.random.default_rng(seed)
    noise = (0.02 * rng.standard_normal((16, *hold.shape))).astype(np.float32)
    env.step(hold)
    ended = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(steps):
        _, _, terminated, truncated, _ = env.step(hold + noise[i % 16])
        ended += int(np.sum(terminated | truncated))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    threads_used = u.threads  # type: ignore[attr-defined]
    env.close()
    per = 1e6 / (steps * n)
    return {
        "vehicles": n,
        "steps": steps,
        "options": options,
        "threads": threads_used,
        "wall_us": wall * per,
        "cpu_us": cpu * per,
        "reset_us": reset * 1e6 / n,
        "episodes_ended": ended,
    }


def time_single(steps: int = 500, seed: int = 0, **options) -> dict:
    """One single environment (``gymnasium.make``): the median and mean us of ``steps`` steps, each
    timed, the hover action with a little noise."""
    import gymnasium

    import trisitl.rl  # noqa: F401  (registers the environments)

    env = gymnasium.make("trisitl/Hover-v0", **options)
    env.reset(seed=seed)
    hold = env.unwrapped.hold_action()  # type: ignore[attr-defined]
    rng = np.random.default_rng(seed)
    noise = (0.02 * rng.standard_normal((16, *hold.shape))).astype(np.float32)
    env.step(hold)
    ns = []
    for i in range(steps):
        t0 = time.perf_counter_ns()
        env.step(hold + noise[i % 16])
        ns.append(time.perf_counter_ns() - t0)
    env.close()
    ns.sort()
    return {"options": options, "median_us": ns[len(ns) // 2] / 1000.0, "mean_us": sum(ns) / len(ns) / 1000.0}


def measure(quick: bool = False) -> dict:
    """The suite's figures (:data:`VECTOR_KEYS`) and their details."""
    steps = QUICK_STEPS if quick else FULL_STEPS
    runs = {n: time_vector(n, s) for n, s in steps.items()}
    threaded = {} if quick else {n: time_vector(n, steps[n], threads=None) for n in (256, 4096)}
    result: dict = {f"vector_env_step_us_{n}": r["wall_us"] for n, r in runs.items()}
    result.update({f"vector_env_wall_us_{n}": r["wall_us"] for n, r in threaded.items()})
    result["vector_env_reset_us"] = runs[max(runs)]["reset_us"]
    result["details"] = {"vector_env": {"serial": list(runs.values()), "threaded": list(threaded.values())}}
    return result


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer steps (no autoreset inside the time)")
    p.add_argument("--modes", action="store_true", help="also every control mode at N = 4096, one thread")
    p.add_argument("--single", action="store_true", help="also one single environment's step in every control mode")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON to FILE")
    args = p.parse_args(argv)
    from trisitl.bench import rotorpy_reference

    def rotorpy() -> float | None:
        return rotorpy_reference.measure(calls=5000, record_seconds=4.0, plant_seconds=0.5, blocks=1)[
            "rotorpy_se3_update_us"
        ]

    load = os.getloadavg()
    before = rotorpy()
    result = measure(args.quick)
    if args.modes:
        from trisitl.rl.action_layers import CONTROL_MODES

        steps = (QUICK_STEPS if args.quick else FULL_STEPS)[4096]
        result["details"]["vector_env"]["modes"] = [time_vector(4096, steps, control_mode=m) for m in CONTROL_MODES] + [
            time_vector(4096, steps, resolver="newton")
        ]
    if args.single:
        from trisitl.rl.action_layers import CONTROL_MODES

        single = [time_single(control_mode=m) for m in CONTROL_MODES]
        single.append(time_single(control_mode="position", observation="ekf"))
        result["details"]["single_env"] = single
    after = rotorpy()
    ref = None if before is None or after is None else 0.5 * (before + after)
    result["rotorpy_se3_update_us"] = ref
    result["rotorpy_before_after_us"] = [before, after]
    result["loadavg"] = [load, os.getloadavg()]
    v = result["details"]["vector_env"]
    for d in v["serial"] + v["threaded"] + v.get("modes", []):
        ratio = "" if ref is None else f" = {d['wall_us'] / ref:.4f} of RotorPy's update"
        print(
            f"N={d['vehicles']:5d} {d['options'] or ''} threads {d['threads']}: {d['wall_us']:.3f} us wall, "
            f"{d['cpu_us']:.3f} us CPU a vehicle-step{ratio}; an episode start {d['reset_us']:.0f} us a vehicle"
        )
    for d in result["details"].get("single_env", []):
        ratio = "" if ref is None else f" = {d['median_us'] / ref:.3f} of RotorPy's update"
        print(f"single environment {d['options']}: {d['median_us']:.1f} us a step (median){ratio}")
    print(f"RotorPy SE3Control.update: {before} us before, {after} us after; load {load}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
