"""Fly a policy trained on ``trisitl/Hover-v0``'s position layer (``train_hover.py``) on the SITL
vehicle, through MAVSDK's offboard interface (docs/rl.md, "From the environment to the autopilot").

The vehicle is ``trisitl run``'s (the default preset: the EKF on the plant's sensor models, the
autopilot's controller at 250 Hz). The script connects as MAVSDK does (the 4.x native binding, the
API port 14540 + instance), arms, takes off to ``--altitude``, and starts offboard with a position
setpoint ``--offset`` away from the hover point, where the vehicle settles first. Then the policy
flies: every control step (``--rate``, the environment's 60 Hz) it builds the environment's
observation from the telemetry (:func:`trisitl.rl.observation.observation_from_telemetry`: the
position and velocity errors from the hover point, the attitude, the body rates, the reference's
velocity (zero) and the previous action), asks the policy (deterministic) and sends the action
through the position layer's scaling (:func:`trisitl.rl.action_layers.position_setpoint`) as a
``set_position_ned`` setpoint, heading north as the environment's layer flies. After
``--duration`` s it stops offboard (Hold) and lands.

The hover point is the task's origin: the environment's episodes hold (0, 0, 0) NED, so here the
origin is the point ``--altitude`` m above the takeoff point in the autopilot's local NED frame
(north and east where the takeoff ended, down the ground's local down minus the altitude).

Writes into ``--out``: ``flight.csv`` (every step of the offset and the policy phases: the vehicle's
local NED position, its error from the hover point, the velocity, the action and the setpoint),
``flight.png`` (the error against time, with the same policy flown in the environment from the same
start) and ``flight_summary.json`` (the hover error after ``--settle`` s of the policy).

    trisitl run &                                      # the vehicle, real time (instance 0)
    python3 examples/rl/fly_policy_mavsdk.py runs/rl-hover/policy.zip --out runs/rl-hover/sitl
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import json
import math
import time
from pathlib import Path

import numpy as np

from trisitl.rl.action_layers import ActionScales, position_action, position_setpoint
from trisitl.rl.observation import observation_from_telemetry

STEP_TIMEOUT = 60.0  # s of wall time for any one wait
FIELDS = [
    "phase",
    "t_s",
    "north_m",
    "east_m",
    "down_m",
    "error_north_m",
    "error_east_m",
    "error_down_m",
    "error_m",
    "vn_m_s",
    "ve_m_s",
    "vd_m_s",
    "a_north",
    "a_east",
    "a_down",
    "setpoint_north_m",
    "setpoint_east_m",
    "setpoint_down_m",
]


async def until(what: str, probe, timeout: float = STEP_TIMEOUT, period: float = 0.05):
    """Poll ``probe()`` until it returns something truthy, or fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = await asyncio.wait_for(probe(), 5.0)
        if value:
            return value
        await asyncio.sleep(period)
    raise TimeoutError(f"timed out after {timeout:g} s waiting for {what}")


async def fly(args, policy) -> tuple[list[dict], dict]:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    r = args.position_range
    rows: list[dict] = []
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        url = f"udpin://0.0.0.0:{14540 + args.instance}"
        await asyncio.wait_for(sdk.add_any_connection(url), 10)
        drone = await asyncio.wait_for(sdk.first_autopilot(timeout_s=30.0), 35)
        if drone is None:
            raise RuntimeError(f"no autopilot on {url}: is `trisitl run --instance {args.instance}` running?")
        telemetry, action, offboard = TelemetryAsync(drone), ActionAsync(drone), OffboardAsync(drone)
        # the observation's telemetry at the control rate (the API link streams both at 30 Hz by default)
        await asyncio.wait_for(telemetry.set_rate_position_velocity_ned(args.rate), 10)
        await asyncio.wait_for(telemetry.set_rate_attitude_quaternion(args.rate), 10)

        async def healthy():
            h = await telemetry.health()
            return h.is_global_position_ok and h.is_local_position_ok and h.is_home_position_ok

        await until("health: global/local position and home", healthy)
        ground = (await asyncio.wait_for(telemetry.position_velocity_ned(), 5)).position
        await asyncio.wait_for(action.set_takeoff_altitude(args.altitude), 10)
        await asyncio.wait_for(action.arm(), 10)
        await asyncio.wait_for(action.takeoff(), 10)
        print(f"armed, taking off to {args.altitude:g} m")

        async def took_off():  # PX4 switches to Hold when the takeoff is done
            return await telemetry.in_air() and await telemetry.flight_mode() == FlightMode.HOLD

        await until("the takeoff to end in Hold", took_off, timeout=90)
        p = (await asyncio.wait_for(telemetry.position_velocity_ned(), 5)).position
        origin = (p.north_m, p.east_m, ground.down_m - args.altitude)
        start = tuple(o + d for o, d in zip(origin, args.offset))
        print(f"hover point (the origin) {tuple(round(c, 3) for c in origin)} NED; the policy starts at {start}")

        async def sample():
            pv = await telemetry.position_velocity_ned()
            q = await telemetry.attitude_quaternion()
            w = await telemetry.attitude_angular_velocity_body()
            pos = (pv.position.north_m, pv.position.east_m, pv.position.down_m)
            vel = (pv.velocity.north_m_s, pv.velocity.east_m_s, pv.velocity.down_m_s)
            return pos, vel, (q.w, q.x, q.y, q.z), (w.roll_rad_s, w.pitch_rad_s, w.yaw_rad_s)

        def record(phase: str, t: float, pos, vel, a, sp) -> None:
            e = [pos[i] - origin[i] for i in range(3)]
            rows.append(
                dict(
                    zip(
                        FIELDS,
                        [phase, round(t, 4), *pos, *e, math.sqrt(sum(c * c for c in e)), *vel, *a, *sp],
                    )
                )
            )

        # offboard at the start point: the disturbance the policy flies back from
        await asyncio.wait_for(offboard.set_position_ned(PositionNedYaw(*start, 0.0)), 5)
        await asyncio.wait_for(offboard.start(), 15)
        t0 = time.monotonic()
        held_since = None
        while True:
            t = time.monotonic() - t0
            if t > STEP_TIMEOUT:
                raise TimeoutError(f"the vehicle did not settle at {start}")
            pos, vel, _, _ = await sample()
            record("offset", t, pos, vel, (math.nan,) * 3, start)
            await offboard.set_position_ned(PositionNedYaw(*start, 0.0))
            near = math.dist(pos, start) < 0.1 and math.hypot(*vel) < 0.1
            if not near:
                held_since = None
            elif held_since is None:
                held_since = t
            if held_since is not None and t - held_since >= args.hold:
                break
            await asyncio.sleep(1.0 / args.rate)
        print(f"settled at the start point after {t:.1f} s; the policy flies for {args.duration:g} s")

        # the policy: the environment's observation, its action through the position layer's scaling
        last = position_action(origin, origin, r)  # the environment's previous action after reset: the hold action
        period = 1.0 / args.rate
        t_policy = time.monotonic()
        k, late = 0, 0
        while True:
            t = time.monotonic() - t_policy
            if t >= args.duration:
                break
            pos, vel, q, w = await sample()
            obs = observation_from_telemetry(pos, vel, q, w, origin, (0.0, 0.0, 0.0), last)
            a = np.clip(np.asarray(policy(obs), dtype=np.float64), -1.0, 1.0)
            sp = position_setpoint(a, origin, r)
            await offboard.set_position_ned(PositionNedYaw(*sp, 0.0))
            last = a.astype(np.float32)
            record("policy", t, pos, vel, [float(c) for c in a], sp)
            k += 1
            delay = t_policy + k * period - time.monotonic()
            if delay > 0.0:
                await asyncio.sleep(delay)
            else:
                late += 1
        steps = k

        await asyncio.wait_for(offboard.stop(), 15)
        await asyncio.wait_for(action.land(), 10)
        print("landing")

        async def disarmed():
            return not await telemetry.armed()

        await until("the disarm after landing", disarmed, timeout=90)
        print("landed and disarmed")
    info = {
        "origin_ned_m": origin,
        "offset_m": list(args.offset),
        "policy_steps": steps,
        "policy_rate_hz": steps / args.duration,
        "late_steps": late,
    }
    return rows, info


def fly_in_env(policy, args) -> dict:
    """The same policy in ``trisitl/Hover-v0`` (the training's environment) from the same start, at
    rest: what the SITL flight is compared with."""
    import gymnasium

    import trisitl.rl  # noqa: F401  (registers the environments)

    o = args.offset
    env = gymnasium.make(
        "trisitl/Hover-v0",
        control_mode="position",
        observation="truth",
        episode_s=args.duration,
        action_scales={"position_range": args.position_range},
        randomise={"initial": {"x": o[0], "y": o[1], "z": o[2]}},
    )
    obs, _ = env.reset(seed=0)
    t, err = [0.0], [list(obs[:3])]
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        t.append(info["t"])
        err.append(list(obs[:3]))  # the position error from the hover point (truth)
        done = terminated or truncated
    env.close()
    return {"t": np.array(t), "error": np.array(err)}


def hover_error(rows: list[dict], settle: float) -> dict:
    e = np.array([r["error_m"] for r in rows if r["phase"] == "policy" and r["t_s"] >= settle])
    return {
        "after_s": settle,
        "samples": int(e.size),
        "mean_m": float(e.mean()),
        "rms_m": float(np.sqrt((e**2).mean())),
        "max_m": float(e.max()),
    }


def plot(rows: list[dict], env_flight: dict | None, path: Path, settle: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pol = [r for r in rows if r["phase"] == "policy"]
    t = np.array([r["t_s"] for r in pol])
    e = np.array([[r["error_north_m"], r["error_east_m"], r["error_down_m"]] for r in pol])
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(7.5, 5.6), dpi=120, sharex=True)
    colours = ("tab:blue", "tab:orange", "tab:green")
    for i, (name, c) in enumerate(zip(("north", "east", "down"), colours)):
        ax.plot(t, e[:, i], color=c, lw=1.6, label=f"{name} (SITL, the EKF's estimate)")
        if env_flight is not None:
            ax.plot(env_flight["t"], env_flight["error"][:, i], color=c, lw=1.0, ls="--", alpha=0.8)
    if env_flight is not None:
        ax.plot([], [], color="grey", ls="--", label="the same policy in Hover-v0")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylabel("error from the hover point (m)")
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    ax.set_title("PPO hover policy flying the SITL vehicle through MAVSDK offboard")
    ax2.semilogy(t, np.maximum(np.linalg.norm(e, axis=1), 1e-3), color="k", lw=1.4, label="SITL")
    if env_flight is not None:
        en = np.linalg.norm(env_flight["error"], axis=1)
        ax2.semilogy(env_flight["t"], np.maximum(en, 1e-3), color="grey", ls="--", lw=1.0, label="Hover-v0")
    ax2.axvline(settle, color="tab:red", lw=0.8, ls=":", label=f"settled ({settle:g} s)")
    ax2.set_xlabel("time since the policy took over (s)")
    ax2.set_ylabel("|error| (m)")
    ax2.grid(alpha=0.3, which="both")
    ax2.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def _triple(text: str) -> tuple[float, float, float]:
    n, e, d = (float(c) for c in text.split(","))
    return n, e, d


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("policy", type=Path, help="the policy (policy.zip of train_hover.py)")
    ap.add_argument("--instance", type=int, default=0, help="the vehicle's instance (trisitl run --instance)")
    ap.add_argument("--altitude", type=float, default=3.0, help="takeoff altitude, m: the hover point's")
    ap.add_argument(
        "--offset", type=_triple, default=(1.5, -1.0, 0.5), help="N,E,D m: the policy's start from the hover point"
    )
    ap.add_argument("--hold", type=float, default=2.0, help="s held at the start point before the policy flies")
    ap.add_argument("--duration", type=float, default=20.0, help="s the policy flies")
    ap.add_argument("--rate", type=float, default=60.0, help="control steps per second (the environment's 60 Hz)")
    ap.add_argument("--settle", type=float, default=8.0, help="the hover error is taken from this s of the policy on")
    ap.add_argument(
        "--position-range",
        type=float,
        default=ActionScales().position_range,
        help="m: the position layer's scale (the environment's action_scales position_range)",
    )
    ap.add_argument("--out", type=Path, default=Path("runs/rl-hover/sitl"), help="output folder")
    ap.add_argument("--figure", type=Path, help="also write the flight's PNG here")
    ap.add_argument("--no-env", action="store_true", help="do not fly the policy in Hover-v0 for comparison")
    ap.add_argument("--verbose", action="store_true", help="print MAVSDK's own log")
    args = ap.parse_args(argv)

    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    model = PPO.load(args.policy, device="cpu")

    def policy(obs):
        return model.predict(obs, deterministic=True)[0]

    import mavsdk

    sdk_lines: list[str] = []

    def on_line(level, message, file, line) -> bool:  # MAVSDK's own log: kept, and shown only on a failure
        sdk_lines.append(f"[{level.name}] {message}")
        del sdk_lines[:-40]
        return not args.verbose

    mavsdk.log_subscribe(on_line)
    try:
        rows, info = asyncio.run(fly(args, policy))
    except Exception:
        print("MAVSDK's last log lines:\n" + "\n".join(sdk_lines))
        raise
    finally:
        mavsdk.log_unsubscribe()
    env_flight = None if args.no_env else fly_in_env(policy, args)
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "flight.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        w.writerows(rows)
    summary = {**info, "hover_error": hover_error(rows, args.settle)}
    if env_flight is not None:
        en = np.linalg.norm(env_flight["error"], axis=1)
        summary["env_hover_error_m"] = float(en[env_flight["t"] >= args.settle].mean())
    plot(rows, env_flight, args.out / "flight.png", args.settle)
    if args.figure is not None:
        plot(rows, env_flight, args.figure, args.settle)
    (args.out / "flight_summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    return summary


if __name__ == "__main__":
    main()
