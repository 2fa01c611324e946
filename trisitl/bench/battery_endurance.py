"""Hover endurance: a headless hover on the plant's battery against the model's prediction.

    python3 -m trisitl.bench.battery_endurance [--drain 20] [--estimator groundtruth|ekf] [--json FILE]

The whole flight stack (trisitl.headless.SimulatedVehicle) takes off to MIS_TAKEOFF_ALT on a full
pack drained ``--drain`` times faster and holds there with COM_LOW_BAT_ACT 0 (warnings only) until
the pack is empty. The hover endurance is the time from the hold's start (charge s0) to empty; the
model predicts it from the trim's shaft power (docs/flight-model.md's rotor speeds) with
:func:`sitl_plant.battery.endurance` (constant power, the current rising as the voltage falls), and
naively as charge / current at the hold's start. Simulated time only: no wall clock in the figures.
"""

from __future__ import annotations

import argparse
import json
import sys

TRIM = (6078.0, 4301.0, 4301.0)  # rpm: the hover trim of docs/flight-model.md


def measure(drain: float = 20.0, estimator: str = "groundtruth") -> dict:
    from autopilot.system.modes import Mode
    from sitl_plant.battery import BatteryConfig, endurance, shaft_power
    from sitl_plant.dynamics import PlantConfig
    from trisitl_foundation.airframe import load_airframe
    from trisitl.headless import SimulatedVehicle

    af = load_airframe()
    assert af.battery is not None  # the default airframe has its pack
    cfg = BatteryConfig(af.battery, drain=drain)
    noise = "default" if estimator == "ekf" else "off"
    v = SimulatedVehicle(
        af,
        plant_config=PlantConfig(dt=0.004, battery=cfg),
        estimator=estimator,
        sensor_noise=noise,
        param_overrides={"COM_LOW_BAT_ACT": 0},
    )
    v.run(2.0 if estimator == "ekf" else 0.2)
    assert v.commander.arm().ok and v.commander.nav_commands.takeoff().ok
    while v.commander.mode is not Mode.HOLD:
        v.run(0.1)
    b = v.plant.battery
    assert b is not None  # (configured above)
    t0, s0, i0 = v.time, b.soc, b.current
    powers, currents = [], []
    while b.soc > 0.0:
        v.run(0.02)
        powers.append(sum(shaft_power(af.c_Q, w) for w in v.plant.actuators.rotor_speeds))
        currents.append(b.current)
    measured = v.time - t0
    trim_power = sum(shaft_power(af.c_Q, w) for w in TRIM)
    predicted = endurance(BatteryConfig(af.battery, drain=drain, initial_level=s0), trim_power, dt=0.01)
    naive = 3600.0 * af.battery.capacity * s0 / (i0 * drain)
    return {
        "command": f"python3 -m trisitl.bench.battery_endurance --drain {drain:g} --estimator {estimator}",
        "pack": f"{af.battery.cells}S {af.battery.capacity * 1e3:.0f} mAh",
        "drain": drain,
        "charge_at_hold": round(s0, 5),
        "current_at_hold_A": round(i0, 3),
        "hover_shaft_power_W": round(sum(powers) / len(powers), 2),
        "trim_shaft_power_W": round(trim_power, 2),
        "mean_current_A": round(sum(currents) / len(currents), 3),
        "measured_s": round(measured, 2),
        "predicted_s": round(predicted, 2),
        "measured_over_predicted": round(measured / predicted, 4),
        "naive_charge_over_current_s": round(naive, 2),
        "full_pack_hover_min_at_drain_1": round(endurance(BatteryConfig(af.battery), trim_power) / 60.0, 2),
        "texts": [t for t in v.texts() if "battery" in t.lower()],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python3 -m trisitl.bench.battery_endurance", description=__doc__.splitlines()[0])
    p.add_argument("--drain", type=float, default=20.0, help="battery drain multiplier (default 20)")
    p.add_argument("--estimator", choices=("groundtruth", "ekf"), default="groundtruth")
    p.add_argument("--json", metavar="FILE", help="also write the figures here")
    args = p.parse_args(argv)
    r = measure(args.drain, args.estimator)
    text = json.dumps(r, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
