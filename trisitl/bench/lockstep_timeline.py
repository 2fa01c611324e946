"""The lockstep's critical path as a timeline: when each side of a step happens, on one clock.

    python3 -m trisitl.bench.lockstep_timeline [--seconds 4] [--estimator ekf] [--sensor-noise default]

The same two forked processes as :mod:`trisitl.bench.lockstep_profile` (the plant
and the autopilot, hovering in Hold), but instead of summing stages each
process stamps the moments of every step with ``time.perf_counter_ns`` (the
monotonic clock, the same in both processes), keyed by the step's plant
``time_usec``. Merged, they give the serial path of a step piece by piece:

- ``hop_to_autopilot``: the plant's ``sendto`` returned -> the autopilot's wait
  returned (the loopback hop and the wake-up; ``autopilot_late`` counts the
  steps whose datagram arrived while the autopilot was still busy with the
  previous one, and the mean of how long it was);
- ``autopilot_read``: wait returned -> the sample's handler entered (recvfrom, parse);
- ``autopilot_answer``: handler entered -> the answer's ``sendto`` returned (estimator IMU step, flight
  controller, pack);
- ``hop_to_plant``: the answer's ``sendto`` returned -> the plant's wait returned;
- ``plant_apply``: the plant's wait returned -> the controls applied (recvfrom, parse, checks);
- ``plant_physics``: -> ``advance`` returned (the step's physics);
- ``plant_send``: -> the next datagram's ``sendto`` returned (sensors, message fill, pack, sendto);

and off the path, while the plant works: ``autopilot_after`` (answer sent -> the handler returned:
aiding, telemetry) and ``autopilot_tail`` (-> back in the wait: ground-station links, housekeeping).
Each figure is the median over the steps of the window (and the mean in brackets); the step period
is the median of the plant's send-to-send.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import tempfile
import time
from pathlib import Path

from trisitl.bench.lockstep_profile import INSTANCE

PHASES = 250  # steps of the plant's 1 s cycle (250 Hz): the phase of a step, as telemetry and aiding see it


def _plant(args, q):
    from sitl_plant import bridge as b
    from sitl_plant.sensors import noise_config
    from trisitl_foundation.airframe import load_airframe

    core = b.PlantCore(load_airframe(), noise=noise_config(args.sensor_noise), seed=0)
    br = b.PlantBridge(core, INSTANCE, speed=float("inf"), quiet=True)
    pc = time.perf_counter_ns
    ev = {"sent": {}, "ready": {}, "applied": {}, "physics": {}}
    sent, ready, applied, physics = ev["sent"], ev["ready"], ev["applied"], ev["physics"]
    on, posted = [False], []
    send_bytes, wait, apply, advance = br.link.send_bytes, br._peer_wait.wait, core.apply_controls, core.advance

    def w_send(buf, addr=None):
        send_bytes(buf, addr)
        if on[0]:
            sent.setdefault(core.time_usec, pc())

    def w_wait(timeout):
        r = wait(timeout)
        if r and on[0]:
            ready.setdefault(core.time_usec, pc())
        return r

    def w_apply(controls):
        apply(controls)
        if on[0]:
            applied[core.time_usec] = pc()

    def w_advance():
        t = core.time_usec
        advance()
        if on[0]:
            physics[t] = pc()
        sim = core.time_usec * 1e-6  # the autopilot's clock (its t counts from the plant's first time_usec)
        if sim >= args.start - 0.1 and not on[0] and not posted:
            on[0] = True
        elif sim >= args.start + args.seconds and on[0]:  # the autopilot stops at that sample
            on[0] = False
            posted.append(True)
            q.put(("plant", ev))  # and the plant waits for it (re-sending) until the parent stops it

    br.link.send_bytes, br._peer_wait.wait, core.apply_controls, core.advance = w_send, w_wait, w_apply, w_advance
    br.run()


def _autopilot(args, q):
    from autopilot.mavlink.node import AutopilotNode
    from autopilot.system.modes import Mode
    from trisitl_foundation import mavlink_io
    from trisitl_foundation.airframe import load_airframe

    pc = time.perf_counter_ns
    ev = {"ready": {}, "start": {}, "sent": {}, "done": {}, "idle": {}}
    ready, start, sent, done, idle = ev["ready"], ev["start"], ev["sent"], ev["done"], ev["idle"]
    last = {"ready": 0, "key": None}
    on = [False]
    wait = mavlink_io.PeerWait.wait

    def w_wait(self, timeout):
        k = last["key"]
        if on[0] and k is not None and k not in idle:
            idle[k] = pc()
        r = wait(self, timeout)
        last["ready"] = pc()
        return r

    mavlink_io.PeerWait.wait = w_wait  # this process's only: the node's waiter is made in run()
    overrides = {"TRI_ESTIMATOR": 1 if args.estimator == "ekf" else 0}
    node = AutopilotNode(
        load_airframe(), INSTANCE, Path(tempfile.mkdtemp()), overrides, None, busy_poll=args.busy_poll, quiet=True
    )
    fc, hil = node.fc, node.hil
    on_sensor, send = hil.on_hil_sensor, node.plant.send

    def w_on_sensor(m, gps=None, plant_time_usec=None):
        k = m.time_usec if plant_time_usec is None else plant_time_usec
        if on[0]:
            ready[k], start[k] = last["ready"], pc()
        last["key"] = k
        on_sensor(m, gps, plant_time_usec)
        if on[0]:
            done[k] = pc()

    def w_send(msg, addr=None):
        r = send(msg, addr)
        if on[0] and last["key"] is not None:
            sent.setdefault(last["key"], pc())
        return r

    hil.on_hil_sensor, node.plant.send = w_on_sensor, w_send
    state = {"phase": 0}
    after = hil.after_step

    def after_step(t):
        after(t)
        ph = state["phase"]
        if ph == 0 and t > 3.0 and not fc.preflight_problems():
            assert fc.arm().ok and fc.nav_commands.takeoff().ok
            state["phase"] = 1
        elif ph == 1 and fc.mode is Mode.HOLD:
            state["phase"] = 2
        elif ph == 2 and t >= args.start:
            on[0] = True
            state["phase"] = 3
        elif ph == 3 and t >= args.start + args.seconds:
            on[0] = False
            q.put(("autopilot", ev))
            node.stop()

    hil.after_step = after_step
    node.run()


def _median_mean(values):
    return (statistics.median(values), statistics.fmean(values)) if values else (float("nan"), float("nan"))


def analyse(plant: dict, auto: dict) -> dict:
    """The per-step pieces (us, median and mean) from both processes' stamps."""
    keys = sorted(set(auto["sent"]) & set(plant["sent"]) & set(plant["ready"]) & set(plant["applied"]))
    period = sorted(plant["sent"])
    pieces: dict[str, list[float]] = {
        k: []
        for k in (
            "hop_to_autopilot",
            "autopilot_read",
            "autopilot_answer",
            "hop_to_plant",
            "plant_apply",
            "plant_physics",
            "plant_send",
            "autopilot_after",
            "autopilot_tail",
        )
    }
    late = []
    by_phase: dict[int, list[float]] = {}  # step index mod PHASES -> the autopilot's work after the answer, ns
    lateness: dict[int, list[float]] = {}
    dt = period[1] - period[0]  # the step, us (the keys are the plant's time_usec)
    for k in keys:
        if k not in auto["ready"] or k not in plant["physics"] or (k + dt) not in plant["sent"]:
            continue
        p_sent = plant["sent"][k]
        a_ready = auto["ready"][k]
        prev_idle = auto["idle"].get(k - dt)
        phase = (k // dt) % PHASES
        if prev_idle is not None and prev_idle > p_sent:
            late.append(prev_idle - p_sent)
            lateness.setdefault((phase - 1) % PHASES, []).append(prev_idle - p_sent)  # the step that ran long
            pieces["hop_to_autopilot"].append(a_ready - prev_idle)
        else:
            pieces["hop_to_autopilot"].append(a_ready - p_sent)
        pieces["autopilot_read"].append(auto["start"][k] - a_ready)
        pieces["autopilot_answer"].append(auto["sent"][k] - auto["start"][k])
        pieces["hop_to_plant"].append(plant["ready"][k] - auto["sent"][k])
        pieces["plant_apply"].append(plant["applied"][k] - plant["ready"][k])
        pieces["plant_physics"].append(plant["physics"][k] - plant["applied"][k])
        pieces["plant_send"].append(plant["sent"][k + dt] - plant["physics"][k])
        pieces["autopilot_after"].append(auto["done"][k] - auto["sent"][k])
        if k in auto["idle"]:
            pieces["autopilot_tail"].append(auto["idle"][k] - auto["done"][k])
            by_phase.setdefault(phase, []).append(auto["idle"][k] - auto["sent"][k])
    steps = [plant["sent"][b] - plant["sent"][a] for a, b in zip(period, period[1:])]
    out = {"steps": len(keys), "step_us": _median_mean([s / 1000 for s in steps])}
    for name, v in pieces.items():
        out[name] = _median_mean([x / 1000 for x in v])
    out["autopilot_late"] = {"steps": len(late), "mean_us": statistics.fmean(late) / 1000 if late else 0.0}
    # the steps of the 1 s cycle whose after-answer work makes the next sample wait: where to look
    out["late_phases"] = sorted(
        (
            (ph, len(v), statistics.fmean(v) / 1000, statistics.fmean(by_phase.get(ph, [0])) / 1000)
            for ph, v in lateness.items()
        ),
        key=lambda x: -x[1] * x[2],
    )[:8]
    return out


def measure(seconds: float = 4.0, estimator: str = "ekf", sensor_noise: str = "default", busy_poll: bool = False):
    a = argparse.Namespace(
        seconds=seconds, estimator=estimator, sensor_noise=sensor_noise, start=14.0, busy_poll=busy_poll
    )
    q: mp.Queue = mp.Queue()
    pa = mp.Process(target=_autopilot, args=(a, q), daemon=True)
    pa.start()
    time.sleep(0.5)
    pp = mp.Process(target=_plant, args=(a, q), daemon=True)
    pp.start()
    got: dict = {}
    try:
        while len(got) < 2:
            name, ev = q.get(timeout=180)
            got[name] = ev
    finally:
        pa.join(10)
        for p in (pp, pa):
            if p.is_alive():
                p.terminate()
    return analyse(got["plant"], got["autopilot"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--estimator", choices=("groundtruth", "ekf"), default="ekf")
    ap.add_argument("--sensor-noise", default="default")
    ap.add_argument("--busy-poll", action="store_true", help="the autopilot spins only")
    a = ap.parse_args()
    r = measure(a.seconds, a.estimator, a.sensor_noise, a.busy_poll)
    print(
        f"{r['steps']} steps; step {r['step_us'][0]:.1f} us median ({r['step_us'][1]:.1f} mean) = "
        f"{4000.0 / r['step_us'][0]:.1f}x"
    )
    serial = 0.0
    for name in (
        "hop_to_autopilot",
        "autopilot_read",
        "autopilot_answer",
        "hop_to_plant",
        "plant_apply",
        "plant_physics",
        "plant_send",
    ):
        med, mean = r[name]
        serial += med
        print(f"  {name:18s} {med:7.1f} us  ({mean:.1f})")
    print(f"  {'(sum of medians)':18s} {serial:7.1f} us")
    for name in ("autopilot_after", "autopilot_tail"):
        med, mean = r[name]
        print(f"  off path: {name:16s} {med:7.1f} us  ({mean:.1f})")
    late = r["autopilot_late"]
    print(f"  autopilot still busy when the sample came: {late['steps']} steps, {late['mean_us']:.1f} us on average")
    for ph, n, mean_late, after in r["late_phases"]:
        print(
            f"    after step {ph:3d} of each second: {n} times late, {mean_late:.1f} us; its after-answer work "
            f"{after:.1f} us"
        )


if __name__ == "__main__":
    main()
