"""Where a lockstep step goes: per-stage wall time in both SITL processes, under the real lockstep.

    python3 -m trisitl.bench.lockstep_profile [--seconds 10] [--estimator ekf] [--sensor-noise default] [--ulog]

Starts the plant (``PlantBridge``, ``--speed max``) and the autopilot
(``AutopilotNode``, busy polling) in two forked processes on instance 107,
with thin ``perf_counter_ns`` wrappers around the stages of one step (about
0.2 us each, no cProfile). The autopilot arms and takes off by itself (no
ground station process: nothing else competes for the two cores); once in
Hold it times ``--seconds`` simulated seconds and both processes print the
mean microseconds per step of each stage.

Plant stages: ``messages`` (sensors + building the sample's message objects),
``pack`` (pymavlink packs the sample's 1-3 messages, joined into one datagram, and
the ground truth's), ``sendto`` (both datagrams), ``truth_after_send`` (the ground
truth's message filled after the sample went),
``wait`` (from the datagram sent to the answer handled: both hops, the
autopilot's answer path and the answer's parse), of which ``answer_parse``
(recvfrom + decode) and ``apply_controls``; ``physics`` (``advance``).
Autopilot stages: ``poll`` (the recvfrom + decode of a HIL datagram),
``ground_truth`` / ``estimator_imu`` (before the answer), ``fc_step``, ``answer``
(controls, HIL_ACTUATOR_CONTROLS built, packed, sent), ``estimator_aiding`` (mag, baro, GPS
and the covariance prediction, after the answer), ``after_step``
(missions, events, telemetry streams), ``gcs`` (GCS/API servicing), ``idle``
(from the step's end to the next HIL datagram read: both hops and the
plant's work). With ``--ulog`` the autopilot writes its ULog flight log
(from the arming on, into a temporary folder) and ``ulog`` is the logger's
sampling and its once-a-second write (part of ``after_step`` and ``gcs``).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

INSTANCE = 107


class Stages:
    def __init__(self):
        self.ns = defaultdict(int)
        self.n = defaultdict(int)
        self.on = False

    def watch_gc(self):
        """Time the garbage collector's passes (a stage of its own: it runs inside whatever allocates)."""
        import gc

        pc = time.perf_counter_ns
        start = [0]

        def cb(phase, info):
            if phase == "start":
                start[0] = pc()
            elif self.on:
                self.ns[f"gc_gen{info['generation']}"] += pc() - start[0]
                self.n[f"gc_gen{info['generation']}"] += 1

        gc.callbacks.append(cb)

    def wrap(self, obj, attr, name, nonempty=False):
        f = getattr(obj, attr)
        pc = time.perf_counter_ns
        ns, n = self.ns, self.n

        def w(*a, **k):
            t = pc()
            r = f(*a, **k)
            if self.on and (not nonempty or r):
                ns[name] += pc() - t
                n[name] += 1
            return r

        setattr(obj, attr, w)

    def as_dict(self, steps, wall_s) -> dict:
        """us per step of each stage (and the whole step), for ``trisitl bench``'s details."""
        return {
            "steps": steps,
            "us_per_step": round(wall_s / steps * 1e6, 1),
            "factor": round(steps * 0.004 / wall_s, 2),
            "stages_us": {k: round(self.ns[k] / steps / 1000, 1) for k in sorted(self.ns, key=lambda k: -self.ns[k])},
        }

    def report(self, title, steps, wall_s):
        self.last = self.as_dict(steps, wall_s)
        lines = [
            f"{title}: {steps} steps in {wall_s:.3f} s wall = {wall_s / steps * 1e6:.1f} us per step "
            f"({steps * 0.004 / wall_s:.1f}x)"
        ]
        for k in sorted(self.ns, key=lambda k: -self.ns[k]):
            lines.append(f"  {k:16s} {self.ns[k] / steps / 1000:8.1f} us/step  ({self.n[k] / steps:.2f} calls/step)")
        return "\n".join(lines)


def _plant(args, q):
    from sitl_plant import bridge as b
    from trisitl_foundation.airframe import load_airframe
    from sitl_plant.sensors import noise_config

    core = b.PlantCore(load_airframe(), noise=noise_config(args.sensor_noise), seed=0)
    br = b.PlantBridge(core, INSTANCE, speed=float("inf"), quiet=True)
    st = Stages()
    st.watch_gc()
    st.wrap(core, "wire_sample", "messages")
    st.wrap(core, "wire_truth", "truth_after_send")
    st.wrap(br.link, "pack", "pack")
    st.wrap(br.link, "send_bytes", "sendto")
    st.wrap(br.link, "parse_datagram", "answer_parse")
    st.wrap(core, "apply_controls", "apply_controls")
    st.wrap(core, "advance", "physics")
    adv, wait = core.advance, br._await_answer
    state = {"t0": None}
    pc = time.perf_counter_ns

    def advance():
        adv()
        if core.sim_seconds >= args.start and state["t0"] is None:
            st.on = True
            state.update(t0=time.perf_counter(), s0=core.step_index)

    def await_answer(timeout):
        t = pc()
        r = wait(timeout)
        if st.on:
            if r == b._STOPPED or (r == b._TIMEOUT and br.silent):  # the autopilot has stopped: its window
                st.on = False  # is over, so is ours, at its last answer (the silence after it is not a step's)
                st.ns["wait"] = state["wait_at_answer"]
                q.put(st.report("plant", state["steps_at_answer"], state["answered_at"] - state["t0"]))
                q.put(("plant", st.last))
                br.request_stop()
            else:  # answered, or a re-send after RESEND_STEPS (a late answer): waiting all the same
                st.ns["wait"] += pc() - t
                if r == b._ANSWERED:
                    st.n["wait"] += 1
                    state.update(
                        answered_at=time.perf_counter(),
                        wait_at_answer=st.ns["wait"],
                        steps_at_answer=core.step_index - state["s0"] + 1,
                    )
        return r

    br._await_answer = await_answer
    core.advance = advance
    br.run()


def _autopilot(args, q):
    from autopilot.mavlink.node import AutopilotNode
    from autopilot.system.modes import Mode
    from trisitl_foundation.airframe import load_airframe

    overrides = {"TRI_ESTIMATOR": 1 if args.estimator == "ekf" else 0}
    tmp = Path(tempfile.mkdtemp())
    node = AutopilotNode(
        load_airframe(),
        INSTANCE,
        tmp,
        overrides,
        None,
        busy_poll=True,
        quiet=True,
        ulog_root=tmp / "log" if args.ulog else None,
    )
    st = Stages()
    st.watch_gc()
    st.wrap(node.plant, "poll", "poll", nonempty=True)
    st.wrap(node.hil, "on_hil_state_quaternion", "ground_truth")
    st.wrap(node.estimator, "update_imu", "estimator_imu")  # before the answer
    for m in ("update_mag", "update_baro", "update_gps", "flush"):  # after it
        st.wrap(node.estimator, m, "estimator_aiding")
    st.wrap(node.fc, "step", "fc_step")
    st.wrap(node.plant, "send", "answer_send")
    st.wrap(node.hil, "after_step", "after_step")
    st.wrap(node.links, "service", "gcs")
    if node.ulog is not None:
        st.wrap(node.ulog, "step", "ulog")
        st.wrap(node.ulog, "flush", "ulog")
    fc = node.fc
    state = {"phase": 0}
    after = node.hil.after_step

    def after_step(t):
        after(t)
        ph = state["phase"]
        if os.environ.get("LP_DEBUG") and node.hil.steps % 1000 == 0:
            print("dbg", t, ph, fc.mode, fc.armed, fc.preflight_problems(), file=sys.stderr)
        if ph == 0 and t > 3.0 and not fc.preflight_problems():
            assert fc.arm().ok and fc.nav_commands.takeoff().ok
            state["phase"] = 1
        elif ph == 1 and fc.mode is Mode.HOLD:
            state.update(phase=2, t_on=max(t + 1.0, args.start + 1.0))  # t is 1 s ahead of the plant's sim_seconds
        elif ph == 2 and t >= state["t_on"]:
            st.on = True
            state.update(phase=3, t_off=t + args.seconds - 0.08, w0=time.perf_counter(), n0=node.hil.steps)
        elif ph == 3 and t >= state["t_off"]:
            st.on = False
            q.put(
                st.report("autopilot", node.hil.steps - state["n0"], time.perf_counter() - state["w0"])
                + f"\n  (hovering at {-fc.estimate.position[2]:.2f} m, mode {fc.mode.name})"
            )
            q.put(("autopilot", st.last))
            q.put(("t_on", state["t_on"]))
            node.stop()

    node.hil.after_step = after_step
    node.run()


def measure(
    seconds: float = 10.0, estimator: str = "ekf", sensor_noise: str = "default", echo=None, ulog: bool = False
) -> dict:
    """Both processes' stages over ``seconds`` of hover: {"plant": {...}, "autopilot": {...}} (us per step)."""
    a = argparse.Namespace(seconds=seconds, estimator=estimator, sensor_noise=sensor_noise, ulog=ulog)
    q: mp.Queue = mp.Queue()
    # the autopilot decides when the hover starts; the plant times the same stretch by starting late enough
    # (the takeoff takes ~8 s of simulated time) and printing its own window
    a.start = 20.0
    pa = mp.Process(target=_autopilot, args=(a, q), daemon=True)
    pa.start()
    time.sleep(0.5)
    pp = mp.Process(target=_plant, args=(a, q), daemon=True)
    pp.start()
    out = {"estimator": estimator, "sensor_noise": sensor_noise, "seconds": seconds}
    try:
        for _ in range(5):
            g = q.get(timeout=180)
            if isinstance(g, str):
                if echo is not None:
                    echo(g)
            elif g[0] in ("plant", "autopilot"):
                out[g[0]] = g[1]
    finally:
        pp.join(10)
        pa.join(10)
        for p in (pp, pa):
            if p.is_alive():
                p.terminate()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--estimator", choices=("groundtruth", "ekf"), default="groundtruth")
    ap.add_argument("--sensor-noise", default="off")
    ap.add_argument("--ulog", action="store_true", help="with the ULog flight log on (its own stage, ulog)")
    a = ap.parse_args()
    measure(a.seconds, a.estimator, a.sensor_noise, echo=print, ulog=a.ulog)


if __name__ == "__main__":
    main()
