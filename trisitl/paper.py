"""Headless reproduction of the paper's section 4: four cases, metrics, figures.

Hover (4.1) and trajectory tracking (4.2), each with ``k_i = 0`` and
``k_i = 1.2``, at Table 2's rates (controller 60 Hz, Newton capped at 12
iterations per input), ideal actuators and ground-truth state, in-process.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict, dataclass
from typing import cast
from pathlib import Path

import numpy as np

from trisitl_foundation.airframe import Airframe
from trisitl.headless import FlightLog, OnSensors, fly
from trisitl_foundation.paper_trajectory import PAPER_WAYPOINTS

from autopilot.control.allocation import hover_trim
from autopilot.control.controller import Gains, GeometricController, ResolverConfig
from autopilot.motion_planning.reference import HoldReference, PiecewiseLinearReference
from sitl_plant.actuators import ActuatorCommand
from sitl_plant.dynamics import PlantConfig, RigidBodyState
from sitl_plant.wind import TurbulenceConfig

CONTROL_RATE_HZ = 60.0  # Table 2: T_s = 1/60 s
PLANT_DT_S = 1.0 / 240.0  # four physics steps per control step
KI_VALUES = (0.0, 1.2)
METRIC_KEYS = (
    "final_position_error_m",
    "rms_position_error_after_7s_m",
    "tail_angle_final_rad",
    "newton_iterations_max",
    "allocation_residual_max",
    "attitude_error_max_after_2s_rad",
)


@dataclass(frozen=True)
class PaperSettings:
    duration_s: float = 40.0  # long enough for the hover integrator (4.15 s time constant) to settle
    resolver: str = "newton"
    exact_model: bool = True
    max_iterations: int = 12
    accel_limit: float = 2.0  # m/s^2: the saturation of the corner accelerations (section 4.2)
    estimator: str = "groundtruth"  # or "ekf": fly on the EKF and the plant's sensor models
    sensor_noise: str = "off"  # off, default or a noise file (with the EKF)
    seed: int = 0
    # wind (docs/wind.md): needs an airframe with [aero] drag_coefficient; none in the paper
    wind: tuple = (0.0, 0.0, 0.0)  # mean, NED m/s
    turbulence_w20: float = 0.0  # Dryden turbulence, W20 m/s; 0 = none
    gusts: tuple = ()  # of sitl_plant.wind.Gust
    wind_seed: int | None = None  # seed of the turbulence; None: ``seed``


def case_name(kind: str, ki: float) -> str:
    return f"{kind}_ki{'0' if ki == 0 else f'{ki:g}'}"


def case_names() -> list[str]:
    return [case_name(kind, ki) for kind in ("hover", "trajectory") for ki in KI_VALUES]


def paper_reference(accel_limit: float = 2.0, sample_period: float = 1.0 / CONTROL_RATE_HZ) -> PiecewiseLinearReference:
    return PiecewiseLinearReference.from_table(PAPER_WAYPOINTS, accel_limit=accel_limit, sample_period=sample_period)


def run_case(airframe: Airframe, kind: str, k_i: float, settings: PaperSettings = PaperSettings()) -> FlightLog:
    return fly_case(airframe, kind, Gains(k_i=k_i), settings)


@dataclass
class CaseFlight:
    """What :func:`~trisitl.headless.fly` flies for one paper case (:func:`case_flight`)."""

    truth: Airframe
    controller: GeometricController
    reference: object
    duration_s: float
    plant: PlantConfig
    initial_state: RigidBodyState | None
    initial_actuators: ActuatorCommand
    on_sensors: OnSensors | None


def case_flight(
    belief: Airframe,
    kind: str,
    gains: Gains,
    settings: PaperSettings = PaperSettings(),
    truth: Airframe | None = None,
    plant: PlantConfig | None = None,
    initial_state: RigidBodyState | None = None,
) -> CaseFlight:
    """One paper case (``kind`` hover or trajectory) with any gains, set up: the controller believes
    ``belief``, the plant flies ``truth`` (default: the same) with ``plant``'s options (its step
    and actuator settings are the paper's whatever it says) from ``initial_state`` (default: the
    origin, at rest), the rotors and the tail at the trim the controller believes in."""
    resolver = ResolverConfig(
        kind=settings.resolver, exact_model=settings.exact_model, max_iterations=settings.max_iterations
    )
    controller = GeometricController(belief, gains, resolver)
    reference = HoldReference() if kind == "hover" else paper_reference(settings.accel_limit)
    if plant is None:  # the settings' wind (a campaign hands in its own plant options)
        turbulence = None
        if settings.turbulence_w20 > 0.0:
            turbulence = TurbulenceConfig(
                settings.turbulence_w20, settings.seed if settings.wind_seed is None else settings.wind_seed
            )
        plant = PlantConfig(wind=tuple(settings.wind), turbulence=turbulence, gusts=tuple(settings.gusts))
    cfg = plant
    cfg.dt, cfg.ideal_actuators, cfg.ground = PLANT_DT_S, True, False
    # the vehicle starts in hover, rotors and tail at the trim it believes in
    trim = hover_trim(controller.resolver.model, belief.weight)
    speeds = cast(tuple[float, float, float], tuple(math.sqrt(f / belief.c_T) for f in trim[:3]))
    on_sensors = OnSensors(settings.sensor_noise, settings.seed) if settings.estimator == "ekf" else None
    return CaseFlight(
        truth or belief,
        controller,
        reference,
        settings.duration_s,
        cfg,
        initial_state,
        ActuatorCommand(speeds, trim[3]),
        on_sensors,
    )


def fly_case(
    belief: Airframe,
    kind: str,
    gains: Gains,
    settings: PaperSettings = PaperSettings(),
    truth: Airframe | None = None,
    plant: PlantConfig | None = None,
    initial_state: RigidBodyState | None = None,
) -> FlightLog:
    """Fly one paper case (:func:`case_flight`'s arguments). Campaigns fly their paper scenarios
    through here, or through :func:`case_flight` and :func:`trisitl.batch.fly_batch` many at once."""
    c = case_flight(belief, kind, gains, settings, truth, plant, initial_state)
    log = fly(
        c.truth,
        c.controller,
        c.reference,
        c.duration_s,
        CONTROL_RATE_HZ,
        c.plant,
        initial_state=c.initial_state,
        initial_actuators=c.initial_actuators,
        on_sensors=c.on_sensors,
    )
    errors = c.on_sensors.errors if c.on_sensors is not None else None
    log.estimation_errors = errors  # type: ignore[attr-defined]  # an extra attribute: the figures read it with getattr
    return log


def metrics(log: FlightLog) -> dict:
    e = log.position_error
    after7 = log.t >= 7.0 - 1e-9
    after2 = log.t >= 2.0 - 1e-9
    out = {
        "final_position_error_m": [float(c) for c in e[-1]],
        "rms_position_error_after_7s_m": float(np.sqrt(np.mean(np.sum(e[after7] ** 2, axis=1)))),
        "tail_angle_final_rad": float(log.tail_angle[-1]),
        "newton_iterations_max": int(log.iterations.max()),
        "allocation_residual_max": float(log.residual.max()),
        "attitude_error_max_after_2s_rad": float(log.attitude_error_angle[after2].max()),
    }
    errs = getattr(log, "estimation_errors", None)
    if errs:  # flown on the EKF: how good the estimate was (after 2 s), against the truth
        e = np.array([row for row in errs if row[0] >= 2.0 - 1e-9])
        out["estimator_attitude_rms_deg"] = float(np.degrees(np.sqrt(np.mean(e[:, 1] ** 2))))
        out["estimator_position_rms_m"] = float(np.sqrt(np.mean(e[:, 2] ** 2)))
    return out


def write_log_csv(log: FlightLog, path: Path) -> None:
    header = [
        "t",
        "x",
        "y",
        "z",
        "vx",
        "vy",
        "vz",
        "x_ref",
        "y_ref",
        "z_ref",
        "roll",
        "pitch",
        "yaw",
        "e_R_norm",
        "attitude_error_rad",
        "thrust_N",
        "tau_x",
        "tau_y",
        "tau_z",
        "chi_x",
        "chi_y",
        "chi_z",
        "tail_angle_rad",
        "rotor1_rpm",
        "rotor2_rpm",
        "rotor3_rpm",
        "iterations",
        "residual",
        "saturated",
    ]
    # the columns as Python lists first (a row of numpy scalars costs several times more to format, to the
    # same text: a float64 formats as the float it is)
    vec = "{:.9g},{:.9g},{:.9g}".format
    g9 = "{:.9g}".format
    rows = zip(
        log.t.tolist(),
        log.position.tolist(),
        log.velocity.tolist(),
        log.ref_position.tolist(),
        log.euler.tolist(),
        log.e_R_norm.tolist(),
        log.attitude_error_angle.tolist(),
        log.thrust.tolist(),
        log.torque.tolist(),
        log.chi.tolist(),
        log.tail_angle.tolist(),
        log.rotor_speeds.tolist(),
        log.iterations.tolist(),
        log.residual.tolist(),
        log.saturated.tolist(),
    )
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerow(header)
        for t, p, v, r, e, eR, att, f, tau, chi, tail, w, it, res, sat in rows:
            fh.write(
                f"{t:.6f},{vec(*p)},{vec(*v)},{vec(*r)},{vec(*e)},{g9(eR)},{g9(att)},{g9(f)},{vec(*tau)},"
                f"{vec(*chi)},{g9(tail)},{w[0]:.6f},{w[1]:.6f},{w[2]:.6f},{int(it)},{res:.3g},"
                f"{''.join('1' if s else '0' for s in sat)}\r\n"
            )


def run_paper(
    airframe: Airframe, out: Path, settings: PaperSettings = PaperSettings(), plots: bool = True, progress=print
) -> dict:
    """Run the four cases; write metrics.json, run.json, one CSV per case and the figures."""
    out.mkdir(parents=True, exist_ok=True)
    logs: dict[str, FlightLog] = {}
    results: dict[str, dict] = {}
    t0 = time.perf_counter()
    for kind in ("hover", "trajectory"):
        for ki in KI_VALUES:
            name = case_name(kind, ki)
            log = run_case(airframe, kind, ki, settings)
            if log.status != "complete":
                raise RuntimeError(f"{name}: flight stopped early: {log.status}")
            logs[name] = log
            results[name] = metrics(log)
            write_log_csv(log, out / f"{name}.csv")
            m = results[name]
            progress(
                f"{name:18s} rms after 7 s {m['rms_position_error_after_7s_m']:.4f} m, "
                f"final error {np.round(m['final_position_error_m'], 5).tolist()} m, "
                f"tail {m['tail_angle_final_rad']:.5f} rad, Newton <= {m['newton_iterations_max']} it"
            )
    sim_wall = time.perf_counter() - t0
    (out / "metrics.json").write_text(json.dumps(results, indent=2) + "\n")
    run = {
        "airframe": airframe.source,
        "drag_coefficient": airframe.drag_coefficient,
        "settings": asdict(settings),
        "control_rate_hz": CONTROL_RATE_HZ,
        "plant_dt_s": PLANT_DT_S,
        "gains": {**asdict(Gains()), "k_i": list(KI_VALUES)},
        "waypoints_t_n_e_d": [list(r) for r in PAPER_WAYPOINTS],
        "simulation_wall_s": round(sim_wall, 3),
    }
    (out / "run.json").write_text(json.dumps(run, indent=2) + "\n")
    if plots:
        from trisitl.paper_figures import write_figures

        for path in write_figures(logs, out):
            progress(f"wrote {path}")
    progress(f"wrote {out / 'metrics.json'}")
    return results
