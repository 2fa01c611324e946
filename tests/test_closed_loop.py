"""Closed-loop hover and trajectory numbers, against the physics of docs/flight-model.md."""

import math

import numpy as np
import pytest

from autopilot.control.allocation import ActuatorLimits, AllocationModel, NewtonResolver
from autopilot.control.controller import Gains, GeometricController, ResolverConfig
from autopilot.motion_planning.reference import HoldReference
from sitl_plant.dynamics import PlantConfig
from trisitl.headless import fly
from trisitl.paper import CONTROL_RATE_HZ, PLANT_DT_S, PaperSettings

from conftest import NOTES_DELTA, NOTES_LATERAL_SS, NOTES_TAIL_TRIM


@pytest.fixture(scope="module")
def hover(airframe, paper_flights):
    return {ki: paper_flights.run_case(airframe, "hover", ki) for ki in (0.0, 1.2)}  # run_case, once a session


@pytest.fixture(scope="module")
def trajectory(airframe, paper_flights):
    return {ki: paper_flights.run_case(airframe, "trajectory", ki) for ki in (0.0, 1.2)}


def test_hover_tail_angle_is_the_trim(hover):
    for log in hover.values():
        assert abs(log.tail_angle[-1] - NOTES_TAIL_TRIM) < 1e-3


def test_hover_without_integrator_settles_at_the_thrust_tilt_error(hover):
    log = hover[0.0]
    e = log.position_error[-1]
    # m k_x e = m g tan(delta): lateral error toward +east, vertical under 1 mm
    assert e[1] == pytest.approx(NOTES_LATERAL_SS, rel=0.10)
    assert abs(e[0]) < 1e-4 and abs(e[2]) < 1e-3
    assert log.euler[-1][0] == pytest.approx(-NOTES_DELTA, abs=2e-4)  # rolled to make thrust vertical


def test_hover_with_integrator_below_1mm_at_30s(hover):
    log = hover[1.2]
    i30 = int(np.searchsorted(log.t, 30.0 - 1e-9))
    assert np.linalg.norm(log.position_error[i30]) < 1e-3
    # and the integrator took over the tilt error: k_i chi_y = g tan(delta) (per unit mass)
    assert 1.2 * log.chi[-1][1] == pytest.approx(9.81 * math.tan(NOTES_DELTA), rel=0.02)


def test_integrator_cancels_a_constant_force_disturbance(airframe):
    d = (0.3, -0.2, 0.5)  # N, NED
    logs = {}
    for name, force in (("calm", (0.0, 0.0, 0.0)), ("disturbed", d)):
        cfg = PlantConfig(dt=PLANT_DT_S, ideal_actuators=True, ground=False, disturbance_force=force)
        c = GeometricController(airframe, Gains(k_i=1.2))
        logs[name] = fly(airframe, c, HoldReference(), 60.0, CONTROL_RATE_HZ, cfg)
    calm, dist = logs["calm"], logs["disturbed"]
    # m k_i chi cancels the disturbance plus the thrust-tilt bias, which grows with the thrust
    bias = airframe.mass * 1.2 * calm.chi[-1] * (dist.thrust[-1] / calm.thrust[-1])
    term = airframe.mass * 1.2 * dist.chi[-1]
    assert np.allclose((term - bias)[:2], d[:2], atol=1e-3)
    # to within the coupling of the tilted thrust (delta) with the disturbance
    assert np.linalg.norm(term - bias - d) < NOTES_DELTA * np.linalg.norm(d)
    assert np.linalg.norm(logs["disturbed"].position_error[-1]) < 2e-3


def test_paper_torque_model_leaves_a_measurable_pitch_error(airframe):
    """The paper's eq (30) drops k f1 sin(a) from the pitch row (about 0.006 N m).
    The attitude loop then holds a pitch error with J_y k_R sin(theta) = k u, and
    without the integrator the hover drifts by g tan(theta) / k_x along x."""
    c = GeometricController(airframe, Gains(k_i=0.0), ResolverConfig(exact_model=False))
    log = fly(
        airframe,
        c,
        HoldReference(),
        30.0,
        CONTROL_RATE_HZ,
        PlantConfig(dt=PLANT_DT_S, ideal_actuators=True, ground=False),
    )
    u = 5.4914 * math.sin(NOTES_TAIL_TRIM)  # f1 sin(alpha) at trim
    theta = math.asin(airframe.k * u / (0.0095 * 12.8))
    assert abs(log.position_error[-1][0]) == pytest.approx(9.81 * math.tan(theta) / 5.6, rel=0.10)
    assert abs(log.position_error[-1][0]) > 0.05  # against < 1e-4 with the exact model


def test_newton_from_trim_converges_in_3_iterations_on_the_paper_trajectory(airframe, trajectory):
    model = AllocationModel.from_airframe(airframe)
    nr = NewtonResolver(
        model,
        ActuatorLimits.from_airframe(airframe),
        airframe.weight,
        max_iterations=3,
        tolerance=1e-15,
        warm_start=False,
    )
    for log in trajectory.values():
        assert len(log.t) == int(PaperSettings().duration_s * CONTROL_RATE_HZ) + 1
        assert log.iterations.max() <= 3  # as flown: trim guess / warm start, tolerance 1e-10
        assert log.residual.max() < 1e-9
        for torque, thrust in zip(log.torque, log.thrust):
            t, f = tuple(torque), float(thrust)
            _, iterations, residual = nr.solve(t, f, nr.initial_guess(t, f))
            assert iterations <= 3 and residual < 1e-9


def test_trajectory_integrator_removes_the_steady_state_error(trajectory):
    e0, e1 = trajectory[0.0].position_error[-1], trajectory[1.2].position_error[-1]
    assert e0[1] == pytest.approx(NOTES_LATERAL_SS, rel=0.10)
    assert np.linalg.norm(e1) < 0.005
    rms = {
        ki: float(np.sqrt(np.mean(np.sum(log.position_error[log.t >= 7] ** 2, axis=1))))
        for ki, log in trajectory.items()
    }
    assert rms[1.2] < 0.75 * rms[0.0]


def test_attitude_controller_tracks_on_the_trajectory(trajectory):
    for log in trajectory.values():
        assert np.all(np.isfinite(log.e_R_norm))
        assert log.e_R_norm[-1] < 1e-5  # at rest after the last corner
        assert np.median(log.e_R_norm[log.t >= 2]) < 0.02


def test_attitude_stays_orthonormal_after_60s(airframe):
    from trisitl.paper import paper_reference

    c = GeometricController(airframe, Gains())
    log = fly(airframe, c, paper_reference(), 60.0, CONTROL_RATE_HZ, PlantConfig(dt=PLANT_DT_S, ground=False))
    assert log.status == "complete"
    assert log.orthonormality_error_max < 1e-9
