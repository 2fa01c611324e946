"""The EKF's goals, measured (docs/estimation.md has the table this prints).

    python3 -m trisitl.bench.ekf_goals [--seeds 0 1 2] [--noise default] [--hover-s 600] [--json FILE]

1. The paper's cases on the EKF and the plant's sensor models (``trisitl
   paper --estimator ekf``), against the same cases on ground truth: hover
   with k_i = 1.2 (RMS position error after 7 s, truth against the
   reference; attitude estimate RMS) and the trajectory (the RMS tracking
   error's ratio to the ground-truth run).
2. A long hover of the whole in-process vehicle (commander, navigator,
   controller, EKF, plant and sensor models with bias random walks): no
   divergence (resets, rejected updates, the final errors) and the
   normalised estimation error squared (NEES) of each block of the error
   state against the filter's own covariance, sampled at 10 Hz. A
   consistent filter's NEES averages the block's dimension (3).

Pure and in-process: no sockets, no wall clock; every number comes from a
seed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import TYPE_CHECKING, Any, cast

import numpy as np

if TYPE_CHECKING:
    from autopilot.estimation.ekf import Ekf


def paper_goals(seed: int, noise: str) -> dict:
    from trisitl_foundation.airframe import load_airframe
    from trisitl.paper import PaperSettings, metrics, run_case

    af = load_airframe(None)
    out = {}
    for kind, ki in (("hover", 1.2), ("trajectory", 0.0), ("trajectory", 1.2)):
        ekf = metrics(run_case(af, kind, ki, PaperSettings(estimator="ekf", sensor_noise=noise, seed=seed)))
        truth = metrics(run_case(af, kind, ki))
        name = f"{kind}_ki{ki:g}"
        out[name] = {
            "rms_position_error_after_7s_m": ekf["rms_position_error_after_7s_m"],
            "groundtruth_rms_position_error_after_7s_m": truth["rms_position_error_after_7s_m"],
            "ratio_to_groundtruth": ekf["rms_position_error_after_7s_m"] / truth["rms_position_error_after_7s_m"],
            "estimator_attitude_rms_deg": ekf["estimator_attitude_rms_deg"],
            "estimator_position_rms_m": ekf["estimator_position_rms_m"],
        }
    return out


def long_hover(seconds: float, seed: int, noise: str, altitude: float = 2.5) -> dict:
    """Take off on the EKF, hover ``seconds``; NEES per block at 10 Hz."""
    from autopilot.system.modes import Mode
    from trisitl_foundation.airframe import load_airframe
    from trisitl_foundation.geodesy import LocalFrame
    from trisitl.headless import SimulatedVehicle
    from trisitl_foundation.rotations import log_so3, mat_t_mul, rotation_angle

    v = SimulatedVehicle(load_airframe(None), estimator="ekf", sensor_noise=noise, seed=seed)
    v.run(10.0)  # on the ground: alignment, first fixes, biases settling
    assert v.commander.arm().ok and v.commander.nav_commands.takeoff().ok, "arming or takeoff refused"
    v.run(8.0)
    if v.commander.mode is not Mode.HOLD:
        raise RuntimeError(f"not holding after the takeoff: {v.commander.mode}")
    ekf = cast("Ekf", v.estimator)  # (estimator="ekf")
    est_frame = LocalFrame(ekf.origin)  # type: ignore[arg-type]  # (flying on it: an origin)
    blocks = {
        "position": slice(0, 3),
        "velocity": slice(3, 6),
        "attitude": slice(6, 9),
        "gyro_bias": slice(9, 12),
        "accel_bias": slice(12, 15),
    }
    rows: dict[str, Any] = {
        "nees": {k: [] for k in blocks},
        "nees_15": [],
        "truth_vs_ref": [],
        "att": [],
        "est_vs_truth": [],
    }

    def sample(veh):
        if veh.step_index % 25:
            return
        t = veh.time
        e, s = ekf.estimate(t), veh.plant.state
        if e is None or veh.commander.reference is None:
            return
        truth = np.array(est_frame.to_ned(*veh.frame.to_geodetic(*s.position)))  # in the EKF's frame
        R_true = veh.plant.outputs().R
        err = np.zeros(15)
        err[0:3] = truth - np.array(e.position)
        err[3:6] = np.array(s.velocity) - np.array(e.velocity)
        err[6:9] = log_so3(mat_t_mul(e.R, R_true))  # R_true = R_est Exp(dtheta)
        err[9:12] = np.array(veh.sensors.gyro_bias) - ekf.bg
        err[12:15] = np.array(veh.sensors.accel_bias) - ekf.ba
        P = ekf.P[0:15, 0:15]
        for k, sl in blocks.items():
            rows["nees"][k].append(float(err[sl] @ np.linalg.solve(P[sl, sl], err[sl])))
        rows["nees_15"].append(float(err @ np.linalg.solve(P, err)))
        rows["truth_vs_ref"].append(float(np.linalg.norm(truth - np.array(veh.commander.reference.position))))
        rows["att"].append(rotation_angle(mat_t_mul(e.R, R_true)))
        rows["est_vs_truth"].append(float(np.linalg.norm(err[0:3])))

    t0 = time.perf_counter()
    v.run(seconds, sample)
    wall = time.perf_counter() - t0
    rms = lambda x: float(np.sqrt(np.mean(np.square(x))))  # noqa: E731
    return {
        "seconds": seconds,
        "wall_s": wall,
        "mode_at_end": v.commander.mode.name,
        "resets": ekf.resets,
        "rejected": dict(ekf.rejected),
        "fused": dict(ekf.fused),
        "truth_vs_reference_rms_m": rms(rows["truth_vs_ref"]),
        "estimate_vs_truth_rms_m": rms(rows["est_vs_truth"]),
        "attitude_rms_deg": math.degrees(rms(rows["att"])),
        "attitude_max_deg": math.degrees(max(rows["att"])),
        "nees_mean": {k: float(np.mean(x)) for k, x in rows["nees"].items()},
        "nees_15_mean": float(np.mean(rows["nees_15"])),
        "gyro_bias_error_final": (np.array(v.sensors.gyro_bias) - ekf.bg).tolist(),
        "accel_bias_error_final": (np.array(v.sensors.accel_bias) - ekf.ba).tolist(),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--noise", default="default", help="sensor noise preset or file (default: default)")
    ap.add_argument("--hover-s", type=float, default=600.0, help="long hover length, simulated s (default 600)")
    ap.add_argument("--json", metavar="FILE", help="also write the results here")
    a = ap.parse_args(argv)
    result = {"noise": a.noise, "paper": {}, "long_hover": {}}
    for seed in a.seeds:
        result["paper"][seed] = paper_goals(seed, a.noise)
        print(json.dumps({"seed": seed, "paper": result["paper"][seed]}, indent=1), flush=True)
    if a.hover_s > 0:
        result["long_hover"] = long_hover(a.hover_s, a.seeds[0], a.noise)
        print(json.dumps({"seed": a.seeds[0], "long_hover": result["long_hover"]}, indent=1), flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(result, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
