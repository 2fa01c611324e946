"""Thrust-vector envelope (autopilot/control/envelope.py): PX4's tilt and thrust limits of eq (15)'s A."""

import math

import numpy as np
import pytest

from autopilot.control.allocation import AllocationModel, hover_trim
from autopilot.control.controller import Gains, GeometricController, ReferenceSample, VehicleState
from autopilot.control.envelope import Envelope, envelope_from_params, max_collective_thrust
from autopilot.system.params import ParamStore
from autopilot.motion_planning.reference import HoldReference
from sitl_plant.actuators import ActuatorCommand
from sitl_plant.dynamics import PlantConfig
from trisitl_foundation.rotations import IDENTITY
from trisitl.headless import fly

TILT = math.radians(45.0)


@pytest.fixture(scope="module")
def env(airframe):
    return envelope_from_params(ParamStore(airframe.mass), airframe)


def tilt_of(A):
    return math.atan2(math.hypot(A[0], A[1]), A[2])


def test_defaults_are_px4s_and_the_maximum_thrust_is_the_trim_shape(airframe, env):
    # zero torque scales the hover trim (docs/flight-model.md: f1 = 5.4914 N of the weight); rotor 1
    # reaches c_T w_max^2 = 12.04 N first
    t_max = airframe.weight * 1.4865e-7 * 9000.0**2 / 5.4914
    assert max_collective_thrust(airframe) == pytest.approx(t_max, rel=1e-4)
    assert 24.0 < t_max < 3 * airframe.thrust_max
    assert env.thrust_max == pytest.approx(t_max, rel=1e-4) and env.thrust_min == pytest.approx(0.12 * t_max, rel=1e-4)
    assert env.tilt_max == pytest.approx(TILT) and env.tilt_max_land == pytest.approx(math.radians(12.0))


def test_large_horizontal_demand_is_limited_to_tilt_max_exactly(env):
    for A in ((300.0, 0.0, 11.0), (-50.0, 80.0, 11.0), (1e6, -1e6, 15.0)):
        L, limited = env.limit(A)
        assert limited and tilt_of(L) == pytest.approx(TILT, abs=1e-12)
        assert L[2] == A[2]  # vertical kept
        assert math.atan2(L[1], L[0]) == pytest.approx(math.atan2(A[1], A[0]), abs=1e-12)  # direction kept
    L, _ = env.limit((300.0, 0.0, 11.0), landing=True)
    assert tilt_of(L) == pytest.approx(math.radians(12.0), abs=1e-12)


def test_vertical_priority_at_thrust_max(env):
    tm = env.thrust_max
    L, limited = env.limit((10.0, 0.0, 100.0))  # more than the rotors can give, upward
    assert limited and L == (0.0, 0.0, tm)
    z = 0.9 * tm
    L, limited = env.limit((20.0, 0.0, z))  # tilt allows 0.9 tm horizontally; |A| <= tm leaves sqrt(0.19) tm
    assert limited and L[2] == z and L[0] == pytest.approx(math.sqrt(tm * tm - z * z), rel=1e-12)
    assert math.hypot(*L) == pytest.approx(tm, rel=1e-12)


def test_vertical_never_below_thrust_min(env):
    for A in ((0.0, 0.0, -50.0), (3.0, 4.0, 0.0), (0.0, 0.0, 0.5 * env.thrust_min)):
        L, limited = env.limit(A)
        assert limited and L[2] == env.thrust_min and tilt_of(L) <= TILT + 1e-12


def test_non_finite_holds_the_fallback(env):
    L, limited = env.limit((math.nan, 0.0, 11.0), fallback=(1.0, 0.0, 11.0))
    assert limited and L == (1.0, 0.0, 11.0)
    assert env.limit((0.0, math.inf, 11.0))[0] == (0.0, 0.0, env.thrust_min)


def test_bad_envelopes_are_refused():
    with pytest.raises(ValueError):
        Envelope(thrust_min=5.0, thrust_max=4.0)
    with pytest.raises(ValueError):
        Envelope(thrust_min=1.0, thrust_max=20.0, tilt_max=math.pi / 2)


def _states():
    # hover-ish errors well inside the envelope
    for i in range(40):
        s = 0.01 * i
        yield (
            VehicleState((0.1 * math.sin(s), -0.05 * s, 0.02), (0.05, 0.02 * s, -0.01), IDENTITY, (0.01, -0.02, 0.003)),
            ReferenceSample((0.0, 0.0, 0.0), yaw=0.01 * s),
        )


def test_no_op_inside_the_envelope_is_bit_identical(airframe, env):
    a = GeometricController(airframe, Gains(k_i=1.2))
    b = GeometricController(airframe, Gains(k_i=1.2), envelope=env)
    for state, ref in _states():
        oa, ob = a.update(state, ref, 0.004), b.update(state, ref, 0.004)
        assert not ob.limited
        assert (oa.thrust, oa.torque, oa.R_d, oa.chi, oa.allocation) == (
            ob.thrust,
            ob.torque,
            ob.R_d,
            ob.chi,
            ob.allocation,
        )


def test_integrator_frozen_while_limited(airframe, env):
    c = GeometricController(airframe, Gains(k_i=1.2), envelope=env)
    far = VehicleState((-50.0, 0.0, 0.0), (0.0, 0.0, 0.0), IDENTITY, (0.0, 0.0, 0.0))
    for _ in range(10):
        out = c.update(far, ReferenceSample((0.0, 0.0, 0.0)), 0.004)
        assert out.limited and out.integrator_frozen
    assert c.position.chi == (0.0, 0.0, 0.0)
    assert tilt_of(c.position._A_prev) == pytest.approx(TILT, abs=1e-12)


@pytest.fixture(scope="module")
def step_flights(airframe, env):
    trim = hover_trim(AllocationModel.from_airframe(airframe), airframe.weight)
    init = ActuatorCommand(tuple(math.sqrt(f / airframe.c_T) for f in trim[:3]), trim[3])
    logs = {}
    for target in ((50.0, 0.0, 0.0), (0.0, 50.0, 0.0), (0.0, 0.0, -50.0)):
        c = GeometricController(airframe, Gains(k_i=1.2, rates_tau=0.02), envelope=env)
        logs[target] = fly(
            airframe, c, HoldReference(target), 20.0, 250.0, PlantConfig(dt=0.004, ground=False), initial_actuators=init
        )
    return logs


def test_a_50m_step_stays_within_tilt_max_and_never_flips(step_flights):
    for target, log in step_flights.items():
        assert log.status == "complete"
        tilt = np.arccos(np.clip(np.cos(log.euler[:, 0]) * np.cos(log.euler[:, 1]), -1.0, 1.0))
        assert tilt.max() <= TILT + math.radians(2.0), target
        assert np.all(np.isfinite(log.position))
    # the horizontal steps get there (the PD loop overshoots: no speed limit inside the controller)
    for target in ((50.0, 0.0, 0.0), (0.0, 50.0, 0.0)):
        assert abs(step_flights[target].position[-1][2]) < 0.5  # altitude held through the step
