"""Follow-me (FOLLOW_TARGET, PX4's AUTO/FOLLOW_TARGET), in-process on SimulatedVehicle: a target
moved along a line at constant speed is followed at FLW_TGT_DST behind and FLW_TGT_HT up (the
plant's truth against the target's true position), from QGroundControl-like (5 Hz, position and
velocity) and MAVSDK-like (1 Hz, position only) reports; the smoothing of a noisy target; the
FOLLOW_TARGET handler; the refusals."""

from __future__ import annotations

import copy
import math
import random

import pytest

from autopilot.follow_target import TargetEstimator
from autopilot.mavlink.follow_target_input import CAP_POS, CAP_VEL, FollowTargetInput
from autopilot.mavlink.telemetry import Telemetry
from autopilot.modes import Mode, custom_mode
from trisitl.foundation import px4_modes
from trisitl.foundation.geodesy import ned_to_geodetic
from trisitl.foundation.mavlink_io import mavlink
from trisitl.foundation.rotations import euler_from_rot, quat_to_rot
from trisitl.headless import SimulatedVehicle

SPEED = 2.0  # m/s, the target's, north along a line
DST, HT = 8.0, 8.0  # FLW_TGT_DST, FLW_TGT_HT defaults
FOLLOW_S = 20.0  # s flown in Follow-me
SETTLED_S = 14.0  # s: climbed to FLW_TGT_HT, caught up and steady (measured: within 0.02 m by 12 s at 1 Hz)
DIST_TOL = 0.1  # m
HEIGHT_TOL = 0.05  # m
SPEED_TOL = 0.05  # m/s
YAW_TOL = math.radians(2.0)


@pytest.fixture(scope="module")
def hovering(hover_snapshot):
    return copy.deepcopy(hover_snapshot)  # the session's take-off (conftest.py)


def follow_a_line(hovering, period: float, with_velocity: bool, east_offset: float = 0.0, params=None):
    """Follow-me with the target reported every ``period`` s, starting DST ahead of the vehicle and
    moving north at SPEED; returns the vehicle and the samples after SETTLED_S:
    (distance, height above home, north speed, yaw error from facing the target, target north - vehicle north)."""
    v = copy.deepcopy(hovering)
    for name, value in (params or {}).items():
        v.params.set(name, value)
    c = v.commander
    home = c.home
    p0 = v.plant.state.position
    n0, e0, t0 = p0[0] + DST, p0[1] + east_offset, v.time
    assert c.set_mode(Mode.FOLLOW).ok
    sent = {"next": t0}
    samples = []

    def each_step(v):
        t = v.time
        n = n0 + SPEED * (t - t0)
        if t >= sent["next"]:
            sent["next"] += period
            c.follow_target((n, e0, home[2]), (SPEED, 0.0, 0.0) if with_velocity else None)
        if t - t0 < SETTLED_S:
            return
        s = v.plant.state
        dn, de = n - s.position[0], e0 - s.position[1]
        yaw = euler_from_rot(quat_to_rot(s.quaternion))[2]
        yaw_err = abs((yaw - math.atan2(de, dn) + math.pi) % (2 * math.pi) - math.pi)
        samples.append((math.hypot(dn, de), home[2] - s.position[2], s.velocity[0], yaw_err, dn))

    v.run(FOLLOW_S, each_step)
    assert c.mode is Mode.FOLLOW
    return v, samples


@pytest.mark.parametrize("period, with_velocity", [(0.2, True), (1.0, False)], ids=["5 Hz with velocity",
                                                                                    "1 Hz position only"])
def test_follow_keeps_its_distance_behind_a_target_on_a_line(hovering, period, with_velocity):
    v, samples = follow_a_line(hovering, period, with_velocity)
    assert len(samples) > 1400
    dist_err = max(abs(s[0] - DST) for s in samples)
    assert dist_err < DIST_TOL, dist_err
    assert max(abs(s[1] - HT) for s in samples) < HEIGHT_TOL
    assert max(abs(s[2] - SPEED) for s in samples) < SPEED_TOL
    assert max(s[3] for s in samples) < YAW_TOL  # the nose on the target
    assert min(s[4] for s in samples) > DST - DIST_TOL  # behind it (FLW_TGT_FA 180): the target is north
    print(f"follow-me at {1 / period:g} Hz: distance error {dist_err:.3f} m over {len(samples)} samples")


@pytest.mark.sitl  # a third flight: kept out of the quick in-process run (tests/README.md)
def test_follow_angle_puts_the_vehicle_to_the_right_of_the_course(hovering):
    """FLW_TGT_FA 90: to the right of a northbound target (east of it), flown round to from behind
    at FLW_TGT_MAX_VEL at most."""
    v, samples = follow_a_line(hovering, 0.2, True, params={"FLW_TGT_FA": 90.0})
    assert max(abs(s[0] - DST) for s in samples) < DIST_TOL
    assert max(abs(s[4]) for s in samples) < DIST_TOL  # abreast of the target


def test_target_estimator_smooths_a_noisy_target():
    """A target at constant velocity reported at 5 Hz with 1 m (1 sigma) of position noise: the
    estimate's error falls with a higher FLW_TGT_RS (PX4's default 0.1 follows the noise: 1.7 m
    RMS; 0.9: 0.44 m)."""
    errors = {}
    for rs in (0.1, 0.9):
        rng = random.Random(3)
        est, t, dt, errs = TargetEstimator(), 0.0, 0.004, []
        for k in range(60 * 250):
            t += dt
            est.predict(dt, t)
            if k % 50 == 0:
                est.measure(t, (SPEED * t + rng.gauss(0, 1), rng.gauss(0, 1), 0.0), None, rs)
            if t > 30.0:
                errs.append(math.hypot(est.p[0] - SPEED * t, est.p[1]))
        errors[rs] = math.sqrt(sum(e * e for e in errs) / len(errs))
    assert errors[0.9] < 0.5 < errors[0.1], errors


def test_target_estimator_tracks_a_steady_target_exactly_and_stops_when_stale():
    est = TargetEstimator()
    for k in range(100):  # 1 Hz, position only
        est.predict(1.0, float(k))
        est.measure(float(k), (SPEED * k, 0.0, 0.0), None, 0.5)
    assert est.p[0] == pytest.approx(SPEED * 99, abs=1e-3) and est.v[0] == pytest.approx(SPEED, abs=1e-3)
    assert not est.measure(99.5, (SPEED * 99, 0.0, 0.0), None, 0.5)  # the same report again: not fused
    est.predict(0.5, 102.5)  # 3.5 s without a report: stale, stands where it was
    assert est.v == (0.0, 0.0, 0.0)


def test_follow_target_message_and_refusals(hovering, airframe):
    """FOLLOW_TARGET off the wire (degE7, AMSL) reaches the mode's estimate in local NED; the
    HEARTBEAT shows PX4's AUTO/FOLLOW_TARGET; on the ground the mode is refused."""
    ground = SimulatedVehicle(airframe)
    ground.run(0.2)
    r = ground.commander.set_mode(Mode.FOLLOW)
    assert not r.ok and "take off" in r.reason

    v = copy.deepcopy(hovering)
    c = v.commander
    assert c.set_mode(Mode.FOLLOW).ok
    hb = Telemetry(v.stack, 1).heartbeat()
    assert hb.custom_mode == custom_mode(Mode.FOLLOW) == px4_modes.encode(4, 8)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    origin = v.stack.estimator.origin
    lat, lon, alt = ned_to_geodetic(origin, 20.0, -5.0, c.home[2])
    handler = FollowTargetInput(v.stack, None)

    def msg(caps):
        return mavlink.MAVLink_follow_target_message(0, caps, round(lat * 1e7), round(lon * 1e7), alt,
                                                     [1.0, 0.0, 0.0], [0.0] * 3, [1.0, 0, 0, 0], [0.0] * 3,
                                                     [0.0] * 3, 0)

    est = c.navigator.modes[Mode.FOLLOW].estimator
    handler.on_follow_target(msg(CAP_VEL), None)  # no position capability: no target
    assert est.p is None
    handler.on_follow_target(msg(CAP_POS | CAP_VEL), None)
    assert est.p == pytest.approx((20.0, -5.0, c.home[2]), abs=0.02) and est.v == (1.0, 0.0, 0.0)
