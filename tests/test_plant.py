"""Plant physics: free fall, ground contact, actuators, disturbances, attitude."""

import math

import pytest

from sitl_plant.actuators import ActuatorCommand
from sitl_plant.dynamics import Plant, PlantConfig, RigidBodyState, rotor_wrench
from trisitl_foundation.airframe import load_airframe
from trisitl_foundation.rotations import orthonormality_error, rot_from_euler, rot_to_quat

from conftest import GOOD_AIRFRAME_TOML

STOP = ActuatorCommand.stopped()
TOML_WITH_DRAG = GOOD_AIRFRAME_TOML + "[aero]\ndrag_coefficient = 0.05\n"


def _trim_cmd(af):
    f1, f2, alpha = 5.491430820019639, 2.7500512034694604, 0.056161148056054794  # hover trim, docs/flight-model.md
    return ActuatorCommand((math.sqrt(f1 / af.c_T), math.sqrt(f2 / af.c_T), math.sqrt(f2 / af.c_T)), alpha)


def test_free_fall_is_g(airframe):
    p = Plant(airframe, PlantConfig(ground=False, ideal_actuators=True))
    for _ in range(250):
        p.step(STOP)
    assert p.time == pytest.approx(1.0)
    assert p.state.velocity[2] == pytest.approx(9.81, rel=1e-9)
    assert p.state.position[2] == pytest.approx(0.5 * 9.81, rel=1e-9)
    assert p.outputs().specific_force == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)


def test_hover_trim_is_an_equilibrium_at_the_notes_roll(airframe):
    q = rot_to_quat(rot_from_euler(-0.028058, 0.0, 0.0))
    p = Plant(airframe, PlantConfig(ground=False, ideal_actuators=True), RigidBodyState(quaternion=q))
    for _ in range(250):
        p.step(_trim_cmd(airframe))
    s = p.state
    assert max(abs(v) for v in s.velocity) < 2e-5
    assert max(abs(w) for w in s.angular_velocity) < 1e-9


def test_rests_on_the_ground_and_cannot_fall_through(airframe):
    p = Plant(airframe, PlantConfig(ground=True))
    for _ in range(500):
        p.step(STOP)
        assert p.state.position[2] <= 0.0
    assert p.on_ground and p.state.velocity == (0.0, 0.0, 0.0)
    assert p.outputs().specific_force[2] == pytest.approx(-9.81)  # accelerometer on the ground
    # dropped from 2 m: lands after sqrt(2 h / g), never below the ground
    p = Plant(airframe, PlantConfig(ground=True), RigidBodyState(position=(0.0, 0.0, -2.0)))
    t_land = None
    for _ in range(1000):
        p.step(STOP)
        assert p.state.position[2] <= 0.0
        if p.on_ground and t_land is None:
            t_land = p.time
    assert t_land == pytest.approx(math.sqrt(2 * 2.0 / 9.81), abs=0.005)
    assert p.state.velocity == (0.0, 0.0, 0.0)


def test_lifts_off_with_enough_thrust(airframe):
    p = Plant(airframe, PlantConfig(ground=True))
    full = ActuatorCommand((7000.0, 5000.0, 5000.0), math.atan(airframe.k / airframe.l1))
    for _ in range(250):
        p.step(full)
    assert not p.on_ground and p.state.position[2] < -0.1


def test_motor_lag_and_servo_slew(airframe):
    p = Plant(airframe, PlantConfig(ground=True))
    tau = airframe.actuators.motor_time_constant
    n = round(tau / p.cfg.dt)
    for _ in range(n):
        p.step(ActuatorCommand((5000.0, 5000.0, 5000.0), 0.5))
    assert p.actuators.w1 == pytest.approx(5000.0 * (1 - math.exp(-n * p.cfg.dt / tau)), rel=1e-9)
    assert p.actuators.alpha == pytest.approx(min(0.5, airframe.actuators.servo_rate_max * n * p.cfg.dt), rel=1e-9)
    for _ in range(500):
        p.step(ActuatorCommand((1e6, -5.0, float("nan")), 5.0))
    assert p.actuators.rotor_speeds == pytest.approx((airframe.actuators.rotor_speed_max, 0.0, 0.0), abs=1e-6)
    assert p.actuators.alpha == pytest.approx(airframe.actuators.servo_angle_max)


def test_constant_torque_disturbance_and_attitude_stays_orthonormal(airframe):
    cfg = PlantConfig(ground=False, disturbance_torque=(0.02, -0.01, 0.03))
    p = Plant(airframe, cfg)
    for _ in range(250):
        p.step(STOP)
    # J Omega_dot = tau - Omega x J Omega; after 1 s from rest (small rates) about tau / J t
    assert p.state.angular_velocity[2] == pytest.approx(0.03 / 0.0186, rel=0.05)
    for _ in range(250 * 59):
        p.step(STOP)
    assert orthonormality_error(p.R) < 1e-9  # 60 s of tumbling


def test_wind_needs_drag_and_pushes_with_it(tmp_path):
    af = load_airframe()
    with pytest.raises(ValueError, match="drag_coefficient"):
        Plant(af, PlantConfig(wind=(5.0, 0.0, 0.0)))
    f = tmp_path / "draggy.toml"
    f.write_text(TOML_WITH_DRAG)
    af = load_airframe(f)
    p = Plant(af, PlantConfig(ground=False, wind=(5.0, 0.0, 0.0)))
    p.step(STOP)
    # quadratic drag c_d |v_air| v_air with the vehicle nearly at rest in 5 m/s of wind
    assert p.outputs().acceleration[0] == pytest.approx(0.05 * 25.0 / af.mass, rel=5e-3)


def test_rotor_wrench_is_the_notes_exact_model(airframe):
    f1, f2, f3, a = 5.0, 3.0, 2.0, 0.2
    k = airframe.k
    F, tau = rotor_wrench(airframe, f1, f2, f3, a)
    # sum r_i x (f_i n_i) + Q_i with the rotor positions and spin signs of docs/flight-model.md, by numpy
    import numpy as np

    r = [np.array([0.35, 0, 0]), np.array([-0.35, 0.35, 0]), np.array([-0.35, -0.35, 0])]
    n = [np.array([0, math.sin(a), -math.cos(a)]), np.array([0, 0, -1.0]), np.array([0, 0, -1.0])]
    f = [f1, f2, f3]
    Q = [k * f1 * n[0], -k * f2 * n[1], k * f3 * n[2]]
    expect = sum(np.cross(ri, fi * ni) + qi for ri, fi, ni, qi in zip(r, f, n, Q))
    assert np.allclose(tau, expect, atol=1e-14)
    assert np.allclose(F, sum(fi * ni for fi, ni in zip(f, n)), atol=1e-14)


def test_a_tilted_vehicle_at_rest_settles_level_and_the_gyro_sees_it(airframe):
    q = rot_to_quat(rot_from_euler(math.radians(10.0), 0.0, math.radians(30.0)))
    p = Plant(airframe, PlantConfig(ground=True), RigidBodyState(quaternion=q))
    turned = 0.0
    for _ in range(250):
        p.step(STOP)
        turned += p.state.angular_velocity[0] * p.cfg.dt
    from trisitl_foundation.rotations import euler_from_rot

    roll, pitch, yaw = euler_from_rot(p.R)
    assert abs(roll) < 1e-4 and abs(pitch) < 1e-4 and yaw == pytest.approx(math.radians(30.0), abs=1e-9)
    assert turned == pytest.approx(math.radians(-10.0), abs=1e-3)  # the rotation the gyro integrates
    assert p.state.position == (0.0, 0.0, 0.0)


def test_cg_offset_along_x_is_the_same_as_moving_the_arms():
    """A centre of gravity dx forward of the arms' origin: rotor 1 at l1 - dx, rotors 2, 3 at l2 + dx."""
    import dataclasses

    from trisitl_foundation.airframe import load_airframe
    from sitl_plant.actuators import ActuatorCommand
    from sitl_plant.dynamics import Plant, PlantConfig

    af = load_airframe()
    dx = 0.02
    moved = dataclasses.replace(af, l1=af.l1 - dx, l2=af.l2 + dx)
    cmd = ActuatorCommand((6100.0, 4300.0, 4250.0), 0.07)
    a = Plant(af, PlantConfig(ground=False, ideal_actuators=True, cg_offset=(dx, 0.0, 0.0)))
    b = Plant(moved, PlantConfig(ground=False, ideal_actuators=True))
    for _ in range(50):
        a.step(cmd)
        b.step(cmd)
    for u, v in zip(a.state.angular_velocity + a.state.position, b.state.angular_velocity + b.state.position):
        assert abs(u - v) < 1e-12
