"""Train a hover policy with Stable-Baselines3 PPO on ``trisitl/Hover-v0`` (docs/rl.md, "From the
environment to the autopilot").

The agent acts through the position layer (a NED setpoint, the origin +-5 m per axis) and observes
the truth. Every episode starts off the hover point (the spec's ``[initial]``: up to 2 m north and
east, 1 m down, 0.5 m/s), so the policy learns to bring the vehicle back and hold it there.
Writes into ``--out``:

- ``policy.zip``: the PPO policy (``PPO.load``), what ``fly_policy_mavsdk.py`` flies;
- ``learning_curve.csv``: one row per training episode (timesteps at its end, its return and
  length, the wall time);
- ``learning_curve.png``: the return against timesteps;
- ``summary.json``: the budget, the wall time, the last episodes' mean return, and a deterministic
  evaluation of the policy against the hold action (the hover point as the setpoint, always) on
  the same seeded episodes.

    python3 -m pip install 'trisitl[rl-train]'      # Stable-Baselines3 (and PyTorch), matplotlib
    python3 examples/rl/train_hover.py --out runs/rl-hover
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import gymnasium
import numpy as np

import trisitl.rl  # noqa: F401  (registers the environments)

ENV_ID = "trisitl/Hover-v0"
# the episodes' draws (docs/rl.md, "Domain randomisation"): the start off the hover point
RANDOMISE = {
    "initial": {
        "x": {"uniform": [-2.0, 2.0]},
        "y": {"uniform": [-2.0, 2.0]},
        "z": {"uniform": [-1.0, 1.0]},
        "vx": {"uniform": [-0.5, 0.5]},
        "vy": {"uniform": [-0.5, 0.5]},
        "vz": {"uniform": [-0.5, 0.5]},
    }
}
ENV_KWARGS = {"control_mode": "position", "observation": "truth", "randomise": RANDOMISE}
EVAL_SEEDS = range(10_000, 10_020)  # the evaluation's episodes: none of them a training seed's
SETTLED_S = 5.0  # s: the evaluation's hover error is over the episode from here on


def make_env() -> gymnasium.Env:
    return gymnasium.make(ENV_ID, **ENV_KWARGS)


def evaluate(act, seeds=EVAL_SEEDS) -> dict:
    """Fly ``act(obs, env) -> action`` over one episode per seed: the mean return, and the mean
    distance from the hover point after SETTLED_S."""
    env = make_env()
    returns, errors, lost = [], [], 0
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        total, settled, done = 0.0, [], False
        while not done:
            obs, reward, terminated, truncated, info = env.step(act(obs, env))
            total += reward
            if info["t"] >= SETTLED_S:
                settled.append(info["position_error_m"])
            lost += bool(info["lost"])
            done = terminated or truncated
        returns.append(total)
        errors.append(float(np.mean(settled)) if settled else float("nan"))
    env.close()
    return {
        "episodes": len(returns),
        "mean_return": float(np.mean(returns)),
        "std_return": float(np.std(returns)),
        "mean_hover_error_m": float(np.mean(errors)),
        "lost": lost,
    }


def plot(rows: list[dict], path: Path, references: dict[str, float] | None = None, window: int = 20) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([r["timesteps"] for r in rows])
    ret = np.array([r["return"] for r in rows])
    fig, ax = plt.subplots(figsize=(7.0, 3.8), dpi=120)
    ax.plot(steps, ret, ".", ms=3, alpha=0.35, color="tab:blue", label="episode")
    if len(ret) >= window:
        mean = np.convolve(ret, np.ones(window) / window, mode="valid")
        ax.plot(steps[window - 1 :], mean, color="tab:blue", lw=2, label=f"mean of {window}")
    for (name, value), style in zip((references or {}).items(), ("-.", ":")):
        ax.axhline(value, color="k", lw=1.0, ls=style, label=f"{name}: {value:.2f}")
    ax.set_xlabel("timesteps (1/60 s of flight each)")
    ax.set_ylabel("episode return")
    ax.set_title(f"PPO on {ENV_ID}, position layer, truth, randomised start")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("runs/rl-hover"), help="output folder")
    ap.add_argument("--steps", type=int, default=300_000, help="training timesteps (all envs together)")
    ap.add_argument("--envs", type=int, default=4, help="environments stepped side by side (DummyVecEnv)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--figure", type=Path, help="also write the learning curve PNG here")
    args = ap.parse_args(argv)

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)  # a small MLP: one thread is as fast and leaves the other cores alone
    rows: list[dict] = []
    t0 = time.perf_counter()

    class Episodes(BaseCallback):
        """Every finished episode's return (SB3's Monitor puts it in the step's info)."""

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                ep = info.get("episode")
                if ep is not None:
                    rows.append(
                        {
                            "timesteps": self.num_timesteps,
                            "return": float(ep["r"]),
                            "length": int(ep["l"]),
                            "wall_s": time.perf_counter() - t0,
                        }
                    )
            return True

    venv = make_vec_env(ENV_ID, n_envs=args.envs, seed=args.seed, env_kwargs=ENV_KWARGS)
    # PPO's defaults but for the discount (0.995: a horizon of 200 steps, 3.3 s, about the return to the
    # hover point from 2 m off) and the initial exploration noise (std e^-1.5 = 0.22 of the action: +-1.1 m
    # of setpoint, not +-5 m)
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=1024,
        batch_size=256,
        n_epochs=10,
        gamma=0.995,
        learning_rate=3e-4,
        policy_kwargs={"net_arch": [64, 64], "log_std_init": -1.5},
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    model.learn(total_timesteps=args.steps, callback=Episodes())
    wall = time.perf_counter() - t0
    venv.close()

    args.out.mkdir(parents=True, exist_ok=True)
    model.save(args.out / "policy.zip")
    with (args.out / "learning_curve.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["timesteps", "return", "length", "wall_s"])
        w.writeheader()
        w.writerows(rows)

    def policy(obs, env):
        return model.predict(obs, deterministic=True)[0]

    def hold(obs, env):
        return env.unwrapped.hold_action()

    last = [r["return"] for r in rows[-20:]]
    summary: dict = {
        "env": ENV_ID,
        "env_kwargs": ENV_KWARGS,
        "seed": args.seed,
        "envs": args.envs,
        "timesteps": int(model.num_timesteps),
        "episodes": len(rows),
        "wall_s": round(wall, 1),
        "final_mean_return": float(np.mean(last)) if last else None,
        "final_mean_return_episodes": len(last),
        "first_mean_return": float(np.mean([r["return"] for r in rows[:20]])) if rows else None,
        "evaluation": {"policy": evaluate(policy), "hold_action": evaluate(hold), "settled_after_s": SETTLED_S},
    }
    ev = summary["evaluation"]
    refs = {
        "the policy, deterministic (evaluation)": ev["policy"]["mean_return"],
        "the hold action (evaluation)": ev["hold_action"]["mean_return"],
    }
    plot(rows, args.out / "learning_curve.png", refs)
    if args.figure is not None:
        plot(rows, args.figure, refs)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps({k: v for k, v in summary.items() if k != "env_kwargs"}, indent=2))
    return summary


if __name__ == "__main__":
    main()
