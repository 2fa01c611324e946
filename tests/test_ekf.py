"""The EKF on a known synthetic flight: the plant flies the paper's trajectory
under the controller on ground truth, and the test makes its own noisy IMU,
magnetometer, barometer and GPS readings (independent of the plant's sensor
models), so the truth of every state, bias included, is known."""

import copy
import math
import random

import numpy as np
import pytest

from autopilot.control.controller import Gains, GeometricController, VehicleState
from autopilot.estimation.ekf import Ekf, EkfConfig
from sitl_plant.actuators import ActuatorCommand
from sitl_plant.dynamics import Plant, PlantConfig, RigidBodyState
from trisitl_foundation.earth import MAG_FIELD_ZURICH_NED
from trisitl_foundation.geodesy import LocalFrame
from trisitl.paper import paper_reference
from trisitl_foundation.rotations import mat_t_mul, mat_t_vec, rotation_angle

HOME = (47.397742, 8.545594, 488.0)
DT = 0.004
GYRO_BIAS = (0.003, -0.002, 0.0015)  # rad/s
ACCEL_BIAS = (0.08, -0.05, 0.10)  # m/s^2
SIGMA = {
    "gyro": 0.003 * math.sqrt(250),
    "accel": 0.03 * math.sqrt(250),
    "mag": 0.003,
    "baro": 0.1,
    "gps_h": 0.3,
    "gps_v": 0.5,
    "gps_vel": 0.05,
}


class SyntheticFlight:
    """The flight and this test's sensor readings of it, resumable: :meth:`fly` continues from where
    the last call stopped, and a deep copy continues exactly as the original would (one seeded random
    stream), so flights that are the same up to a moment share it."""

    def __init__(self, airframe, seed=1, noise=1.0, gps_outage=None, corrupt=None):
        self.frame = LocalFrame(HOME)
        self.plant = Plant(airframe, PlantConfig(dt=DT, ground=False), RigidBodyState(position=(0.0, 0.0, -5.0)))
        self.ctl = GeometricController(airframe, Gains())
        self.ref = paper_reference(sample_period=DT)
        self.rng = random.Random(seed)
        cfg = EkfConfig(
            gyro_noise=SIGMA["gyro"] / math.sqrt(250),
            accel_noise=SIGMA["accel"] / math.sqrt(250),
            baro_noise=SIGMA["baro"],
            gps_pos_noise_h=SIGMA["gps_h"],
            gps_pos_noise_v=SIGMA["gps_v"],
            gps_vel_noise=SIGMA["gps_vel"],
            gps_delay=0.0,
            gyro_bias_rw=1e-4,
            accel_bias_rw=3e-3,
            gyro_bias_init=0.01,
            accel_bias_init=0.2,
            mag_noise=SIGMA["mag"],
        )
        self.ekf = Ekf(cfg)  # the filter told this test's sensor model (bias walks loose, so they converge in 40 s)
        self.noise, self.gps_outage, self.corrupt = noise, gps_outage, corrupt
        self.k = 0  # the next sample

    def fly(self, seconds):
        """Yield (t, truth position, velocity, R, ekf) after feeding each sample, up to ``seconds`` of flight."""
        frame, plant, ctl, ekf, noise = self.frame, self.plant, self.ctl, self.ekf, self.noise
        gps_outage, corrupt, rng = self.gps_outage, self.corrupt, self.rng
        g = lambda s: rng.gauss(0.0, s * noise)  # noqa: E731
        while self.k < int(seconds / DT):
            k = self.k
            t = 1.0 + k * DT
            s, o = plant.state, plant.outputs()
            R = o.R
            r = self.ref.sample(k * DT)
            r = type(r)((r.position[0], r.position[1], r.position[2] - 5.0), r.velocity, r.acceleration, r.yaw)
            a = ctl.update(VehicleState(s.position, s.velocity, R, s.angular_velocity), r, DT).allocation
            accel = tuple(o.specific_force[i] + ACCEL_BIAS[i] * noise + g(SIGMA["accel"]) for i in range(3))
            gyro = tuple(s.angular_velocity[i] + GYRO_BIAS[i] * noise + g(SIGMA["gyro"]) for i in range(3))
            if corrupt and k in corrupt:
                accel, gyro = corrupt[k]
            ekf.update_imu(t, accel, gyro)
            m = mat_t_vec(R, MAG_FIELD_ZURICH_NED)
            ekf.update_mag(t, tuple(m[i] + g(SIGMA["mag"]) for i in range(3)))
            lat, lon, alt = frame.to_geodetic(*s.position)
            ekf.update_baro(t, 955.0, alt + g(SIGMA["baro"]))
            outage = gps_outage is not None and gps_outage[0] <= k * DT < gps_outage[1]
            if k % 25 == 0 and not outage:
                p = (
                    s.position[0] + g(SIGMA["gps_h"]),
                    s.position[1] + g(SIGMA["gps_h"]),
                    s.position[2] + g(SIGMA["gps_v"]),
                )
                ekf.update_gps(
                    t, *frame.to_geodetic(*p), tuple(s.velocity[i] + g(SIGMA["gps_vel"]) for i in range(3)), 3
                )
            yield t, k * DT, frame, s, R, ekf
            plant.step(ActuatorCommand(a.rotor_speeds, a.servo_angle))
            self.k = k + 1


def synthetic_flight(airframe, seconds=40.0, seed=1, noise=1.0, gps_outage=None, corrupt=None):
    """Yield (t, truth position, velocity, R, ekf) after feeding each sample."""
    yield from SyntheticFlight(airframe, seed, noise, gps_outage, corrupt).fly(seconds)


SHARED_S = 10.0  # s: the seeded noisy flights are the same up to here (what differs comes at 12 s), none reads it


@pytest.fixture(scope="module")
def noisy_first_10s(airframe):
    """The seeded noisy flight flown to SHARED_S, for the tests whose flights start the same (deep copies)."""
    flight = SyntheticFlight(airframe)
    for _ in flight.fly(SHARED_S):
        pass
    return flight


def test_a_copy_of_the_filter_flies_on_as_the_original(airframe):
    """What noisy_flight relies on: a copy's covariance and state stay the original's to the bit
    (the covariance prediction writes F through a view, which a copy must keep)."""
    original = SyntheticFlight(airframe)
    for _ in original.fly(2.0):
        pass
    copied = copy.deepcopy(original)
    P_2s = original.ekf.P.copy()
    for flight in (original, copied):
        for _ in flight.fly(2.5):
            pass
    assert original.ekf.aligned and not np.array_equal(original.ekf.P, P_2s)  # predicting and fusing
    assert np.array_equal(copied.ekf.P, original.ekf.P) and np.array_equal(copied.ekf.p, original.ekf.p)


def noisy_flight(first_10s, seconds, gps_outage=None, corrupt=None):
    """``synthetic_flight(airframe, seconds, gps_outage=..., corrupt=...)`` from SHARED_S on: the outage
    and the corruption both start after it."""
    flight = copy.deepcopy(first_10s)
    assert all(k * DT >= SHARED_S for k in corrupt or ()) and (gps_outage is None or gps_outage[0] >= SHARED_S)
    flight.gps_outage, flight.corrupt = gps_outage, corrupt
    return flight.fly(seconds)


def errors(ekf, frame, s, R, t):
    e = ekf.estimate(t)
    truth = LocalFrame(ekf.origin).to_ned(*frame.to_geodetic(*s.position))
    dp = np.array(e.position) - truth
    dv = np.array(e.velocity) - np.array(s.velocity)
    dth = rotation_angle(mat_t_mul(e.R, R))
    return dp, dv, dth


@pytest.fixture(scope="module")
def noisy_run(noisy_first_10s):
    rows, nees = [], []
    ekf = None
    for t, tt, frame, s, R, ekf in noisy_flight(noisy_first_10s, 40.0):
        if tt < 10.0 or ekf.estimate(t) is None:
            continue
        dp, dv, dth = errors(ekf, frame, s, R, t)
        rows.append((*dp, *dv, dth))
        if int(round(tt / DT)) % 50 == 0:
            err = np.r_[dp, dv]
            nees.append(float(err @ np.linalg.inv(ekf.P[0:6, 0:6]) @ err))
            assert np.allclose(ekf.P, ekf.P.T) and np.linalg.eigvalsh(ekf.P).min() > 0.0
    return np.array(rows), np.array(nees), ekf


def test_recovers_attitude_velocity_position(noisy_run):
    rows, _, _ = noisy_run
    att_rms = math.degrees(math.sqrt(np.mean(rows[:, 6] ** 2)))
    vel_rms = math.sqrt(np.mean(np.sum(rows[:, 3:6] ** 2, axis=1)))
    pos_rms = math.sqrt(np.mean(np.sum(rows[:, 0:3] ** 2, axis=1)))
    assert att_rms < 0.5  # deg (the goal)
    assert vel_rms < 0.1  # m/s
    assert pos_rms < 0.3  # m: GPS at 0.3 m / 0.5 m sigma, filtered


def test_recovers_the_biases(noisy_run):
    _, _, ekf = noisy_run
    sd = ekf.std()
    assert np.all(np.abs(ekf.bg - GYRO_BIAS) < 3 * sd[9:12])  # within its own 3 sigma
    assert np.allclose(ekf.bg, GYRO_BIAS, atol=6e-4)  # 0.03 deg/s of a 0.17 deg/s bias
    assert abs(ekf.ba[2] - ACCEL_BIAS[2]) < 0.02
    assert np.allclose(ekf.ba[:2], ACCEL_BIAS[:2], atol=0.05)


def test_position_velocity_errors_are_consistent_with_the_covariance(noisy_run):
    _, nees, _ = noisy_run
    # 6 degrees of freedom: a consistent filter averages about 6; over-confident ones go far above
    assert 1.0 < float(np.mean(nees)) < 15.0


def test_noiseless_flight_is_tracked_closely(airframe):
    worst = 0.0
    for t, tt, frame, s, R, ekf in synthetic_flight(airframe, seconds=20.0, noise=0.0):
        if tt > 10.0 and ekf.estimate(t) is not None:
            dp, dv, dth = errors(ekf, frame, s, R, t)
            worst = max(worst, float(np.linalg.norm(dp)))
    assert worst < 0.01


def test_garbage_sensor_values_do_not_poison_the_state(noisy_first_10s):
    corrupt = {
        3000: ((math.nan, 0.0, -9.8), (0.0, 0.0, 0.0)),
        3001: ((0.0, math.inf, -9.8), (0.0, 0.0, 0.0)),
        3002: ((1e9, 0.0, -9.8), (0.0, 0.0, 0.0)),
        3003: ((0.0, 0.0, -9.8), (1e6, 0.0, 0.0)),
    }
    last = None
    for t, tt, frame, s, R, ekf in noisy_flight(noisy_first_10s, 16.0, corrupt=corrupt):
        if tt == pytest.approx(12.1, abs=DT / 2):
            ekf.update_gps(t, math.nan, 8.5, 488.0, (0.0, 0.0, 0.0), 3)
            ekf.update_gps(t, 47.3986, 8.5456, 488.0, (0.0, 0.0, 0.0), 3)  # a 100 m jump: gated out
            ekf.update_mag(t, (math.nan, 0.0, 0.4))
            ekf.update_baro(t, 955.0, math.inf)
        last = (t, frame, s, R, ekf)
    t, frame, s, R, ekf = last
    assert ekf.rejected["imu"] >= 4 and ekf.rejected["gps_pos"] >= 1
    assert np.all(np.isfinite(ekf.P)) and np.all(np.isfinite(ekf.p))
    dp, dv, dth = errors(ekf, frame, s, R, t)
    assert np.linalg.norm(dp) < 0.5 and math.degrees(dth) < 1.0


def test_gps_outage_dead_reckons_then_recovers(noisy_first_10s):
    seen_invalid = seen_valid_after = False
    err_at_end_of_outage = None
    for t, tt, frame, s, R, ekf in noisy_flight(noisy_first_10s, 30.0, gps_outage=(12.0, 20.0)):
        if 12.0 < tt < 16.5:
            assert ekf.position_valid(t)  # still within the dead-reckoning timeout (5 s)
        if 17.5 < tt < 20.0:
            seen_invalid = seen_invalid or not ekf.position_valid(t)
            dp, _, _ = errors(ekf, frame, s, R, t)
            err_at_end_of_outage = float(np.linalg.norm(dp))
        if tt > 22.0:
            seen_valid_after = seen_valid_after or ekf.position_valid(t)
            dp, _, dth = errors(ekf, frame, s, R, t)
    assert seen_invalid and seen_valid_after
    assert err_at_end_of_outage < 20.0  # 8 s of dead reckoning on a biased IMU: drifts, but not away
    assert float(np.linalg.norm(dp)) < 0.5 and math.degrees(dth) < 1.0  # recovered


def test_the_field_comes_from_the_world_model_at_the_home_and_heading_aligns_there(airframe):
    """Sydney: the field points up and 12.8 deg east of north; the plant's magnetometer and the
    EKF's reference both come from WMM2025 there, so a vehicle at rest facing 30 deg aligns to 30 deg."""
    from sitl_plant.dynamics import Plant, PlantConfig, RigidBodyState
    from sitl_plant.sensors import SensorModel
    from trisitl_foundation.earth import magnetic_field_ned
    from trisitl_foundation.rotations import euler_from_rot, rot_from_euler, rot_to_quat

    home = (-33.86, 151.21, 30.0)
    field = magnetic_field_ned(*home)
    assert field[2] < 0.0 and math.degrees(math.atan2(field[1], field[0])) == pytest.approx(12.8, abs=0.5)
    q = rot_to_quat(rot_from_euler(0.0, 0.0, math.radians(30.0)))
    plant = Plant(airframe, PlantConfig(dt=DT), RigidBodyState(quaternion=q))
    sensors = SensorModel(home, rate=250.0)
    assert sensors.mag_field_ned == field
    ekf = Ekf()
    for k in range(100):
        r = sensors.read(plant.outputs(), k)
        t = 1.0 + k * DT
        ekf.update_imu(t, r.accel, r.gyro)
        ekf.update_mag(t, r.mag)
        if r.gps is not None:
            ekf.update_gps(t, r.gps.lat * 1e-7, r.gps.lon * 1e-7, r.gps.alt * 1e-3, (0.0, 0.0, 0.0), 3)
    assert ekf.aligned and ekf.field == pytest.approx(field, abs=1e-6)
    assert math.degrees(euler_from_rot(ekf.estimate(t).R)[2]) == pytest.approx(30.0, abs=0.05)


def test_a_seeded_flight_on_the_ekf_repeats_to_the_bit_and_another_seed_differs(airframe):
    """Headless campaigns: the whole vehicle on the EKF and noisy sensors is a pure function of its seed."""
    from trisitl.headless import SimulatedVehicle

    def flight(seed):
        v = SimulatedVehicle(airframe, estimator="ekf", sensor_noise="default", seed=seed)
        v.run(2.0)
        assert v.commander.arm().ok and v.commander.nav_commands.takeoff().ok
        v.run(6.0)
        return v.plant.state, v.estimator.bg.tolist()

    five = flight(5)
    assert flight(5) == five
    assert flight(6) != five
