"""The native vector environment's speed: what a vehicle-step costs for N vehicles in one env.

A vehicle-step is one environment step of one vehicle (1/60 s of flight: the action layer, four
plant steps, the observation, the reward and the episode's end). ``gymnasium.make_vec(
"trisitl/Hover-v0", num_envs=N)`` in its default ``position`` mode on the truth, each vehicle
asked for its hover point with a little noise (the whole controller, the setpoint tracker and
the Newton resolver at work), run past one episode's end so every vehicle's autoreset (its next
trial drawn, its plant and controller built) is in the time:

- ``vector_env_step_us_N``: wall time per vehicle-step on one thread (``threads=1``), which is
  its CPU cost, for N = 1, 256 and 4096;
- ``vector_env_wall_us_4096``: the same on the default threads (one block a core).

    python3 -m trisitl.bench.vector_env                 # and RotorPy's update before and after
    python3 -m trisitl.bench.vector_env --modes          # every control mode at N = 4096

Measured, never asserted in a test.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

VECTOR_KEYS = ("vector_env_step_us_1", "vector_env_step_us_256", "vector_env_step_us_4096", "vector_env_wall_us_4096")
FULL_STEPS = {1: 1300, 256: 700, 4096: 640}  # past the 600 steps of one Hover-v0 episode: every vehicle autoresets
QUICK_STEPS = {1: 300, 256: 100, 4096: 40}  # (no autoreset: the episodes' starts are then outside the time)


def time_vector(n: int, steps: int, threads: int | None = 1, mode: str = "position", seed: int = 0) -> dict:
    """``steps`` steps of ``n`` vehicles after one untimed step; wall and CPU us per vehicle-step."""
    import gymnasium

    import trisitl.rl  # noqa: F401  (registers the environments)

    env = gymnasium.make_vec("trisitl/Hover-v0", num_envs=n, control_mode=mode, threads=threads)
    env.reset(seed=seed)
    u = env.unwrapped
    hold = np.stack([e.hold_action() for e in u.envs]).astype(np.float32)  # type: ignore[attr-defined]
    rng = np.random.default_rng(seed)
    noise = (0.02 * rng.standard_normal((16, *hold.shape))).astype(np.float32)
    env.step(hold)
    resets = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(steps):
        _, _, terminated, truncated, _ = env.step(hold + noise[i % 16])
        resets += int(np.sum(terminated | truncated))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    threads_used = u.threads  # type: ignore[attr-defined]
    env.close()
    per = 1e6 / (steps * n)
    return {
        "vehicles": n,
        "steps": steps,
        "mode": mode,
        "threads": threads_used,
        "wall_us": wall * per,
        "cpu_us": cpu * per,
        "episodes_ended": resets,
    }


def measure(quick: bool = False) -> dict:
    """The suite's figures (:data:`VECTOR_KEYS`) and their details."""
    steps = QUICK_STEPS if quick else FULL_STEPS
    runs = {n: time_vector(n, s) for n, s in steps.items()}
    threaded = time_vector(4096, steps[4096], threads=None)
    result: dict = {f"vector_env_step_us_{n}": r["wall_us"] for n, r in runs.items()}
    result["vector_env_wall_us_4096"] = threaded["wall_us"]
    result["details"] = {"vector_env": {"serial": list(runs.values()), "threaded": threaded}}
    return result


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer steps (no autoreset inside the time)")
    p.add_argument("--modes", action="store_true", help="also every control mode at N = 4096, one thread")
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
        result["details"]["vector_env"]["modes"] = [time_vector(4096, steps, mode=m) for m in CONTROL_MODES]
    after = rotorpy()
    ref = None if before is None or after is None else 0.5 * (before + after)
    result["rotorpy_se3_update_us"] = ref
    result["rotorpy_before_after_us"] = [before, after]
    result["loadavg"] = [load, os.getloadavg()]
    for d in (
        result["details"]["vector_env"]["serial"]
        + [result["details"]["vector_env"]["threaded"]]
        + result["details"]["vector_env"].get("modes", [])
    ):
        ratio = "" if ref is None else f" = {d['wall_us'] / ref:.4f} of RotorPy's update"
        print(
            f"N={d['vehicles']:5d} {d['mode']:9s} threads {d['threads']}: {d['wall_us']:.3f} us wall, "
            f"{d['cpu_us']:.3f} us CPU a vehicle-step{ratio} ({d['episodes_ended']} episodes ended)"
        )
    print(f"RotorPy SE3Control.update: {before} us before, {after} us after; load {load}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
