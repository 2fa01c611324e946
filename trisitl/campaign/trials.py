"""One campaign trial: the spec's values for an index turned into a flight, flown in-process.

``run_trial(spec, index)`` is a pure function of its arguments (no clock,
no process state reaches the numbers): the row it returns is the same in
this process, a worker pool, a Dask worker or a replay. Paper scenarios fly
through :func:`trisitl.paper.fly_case` (the controller on the truth at 60 Hz,
ideal actuators); mission and offboard-step scenarios through
:class:`trisitl.headless.SimulatedVehicle` (the whole flight stack at 250 Hz,
from arming on the ground to landing).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import resource
import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from trisitl.campaign.spec import PAPER_SCENARIOS, CampaignSpec, sample
from trisitl_foundation.airframe import Airframe, load_airframe, parse_airframe
from trisitl_foundation.rotations import attitude_record, quat_to_rot
from trisitl.headless import FlightLog
from trisitl.paper import CONTROL_RATE_HZ, CaseFlight, PaperSettings, case_flight, fly_case, metrics

from autopilot.control.controller import Gains
from sitl_plant.dynamics import PlantConfig, RigidBodyState

OUTCOMES = ("completed", "lost control", "failsafe", "timeout")
# the table's metric columns, in order (paper metrics flattened, then the campaign's own)
METRIC_COLUMNS = (
    "final_position_error_n_m",
    "final_position_error_e_m",
    "final_position_error_d_m",
    "rms_position_error_after_7s_m",
    "tail_angle_final_rad",
    "newton_iterations_max",
    "allocation_residual_max",
    "attitude_error_max_after_2s_rad",
    "estimator_attitude_rms_deg",
    "estimator_position_rms_m",
    "max_tilt_deg",
    "saturation_time_s",
    "integrator_peak_ms",
    "max_position_error_m",
    "flight_time_s",
)


def turbulence_available() -> bool:
    try:
        from sitl_plant.wind import TurbulenceConfig  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass
class TrialSetup:
    """What a trial flies: the truth and the belief, the gains, the plant's options."""

    truth: Airframe
    belief: Airframe
    gains: Gains
    plant: PlantConfig
    initial_state: RigidBodyState | None
    estimator: str
    noise: str
    sensor_seed: int


def nominal_airframe(spec: CampaignSpec) -> Airframe:
    """The spec's airframe before its draws (an Airframe is immutable: parsed once a text)."""
    return _parsed_airframe(spec.airframe_text or "", spec.airframe_source)


@functools.lru_cache(maxsize=16)
def _parsed_airframe(text: str, source: str) -> Airframe:
    if text:
        import tomllib

        return parse_airframe(tomllib.loads(text), source)
    return load_airframe()


def _airframe(nominal: Airframe, values: dict, section: str) -> Airframe:
    v = {k.split(".", 1)[1]: x for k, x in values.items() if k.startswith(section + ".")}
    af = nominal  # nothing drawn: the nominal airframe itself (immutable)
    if v:
        J: Any = [list(r) for r in nominal.J]  # rows to set the diagonal in, then the tuple of rows an Airframe holds
        for i, name in enumerate(("Jxx", "Jyy", "Jzz")):
            if name in v:
                J[i][i] = v[name]
        s = v.get("inertia_scale", 1.0)
        J = tuple(tuple(x * s for x in r) for r in J)
        fields = {k: v[k] for k in ("mass", "c_T", "c_Q", "l1", "l2", "l3", "drag_coefficient") if k in v}
        af = dataclasses.replace(nominal, J=J, **fields)
    if 3 * af.thrust_max <= af.weight:
        raise ValueError(f"{section}: {3 * af.thrust_max:.2f} N of thrust cannot lift {af.weight:.2f} N")
    return af


def setup(spec: CampaignSpec, values: dict) -> TrialSetup:
    """The flight a trial's values describe (pure)."""
    from trisitl_foundation.rotations import rot_from_euler, rot_to_quat

    nominal = nominal_airframe(spec)
    truth = _airframe(nominal, values, "airframe")
    belief = truth if spec.belief_is_truth else _airframe(nominal, values, "belief")
    g = {k.split(".", 1)[1]: x for k, x in values.items() if k.startswith("gains.")}
    gains = Gains(**g)
    seed = values["seed"]
    w = {k.split(".", 1)[1]: x for k, x in values.items() if k.startswith("wind.")}
    speed, frm = w.get("speed", 0.0), math.radians(w.get("direction_deg", 0.0))
    wind = (
        -speed * math.cos(frm) + w.get("mean_n", 0.0),
        -speed * math.sin(frm) + w.get("mean_e", 0.0),
        w.get("mean_d", 0.0),
    )
    cfg = PlantConfig(
        wind=wind if any(wind) else (0.0, 0.0, 0.0), cg_offset=tuple(values.get(f"airframe.cg_{a}", 0.0) for a in "xyz")
    )
    if w.get("turbulence_w20", 0.0) > 0.0:
        from sitl_plant.wind import TurbulenceConfig

        cfg.turbulence = TurbulenceConfig(w20=w["turbulence_w20"], seed=int(w.get("seed", seed)))
    initial = None
    i = {k.split(".", 1)[1]: x for k, x in values.items() if k.startswith("initial.")}
    if i:
        R = rot_from_euler(*(math.radians(i.get(f"{a}_deg", 0.0)) for a in ("roll", "pitch", "yaw")))
        initial = RigidBodyState(
            tuple(i.get(a, 0.0) for a in "xyz"),
            tuple(i.get(a, 0.0) for a in ("vx", "vy", "vz")),
            rot_to_quat(R),
            tuple(i.get(a, 0.0) for a in "pqr"),
        )
    return TrialSetup(
        truth,
        belief,
        gains,
        cfg,
        initial,
        values.get("sensors.estimator", "groundtruth"),
        values.get("sensors.noise", "default" if values.get("sensors.estimator") == "ekf" else "off"),
        int(values.get("sensors.seed", seed)),
    )


# ------------------------------------------------------------------ flying
def _case(spec: CampaignSpec, s: TrialSetup) -> tuple:
    """The arguments of :func:`trisitl.paper.fly_case` (and :func:`~trisitl.paper.case_flight`) of a paper trial."""
    sc = spec.scenario
    settings = PaperSettings(
        duration_s=sc.duration_s,
        resolver=sc.resolver,
        exact_model=sc.exact_model,
        estimator=s.estimator,
        sensor_noise=s.noise,
        seed=s.sensor_seed,
    )
    kind = "hover" if sc.kind == "paper_hover" else "trajectory"
    return s.belief, kind, s.gains, settings, s.truth, s.plant, s.initial_state


def _fly_paper(spec: CampaignSpec, s: TrialSetup) -> tuple[FlightLog, str, str]:
    return fly_case(*_case(spec, s)), "completed", ""


def _batchable(c: CaseFlight) -> bool:
    """A paper case :func:`trisitl.batch.fly_batch` flies: on the truth, no wind field, no battery."""
    cfg = c.plant
    turbulent = cfg.turbulence is not None and cfg.turbulence.w20 > 0.0
    return c.on_sensors is None and not turbulent and not cfg.gusts and cfg.battery is None


class _Recorder:
    """each_step of a SimulatedVehicle: one row per control output while armed (a FlightLog's columns)."""

    def __init__(self):
        self.rows: list[tuple] = []
        self.last = None
        self.t0: float | None = None
        self.failsafe = ""

    def __call__(self, v) -> None:
        stack = v.stack
        c = v.commander
        if c.failsafe and not self.failsafe:
            self.failsafe = c.failsafe
        out = stack.control
        if out is None or out is self.last or not c.armed:
            return
        self.last = out
        ref = c.reference
        s = v.plant.state
        if self.t0 is None:
            self.t0 = v.plant.time
        R = quat_to_rot(s.quaternion)
        a = out.allocation
        act = v.plant.actuators
        rp = ref.position if ref is not None else s.position
        euler, e_R_norm, angle = attitude_record(R, out.R_d, out.e_R)
        self.rows.append(
            (
                v.plant.time - self.t0,
                s.position,
                s.velocity,
                euler,
                s.angular_velocity,
                rp,
                ref.velocity if ref is not None else (0.0, 0.0, 0.0),
                ref.acceleration if ref is not None else (0.0, 0.0, 0.0),
                e_R_norm,
                angle,
                out.thrust,
                out.torque,
                out.chi,
                act.alpha,
                act.rotor_speeds,
                a.servo_angle,
                a.rotor_speeds,
                a.iterations,
                a.residual,
                a.saturated,
            )
        )

    def log(self, status: str) -> FlightLog:
        rows = self.rows or [
            (0.0,)
            + ((0.0,) * 3,) * 7
            + (0.0, 0.0, 0.0, (0.0,) * 3, (0.0,) * 3, 0.0, (0.0,) * 3, 0.0, (0.0,) * 3, 0, 0.0, (False,) * 4)
        ]
        return FlightLog.from_rows(rows, status)


def _run_until(v, rec, done, t_end: float, chunk: float = 0.25) -> bool:
    while v.plant.time < t_end - 1e-9:
        v.run(min(chunk, t_end - v.plant.time), rec)
        if done(v) or not all(math.isfinite(x) for x in v.plant.state.position):
            return done(v)
    return done(v)


def _fly_stack(spec: CampaignSpec, s: TrialSetup) -> tuple[FlightLog, str, str]:
    """Mission or offboard step through the whole flight stack, arming to landing."""
    from autopilot.missions.mission import MissionItem, MissionStore
    from autopilot.system.modes import LandedState, Mode
    from autopilot.navigator.offboard import SetpointFrame
    from trisitl.headless import SimulatedVehicle

    sc = spec.scenario
    g = s.gains
    overrides = {
        "TRI_KX": g.k_x,
        "TRI_KV": g.k_v,
        "TRI_KI": g.k_i,
        "TRI_KR": g.k_R,
        "TRI_KOMEGA": g.k_Omega,
        "TRI_CHI_MAX": g.chi_max,
        "TRI_RATES_TAU": g.rates_tau,
    }
    store, home = None, None
    if sc.kind == "mission":
        from gcs_scripts.mission_files import parse_plan, parse_wpl

        text = sc.mission_text
        m = (
            parse_wpl(text, sc.mission_name)
            if text.lstrip().startswith("QGC WPL")
            else parse_plan(text, sc.mission_name)
        )
        store = MissionStore()
        store.replace([MissionItem(**dataclasses.asdict(i)) for i in m.items])
        home = m.home if m.home is not None and not all(x == 0 for x in m.home) else None
    else:
        overrides["MIS_TAKEOFF_ALT"] = sc.altitude_m
    s.plant.dt = 0.004
    v = SimulatedVehicle(
        s.belief,
        home=home,
        plant_config=s.plant,
        param_overrides=overrides,
        mission_store=store,
        estimator=s.estimator,
        sensor_noise=s.noise,
        seed=s.sensor_seed,
        truth=s.truth,
    )
    rec = _Recorder()
    c = v.commander
    v.run(2.0 if s.estimator == "ekf" else 0.2, rec)  # the estimate settles on the ground
    landed = lambda v: not v.commander.armed  # noqa: E731  (auto-disarm after touchdown)
    t_end = v.plant.time + sc.duration_s
    if sc.kind == "mission":
        r = c.set_mode(Mode.MISSION)
        r = r if not r.ok else c.arm()
        if not r.ok:
            return rec.log("refused"), "failsafe", f"refused: {r.reason}"
        finished = _run_until(v, rec, lambda v: landed(v) or v.commander.plans.mission_state() == "complete", t_end)
        if finished and c.armed:  # a mission that does not land: land where it ends
            c.nav_commands.land()
            finished = _run_until(v, rec, landed, t_end)
    else:
        r = c.arm()
        r = r if not r.ok else c.nav_commands.takeoff()
        if not r.ok:
            return rec.log("refused"), "failsafe", f"refused: {r.reason}"
        up = _run_until(
            v,
            rec,
            lambda v: v.commander.mode is Mode.HOLD and v.commander.landed is LandedState.IN_AIR,
            min(t_end, v.plant.time + 20.0),
        )
        finished = False
        if up:
            here = v.plant.state.position
            target = tuple(a + b for a, b in zip(here, sc.step))
            yaw = c.yaw
            send = lambda v: v.commander.nav_commands.offboard_setpoint(  # noqa: E731
                SetpointFrame.LOCAL_NED, target, None, None, yaw, None
            )
            send(v)
            c.set_mode(Mode.OFFBOARD)
            k = [0]

            def each(v):
                if k[0] % 5 == 0:  # 50 Hz, as a companion computer streams
                    send(v)
                k[0] += 1
                rec(v)

            _run_until(v, each, lambda v: False, min(t_end, v.plant.time + sc.hold_s))
            if c.armed and c.mode is Mode.OFFBOARD:
                c.nav_commands.land()
            finished = _run_until(v, rec, landed, t_end)
    log = rec.log("complete")
    if rec.failsafe:
        return log, "failsafe", rec.failsafe
    if finished:
        return log, "completed", ""
    where = "on the ground, not disarmed" if v.plant.on_ground else f"in {c.mode.name}"
    return log, "timeout", f"still armed after {sc.duration_s:g} s ({where})"


def fly_trial(spec: CampaignSpec, index: int) -> tuple[dict, FlightLog | None, dict]:
    """Fly trial ``index``: (its values, the flight log, its row of outcome and metrics)."""
    values = sample(spec, index)
    try:
        s = setup(spec, values)
    except ValueError as exc:  # a drawn airframe that cannot fly at all
        return values, None, {"outcome": "lost control", "outcome_detail": str(exc)}
    log, outcome, detail = (_fly_paper if spec.scenario.kind in PAPER_SCENARIOS else _fly_stack)(spec, s)
    return values, log, _score(spec, log, outcome, detail)


def paper_metrics(log: FlightLog) -> dict:
    """``trisitl paper``'s metrics; a flight shorter than 7 s has NaN for the RMS after 7 s, quietly."""
    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        return metrics(log)


def _score(spec: CampaignSpec, log: FlightLog, outcome: str, detail: str) -> dict:
    sc = spec.scenario
    finite = bool(np.all(np.isfinite(log.position)))
    m = paper_metrics(log)
    tilt = np.degrees(np.arccos(np.clip(np.cos(log.euler[:, 0]) * np.cos(log.euler[:, 1]), -1.0, 1.0)))
    err = np.linalg.norm(log.position_error, axis=1)
    dt = float(np.median(np.diff(log.t))) if len(log.t) > 1 else 1.0 / CONTROL_RATE_HZ
    row = {
        **dict(
            zip(
                ("final_position_error_n_m", "final_position_error_e_m", "final_position_error_d_m"),
                m["final_position_error_m"],
            )
        ),
        **{
            k: m[k]
            for k in (
                "rms_position_error_after_7s_m",
                "tail_angle_final_rad",
                "newton_iterations_max",
                "allocation_residual_max",
                "attitude_error_max_after_2s_rad",
            )
        },
        "estimator_attitude_rms_deg": m.get("estimator_attitude_rms_deg", math.nan),
        "estimator_position_rms_m": m.get("estimator_position_rms_m", math.nan),
        "max_tilt_deg": float(np.nanmax(tilt)) if finite else math.nan,
        "saturation_time_s": float(np.count_nonzero(log.saturated.any(axis=1)) * dt),
        "integrator_peak_ms": float(np.max(np.linalg.norm(log.chi, axis=1))),
        "max_position_error_m": float(np.nanmax(err)) if finite else math.nan,
        "flight_time_s": float(log.t[-1]),
    }
    lost = ""
    if log.status != "complete" or not finite:
        lost = log.status if log.status != "complete" else "non-finite state"
    elif row["max_tilt_deg"] > sc.lost_tilt_deg:
        lost = f"tilt {row['max_tilt_deg']:.1f} deg > {sc.lost_tilt_deg:g}"
    elif sc.kind in PAPER_SCENARIOS and row["max_position_error_m"] > sc.lost_error_m:
        lost = f"position error {row['max_position_error_m']:.2f} m > {sc.lost_error_m:g}"
    if lost:
        outcome, detail = "lost control", lost
    return {"outcome": outcome, "outcome_detail": detail, **{k: float(row[k]) for k in METRIC_COLUMNS}}


def run_trial(spec: CampaignSpec, index: int) -> dict:
    """What a worker sends back: the table's row and the recorded track (for the report's envelope)."""
    t0 = time.perf_counter()
    values, log, row = fly_trial(spec, index)
    return _result(spec, index, values, log, row, time.perf_counter() - t0)


def _result(spec: CampaignSpec, index: int, values: dict, log: FlightLog | None, row: dict, wall_s: float) -> dict:
    out = {"trial": index, **values, **row}
    if log is None:
        out.update({k: math.nan for k in METRIC_COLUMNS})
        track = None
    else:
        step = max(1, int(round(1.0 / (spec.scenario.record_hz * np.median(np.diff(log.t)))))) if len(log.t) > 1 else 1
        track = {"t": log.t[::step], "position": log.position[::step], "ref_position": log.ref_position[::step]}
    out["wall_s"] = wall_s  # bookkeeping: not a flight number
    out["worker_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {"row": out, "track": track}


BATCH_TRIALS = 64  # paper trials on the truth flown by one fly_batch call


def run_trials(spec: CampaignSpec, indices) -> list[dict]:
    """:func:`run_trial` of each index, in their order: the paper trials on the truth without a wind
    field or a battery flown together, BATCH_TRIALS at a time, by one compiled call
    (:func:`trisitl.batch.fly_batch`: each flies, to the bit, the flight :func:`run_trial` flies it);
    the others one by one. A batched row's ``wall_s`` is its share of its batch's."""
    from trisitl.batch import BatchVehicle, fly_batch

    indices = list(indices)
    results: dict[int, dict] = {}
    batch: list[tuple[int, dict, CaseFlight]] = []

    def fly_the_batch() -> None:
        t0 = time.perf_counter()
        flown = fly_batch(
            [BatchVehicle(c.truth, c.controller, c.reference, c.plant, c.initial_state, c.initial_actuators)
             for _, _, c in batch],
            spec.scenario.duration_s,
            CONTROL_RATE_HZ,
        )  # fmt: skip
        share = (time.perf_counter() - t0) / len(batch)
        for k, (i, values, _) in enumerate(batch):
            t1 = time.perf_counter()
            log = flown.flight_log(k)
            log.estimation_errors = None  # type: ignore[attr-defined]  # as fly_case sets it on the truth
            row = _score(spec, log, "completed", "")
            results[i] = _result(spec, i, values, log, row, share + time.perf_counter() - t1)
        batch.clear()

    for i in indices:
        if spec.scenario.kind in PAPER_SCENARIOS:
            values = sample(spec, i)
            try:
                c = case_flight(*_case(spec, setup(spec, values)))
            except ValueError:  # a drawn airframe that cannot fly: run_trial says so
                c = None
            if c is not None and _batchable(c):
                batch.append((i, values, c))
                if len(batch) == BATCH_TRIALS:
                    fly_the_batch()
                continue
        results[i] = run_trial(spec, i)
    if batch:
        fly_the_batch()
    return [results[i] for i in indices]
