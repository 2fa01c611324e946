"""The Command Signal Resolver against the hover trim of docs/flight-model.md, the plant's independent
wrench model, and the paper's Newton claims."""

import math
import random

import pytest

from autopilot.control.allocation import (
    ActuatorLimits,
    AllocationModel,
    ClosedFormResolver,
    NewtonResolver,
    closed_form,
    hover_trim,
)
from sitl_plant.dynamics import rotor_wrench

from conftest import NOTES_TAIL_TRIM

UNLIMITED = ActuatorLimits(0.0, 1e9, 1.5)


def test_hover_trim_matches_the_flight_model_doc(airframe):
    model = AllocationModel.from_airframe(airframe)
    f1, f2, f3, alpha = hover_trim(model, airframe.weight)
    assert abs(alpha - NOTES_TAIL_TRIM) < 1e-6
    assert alpha == pytest.approx(0.05616, abs=1e-5)
    assert f1 == pytest.approx(5.4914, abs=1e-4)
    assert f2 == pytest.approx(2.7501, abs=1e-4) and f3 == pytest.approx(f2, abs=1e-12)
    assert math.sqrt(f1 / airframe.c_T) == pytest.approx(6078, abs=1)
    assert math.sqrt(f2 / airframe.c_T) == pytest.approx(4301, abs=1)
    # the plant's own force/torque code agrees: zero torque, weight-sized thrust
    force, torque = rotor_wrench(airframe, f1, f2, f3, alpha)
    assert max(abs(t) for t in torque) < 1e-12
    assert math.hypot(force[1], force[2]) == pytest.approx(airframe.weight, rel=1e-12)
    assert math.atan2(force[1], -force[2]) == pytest.approx(0.02806, abs=1e-5)  # thrust tilt delta


def _random_commands(n, seed=1):
    rng = random.Random(seed)
    for _ in range(n):
        yield (rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.1, 0.1)), rng.uniform(6.0, 18.0)


def test_closed_form_realises_the_commanded_wrench_in_the_plant_model(airframe):
    model = AllocationModel.from_airframe(airframe)
    for torque, thrust in _random_commands(300):
        f1, f2, f3, alpha = closed_form(model, torque, thrust)
        force, tau = rotor_wrench(airframe, f1, f2, f3, alpha)
        assert max(abs(a - b) for a, b in zip(tau, torque)) < 1e-12
        assert math.hypot(force[1], force[2]) == pytest.approx(thrust, abs=1e-12)


def test_closed_form_agrees_with_newton(airframe):
    model = AllocationModel.from_airframe(airframe)
    cf = ClosedFormResolver(model, ActuatorLimits.from_airframe(airframe))
    nr = NewtonResolver(model, ActuatorLimits.from_airframe(airframe), airframe.weight, tolerance=1e-12)
    compared = 0
    for torque, thrust in _random_commands(300, seed=2):
        a, b = cf.resolve(torque, thrust), nr.resolve(torque, thrust)
        if a.any_saturated or b.any_saturated:
            continue
        compared += 1
        assert max(abs(x - y) for x, y in zip(a.thrusts, b.thrusts)) < 1e-9
        assert abs(a.servo_angle - b.servo_angle) < 1e-9
    assert compared > 200


def test_vertical_thrust_condition_is_the_linear_one(airframe):
    model = AllocationModel.from_airframe(airframe, thrust="vertical")
    f1, f2, f3, a = closed_form(model, (0.1, -0.05, 0.02), 12.0)
    assert f2 + f3 + f1 * math.cos(a) == pytest.approx(12.0, abs=1e-12)


def test_paper_model_drops_the_pitch_reaction_term(airframe):
    exact = AllocationModel.from_airframe(airframe, exact=True)
    paper = AllocationModel.from_airframe(airframe, exact=False)
    x = closed_form(paper, (0.0, 0.0, 0.0), airframe.weight)
    _, tau = rotor_wrench(airframe, *x)
    # what the paper's model leaves out: k f1 sin(alpha), about 0.006 N m at hover
    assert tau[1] == pytest.approx(airframe.k * x[0] * math.sin(x[3]), rel=1e-9)
    assert tau[1] == pytest.approx(0.00606, abs=5e-5)
    assert closed_form(exact, (0.0, 0.0, 0.0), airframe.weight) != x


def test_servo_saturation_keeps_roll_pitch_thrust_and_is_reported(airframe):
    """The clip stage (desaturate=False); tests/test_desaturation.py has the default."""
    limits = ActuatorLimits(0.0, 1e6, 0.1)
    r = ClosedFormResolver(AllocationModel.from_airframe(airframe), limits, desaturate=False).resolve(
        (0.05, 0.02, 0.5), 11.0
    )
    assert r.saturated == (False, False, False, True)
    assert r.servo_angle == pytest.approx(0.1)
    force, tau = rotor_wrench(airframe, *r.thrusts, r.servo_angle)
    assert tau[0] == pytest.approx(0.05, abs=1e-12) and tau[1] == pytest.approx(0.02, abs=1e-12)
    assert math.hypot(force[1], force[2]) == pytest.approx(11.0, abs=1e-12)
    assert tau[2] < 0.5  # yaw is what was given up
    assert r.residual == pytest.approx(0.5 - tau[2], rel=1e-9)


def test_rotor_limits_are_honoured_and_reported(airframe):
    """The clip stage (desaturate=False); tests/test_desaturation.py has the default."""
    limits = ActuatorLimits.from_airframe(airframe)
    for resolver in (
        ClosedFormResolver(AllocationModel.from_airframe(airframe), limits, desaturate=False),
        NewtonResolver(AllocationModel.from_airframe(airframe), limits, airframe.weight, desaturate=False),
    ):
        high = resolver.resolve((0.0, 0.0, 0.0), 60.0)  # more than three rotors can give
        assert all(high.saturated[:3]) and max(high.rotor_speeds) <= limits.rotor_speed_max + 1e-9
        low = resolver.resolve((2.0, 0.0, 0.0), 11.0)  # roll right: rotor 2 (right side) would go negative
        assert low.saturated[1] and min(low.rotor_speeds) >= limits.rotor_speed_min - 1e-9
        assert low.residual > 0.1


def test_newton_reports_iterations_and_caps_them(airframe):
    model = AllocationModel.from_airframe(airframe)
    nr = NewtonResolver(model, UNLIMITED, airframe.weight, max_iterations=1, tolerance=1e-12)
    r = nr.resolve((0.3, 0.3, 0.05), 14.0)
    assert r.iterations == 1 and r.residual > 1e-6
    nr = NewtonResolver(model, UNLIMITED, airframe.weight, max_iterations=12, tolerance=1e-12)
    r = nr.resolve((0.3, 0.3, 0.05), 14.0)
    assert 2 <= r.iterations <= 6 and r.residual < 1e-12
    again = nr.resolve((0.3, 0.3, 0.05), 14.0)  # warm start from the same answer
    assert again.iterations == 0
    bad = nr.resolve((float("nan"), 0.0, 0.0), 11.0)
    assert all(bad.saturated) and bad.residual == math.inf
    assert nr.resolve((0.3, 0.3, 0.05), 14.0).residual < 1e-12  # a NaN input does not poison the warm start


def test_non_finite_command_gives_idle_and_flags(airframe):
    limits = ActuatorLimits.from_airframe(airframe)
    r = ClosedFormResolver(AllocationModel.from_airframe(airframe), limits).resolve((float("nan"), 0.0, 0.0), 11.0)
    assert all(r.saturated) and r.residual == math.inf
    assert r.rotor_speeds == (limits.rotor_speed_min,) * 3
