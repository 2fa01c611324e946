"""The paper's trajectory flown as a mission through the whole flight stack agrees with `trisitl paper`.

`trisitl gcs fly-paper` uploads the paper's section 4.2 trajectory as a mission (TRI_MIS_REF 1, the
paper's linear legs) and scores the flight as `trisitl paper` scores its headless trajectory case.
Here the same mission (gcs_scripts.fly_paper.paper_mission) is flown in-process by SimulatedVehicle
with the paper preset (trisitl_foundation.presets: 60 Hz control, Newton-Raphson, ideal actuators, the
plant at 240 Hz, ground truth) and recorded as fly-paper records it from the wire (the estimate, the
vehicle's reference and the current item at 50 Hz), then scored by fly-paper's own scoring. The
flight stack adds PX4's limits (the thrust-vector envelope, the bound of the desired-rate
feedforward); on the paper's trajectory they must leave the paper's controller as it is: the score
stays within 10 % of the committed headless metric (docs/figures/paper/metrics.json,
trajectory_ki1.2), where the SITL pair agrees with it too (tests/test_missions_gcs.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import pytest

from autopilot.missions.mission import MissionItem as VehicleItem
from autopilot.missions.mission import MissionStore
from autopilot.system.modes import Mode
from gcs_scripts import fly_paper
from sitl_plant.dynamics import PlantConfig
from trisitl_foundation.hil import DEFAULT_HOME
from trisitl_foundation.presets import preset
from trisitl.headless import SimulatedVehicle

ROOT = Path(__file__).resolve().parent.parent
HEADLESS = json.loads((ROOT / "docs" / "figures" / "paper" / "metrics.json").read_text())
AGREEMENT = 0.10  # the mission over the flight stack against the headless case, relative


def _msg(kind: str, **fields):
    return SimpleNamespace(get_type=lambda: kind, **fields)


def fly_paper_in_process(airframe, k_i: float = 1.2, param_overrides: dict | None = None) -> dict:
    """fly-paper's score of the paper mission flown by SimulatedVehicle with the paper preset."""
    paper = preset("paper")
    params = dict(paper["params"], TRI_KI=k_i, **(param_overrides or {}))
    items, corners = fly_paper.paper_mission(DEFAULT_HOME)
    store = MissionStore()
    store.replace(
        [
            VehicleItem(
                i.seq,
                i.frame,
                i.command,
                i.current,
                i.autocontinue,
                i.param1,
                i.param2,
                i.param3,
                i.param4,
                i.x,
                i.y,
                i.z,
            )
            for i in items
        ]
    )
    v = SimulatedVehicle(
        airframe,
        param_overrides=params,
        mission_store=store,
        home=DEFAULT_HOME,
        plant_config=PlantConfig(dt=1.0 / paper["plant"]["rate"], ideal_actuators=True),
    )
    rec = fly_paper.Recorder(items, corners)
    nav = v.commander.navigator
    last = [-1]

    def record(v):  # at fly-paper's 50 Hz of the vehicle's clock, as the streams it asks for
        k = int(v.time * fly_paper.SAMPLE_RATE_HZ)
        if k == last[0]:
            return
        last[0] = k
        ms = int(round(v.time * 1e3))
        ref = nav.reference
        e = v.estimator.estimate(v.time)
        rec.feed(_msg("MISSION_CURRENT", seq=store.current, time_boot_ms=ms))
        if e is not None:
            rec.feed(_msg("LOCAL_POSITION_NED", time_boot_ms=ms, x=e.position[0], y=e.position[1], z=e.position[2]))
        if ref is not None:
            (x, y, z), (vx, vy, vz) = ref.position, ref.velocity
            rec.feed(_msg("POSITION_TARGET_LOCAL_NED", time_boot_ms=ms, x=x, y=y, z=z, vx=vx, vy=vy, vz=vz))

    v.run(0.5)  # the estimate and home, as before a ground station's arm
    assert v.commander.arm().ok and v.commander.set_mode(Mode.MISSION).ok
    t_end = corners[-1][0] + fly_paper.HOLD_S
    deadline = v.time + 120.0
    while store.current < len(items) - 1 and v.time < deadline:  # to the landing item, after the hold
        v.run(1.0, record)
    assert rec.done(t_end), "the paper mission never got past its hold"
    return fly_paper.score(rec, None, t_end)


@pytest.fixture(scope="module")
def paper_mission_ki12(airframe):
    return fly_paper_in_process(airframe)


def test_the_paper_mission_through_the_flight_stack_tracks_as_the_headless_case(paper_mission_ki12):
    headless = HEADLESS["trajectory_ki1.2"]["rms_position_error_after_7s_m"]
    rms = paper_mission_ki12["rms_position_error_after_7s_m"]
    assert paper_mission_ki12["t0_source"] == "POSITION_TARGET_LOCAL_NED (first corner fit)"
    assert paper_mission_ki12["samples"] > 1600  # 50 Hz from 7 s to the end of the 10 s hold
    assert abs(rms - headless) <= AGREEMENT * headless, (rms, headless)
    # the vehicle's own reference is the paper's: the difference is the tracking, not the timing
    assert paper_mission_ki12["rms_target_vs_reference_after_7s_m"] < 0.005


def test_the_desired_rate_bound_leaves_the_paper_corners_alone(airframe, paper_mission_ki12):
    """TRI_OMEGA_D_MAX bounds the feedforward the attitude loop is asked to follow, not the raw
    difference quotient of R_d: a bound on the raw samples cuts the area of the rotation at each of
    the trajectory's corners (R_d turns by tenths of a radian within a control step there) and the
    feedforward loses most of the turn. At the default bound the score is the unbounded one's."""
    bounded = paper_mission_ki12["rms_position_error_after_7s_m"]
    loose = fly_paper_in_process(airframe, param_overrides={"TRI_OMEGA_D_MAX": 1000.0})
    assert bounded == pytest.approx(loose["rms_position_error_after_7s_m"], rel=0.05)
    assert math.isfinite(bounded)
