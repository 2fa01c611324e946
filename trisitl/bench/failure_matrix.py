"""Every injected failure flown once (docs/safety.md, "Failure injection", has the table this prints).

    python3 -m trisitl.bench.failure_matrix [--seconds 10] [--seed 1]

Each row: the whole in-process vehicle (trisitl.headless.SimulatedVehicle) takes off to
MIS_TAKEOFF_ALT (2.5 m) and holds, the failure is injected as MAV_CMD_INJECT_FAILURE would
inject it, and the flight goes on for ``--seconds`` of plant time. Sensors fly on the EKF
and the default sensor noise (seeded), motors and the servo on ground truth. Reported: what
the vehicle said (failsafe, termination), how far it strayed from where it was and how far it
tilted (the truth), the estimate's error at the end, and the EKF's rejected fusions.

Pure and in-process: no sockets, no wall clock; every number comes from the seed.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from trisitl_foundation.airframe import load_airframe
from trisitl_foundation.rotations import quat_to_rot

from autopilot.system.events import StatusText
from autopilot.system.failure_injection import SUPPORTED, TYPE_NAMES, TYPE_OK, UNIT_NAMES
from autopilot.system.modes import LandedState, Mode
from trisitl.headless import SimulatedVehicle

SENSORS = (0, 1, 2, 3, 4)


def hover(af, sensors: bool, seed: int) -> SimulatedVehicle:
    kw: dict[str, Any] = dict(estimator="ekf", sensor_noise="default", seed=seed) if sensors else {}
    v = SimulatedVehicle(af, param_overrides={"SYS_FAILURE_EN": 1}, **kw)
    v.run(2.0 if sensors else 0.2)
    assert v.commander.arm().ok and v.commander.nav_commands.takeoff().ok
    v.run(6.0)
    assert v.commander.mode is Mode.HOLD and v.commander.landed is LandedState.IN_AIR
    return v


def fly(af, unit: int, ftype: int, instance: int, seconds: float, seed: int) -> dict:
    v = hover(af, unit in SENSORS, seed)
    p0, t0, n0 = v.plant.state.position, v.time, len(v.events)
    assert v.stack.failures.command(True, unit, ftype, instance).result == "accepted"
    worst = {"strayed": 0.0, "tilt": 0.0}

    def watch(s):
        st = s.plant.state
        worst["strayed"] = max(worst["strayed"], math.dist(st.position, p0))
        R = quat_to_rot(st.quaternion)
        worst["tilt"] = max(worst["tilt"], math.degrees(math.acos(max(-1.0, min(1.0, R[2][2])))))

    v.run(seconds, watch)
    said: dict[str, list[float]] = {}  # each failsafe's text: the times it was said
    for t, ev in v.events[n0:]:
        if isinstance(ev, StatusText) and ev.text.startswith(("Failsafe", "Failure detector", "Motor")):
            said.setdefault(ev.text, []).append(t - t0)
    said = [f"{ts[0]:.2f} s: {text}" + (f" (x{len(ts)})" if len(ts) > 1 else "") for text, ts in said.items()]  # type: ignore[assignment]  # (the texts, as the report lists them)
    e = v.commander.estimate
    est_error = math.dist(v.frame.to_ned(e.lat, e.lon, e.alt), v.plant.state.position) if e is not None else None
    rejected = getattr(v.estimator, "rejected", {})
    return {
        "unit": UNIT_NAMES[unit],
        "type": TYPE_NAMES[ftype],
        "armed": v.commander.armed,
        "on_ground": v.plant.on_ground,
        "failsafe": v.commander.failsafe,
        "said": said,
        "strayed_m": worst["strayed"],
        "tilt_max_deg": worst["tilt"],
        "estimate_error_m": est_error,
        "rejected": {k: n for k, n in rejected.items() if n},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="plant seconds flown after the injection")
    ap.add_argument("--seed", type=int, default=1, help="sensor noise seed")
    args = ap.parse_args(argv)
    af = load_airframe()
    print("| unit | type | end | strayed (m) | max tilt (deg) | estimate error (m) | EKF rejected | said |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for unit, types in SUPPORTED.items():
        for ftype in sorted(types - {TYPE_OK}):
            r = fly(af, unit, ftype, 1 if unit not in SENSORS else 0, args.seconds, args.seed)
            end = "flying" if r["armed"] and not r["on_ground"] else "armed on the ground" if r["armed"] else "disarmed"
            end += f" ({r['failsafe']})" if r["failsafe"] else ""
            err = "no estimate" if r["estimate_error_m"] is None else f"{r['estimate_error_m']:.2f}"
            rej = ", ".join(f"{k} {n}" for k, n in r["rejected"].items()) or "-"
            print(
                f"| {r['unit']} | {r['type']} | {end} | {r['strayed_m']:.2f} | {r['tilt_max_deg']:.0f} | {err} | "
                f"{rej} | {'; '.join(r['said']) or '-'} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
