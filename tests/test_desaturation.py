"""Desaturation that keeps attitude (allocation.desaturate): roll and pitch kept exactly,
thrust given up first, yaw only when no thrust works, the clip last."""

import math

import pytest

from autopilot.control.allocation import ActuatorLimits, AllocationModel, ClosedFormResolver, NewtonResolver, hover_trim
from autopilot.control.controller import Gains, GeometricController
from autopilot.motion_planning.reference import HoldReference
from sitl_plant.actuators import ActuatorCommand
from sitl_plant.dynamics import PlantConfig, RigidBodyState, rotor_wrench
from trisitl.headless import fly


def resolvers(airframe):
    model, limits = AllocationModel.from_airframe(airframe), ActuatorLimits.from_airframe(airframe)
    return (ClosedFormResolver(model, limits), NewtonResolver(model, limits, airframe.weight))


def wrench(airframe, r):
    """The plant's wrench of the commanded rotor speeds (f = c_T w^2) and tail angle."""
    f = tuple(airframe.c_T * w * w for w in r.rotor_speeds)
    force, tau = rotor_wrench(airframe, *f, r.servo_angle)
    return math.hypot(force[1], force[2]), tau


def test_large_thrust_and_torque_keep_all_torques_and_give_up_thrust(airframe):
    cmd, thrust = (0.5, 0.3, 0.0), 30.0  # more than 24.1 N of collective thrust
    for r in resolvers(airframe):
        a = r.resolve(cmd, thrust)
        F, tau = wrench(airframe, a)
        assert tau[0] == pytest.approx(cmd[0], abs=1e-9) and tau[1] == pytest.approx(cmd[1], abs=1e-9)
        assert tau[2] == pytest.approx(cmd[2], abs=1e-9)  # yaw was not needed
        assert a.thrust_given_up and not a.yaw_given_up and a.any_saturated
        assert F < thrust
        # the thrust given up is the least: the most loaded rotor sits at its speed limit
        assert max(a.rotor_speeds) == pytest.approx(9000.0, rel=1e-9) and a.saturated[0]


def test_low_thrust_with_roll_raises_thrust_to_keep_roll(airframe):
    for r in resolvers(airframe):
        a = r.resolve((2.0, 0.0, 0.0), 3.0)  # rotor 2 would have to pull
        F, tau = wrench(airframe, a)
        assert tau[0] == pytest.approx(2.0, abs=1e-9) and tau[1] == pytest.approx(0.0, abs=1e-9)
        assert a.thrust_given_up and F > 3.0 and a.saturated[1]
        assert min(a.rotor_speeds) == pytest.approx(1000.0, rel=1e-9)


def test_yaw_given_up_only_when_no_thrust_works(airframe):
    cmd, thrust = (0.5, 0.3, 3.0), 22.0
    for r in resolvers(airframe):
        a = r.resolve(cmd, thrust)
        _, tau = wrench(airframe, a)
        assert tau[0] == pytest.approx(cmd[0], abs=1e-9) and tau[1] == pytest.approx(cmd[1], abs=1e-9)
        assert a.yaw_given_up and 0.0 < tau[2] < cmd[2]
        assert max(a.rotor_speeds) <= 9000.0 * (1 + 1e-12) and abs(a.servo_angle) <= 0.6981 + 1e-12


def test_inside_the_limits_nothing_changes(airframe):
    model, limits = AllocationModel.from_airframe(airframe), ActuatorLimits.from_airframe(airframe)
    for cmd, thrust in (((0.1, -0.05, 0.02), 11.0), ((0.5, 0.3, 0.8), 22.0)):
        a = ClosedFormResolver(model, limits).resolve(cmd, thrust)
        b = ClosedFormResolver(model, limits, desaturate=False).resolve(cmd, thrust)
        assert a == b and not a.any_saturated and not a.thrust_given_up


def test_rolled_60_deg_with_a_saturating_climb_recovers(airframe):
    """Thrust saturated from the first step (a 50 m climb), the vehicle rolled 60 deg:
    the attitude error falls and stays bounded while the rotors are saturated."""
    trim = hover_trim(AllocationModel.from_airframe(airframe), airframe.weight)
    init = ActuatorCommand(tuple(math.sqrt(f / airframe.c_T) for f in trim[:3]), trim[3])
    r = math.radians(60.0)
    start = RigidBodyState(quaternion=(math.cos(r / 2), math.sin(r / 2), 0.0, 0.0))
    c = GeometricController(airframe, Gains(k_i=1.2, rates_tau=0.02))  # no envelope: f = 160 N is asked
    log = fly(
        airframe,
        c,
        HoldReference((0.0, 0.0, -50.0)),
        3.0,
        250.0,
        PlantConfig(dt=0.004, ground=False),
        initial_state=start,
        initial_actuators=init,
    )
    sat = log.saturated.any(axis=1)
    err = log.attitude_error_angle
    assert sat[:50].all()  # saturated through the recovery
    assert err.max() <= err[0] + 0.01  # (the motor lag lets it grow by 0.003 rad first)
    assert err[500] < 0.02  # 2 s: levelled while still saturated
