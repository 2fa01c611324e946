"""Follow-me (FOLLOW_TARGET, PX4's AUTO/FOLLOW_TARGET), in-process on SimulatedVehicle: a target
moved along a line at constant speed is followed at FLW_TGT_DST behind and FLW_TGT_HT up (the
plant's truth against the target's true position), from QGroundControl-like (5 Hz, position and
velocity) and MAVSDK-like (1 Hz, position only) reports; the smoothing of a noisy target; the
FOLLOW_TARGET handler; the refusals. PX4's own follow-me tests (test/mavsdk_tests: the follow angle
changed while streaming, a slow target's angle from north, the sticks adjusting height, distance and
angle) in-process, and a no-flip sweep of angle changes."""

from __future__ import annotations

import copy
import math
import random

import pytest

from autopilot.navigator.follow_target import TargetEstimator
from autopilot.mavlink.follow_target_input import CAP_POS, CAP_VEL, FollowTargetInput
from autopilot.mavlink.telemetry import Telemetry
from autopilot.system.modes import Mode, custom_mode
from trisitl_foundation import px4_modes
from trisitl_foundation.geodesy import ned_to_geodetic
from trisitl_foundation.mavlink_io import mavlink
from trisitl_foundation.rotations import euler_from_rot, quat_to_rot
from trisitl.headless import SimulatedVehicle
from test_no_flip import TILT_MAX, Watch, assert_upright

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
            c.nav_commands.follow_target((n, e0, home[2]), (SPEED, 0.0, 0.0) if with_velocity else None)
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


@pytest.mark.parametrize(
    "period, with_velocity", [(0.2, True), (1.0, False)], ids=["5 Hz with velocity", "1 Hz position only"]
)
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
    """A target at constant velocity reported at 5 Hz with 1 m (1 sigma) of position noise (its first
    report with its velocity, the rest without): PX4 fuses a position at most every 0.5 s, here every
    third; the estimate's error falls with a higher FLW_TGT_RS (PX4's default 0.1 follows the noise:
    1.8 m RMS; 0.9: 0.54 m)."""
    errors, fused = {}, {}
    for rs in (0.1, 0.9):
        rng = random.Random(3)
        est, t, dt, errs, fused[rs] = TargetEstimator(), 0.0, 0.004, [], 0
        for k in range(60 * 250):
            t += dt
            est.predict(dt, t)
            if k % 50 == 0:
                fused[rs] += est.measure(
                    t, (SPEED * t + rng.gauss(0, 1), rng.gauss(0, 1), 0.0), (SPEED, 0.0, 0.0) if k == 0 else None, rs
                )
            if t > 30.0:
                errs.append(math.hypot(est.p[0] - SPEED * t, est.p[1]))
        errors[rs] = math.sqrt(sum(e * e for e in errs) / len(errs))
    assert fused == {0.1: 100, 0.9: 100}  # of 300 reports
    assert errors[0.9] < 0.6 and errors[0.1] > 1.5, errors


def test_target_estimator_tracks_a_steady_target_exactly_and_stops_when_stale():
    est = TargetEstimator()
    for k in range(100):  # 1 Hz, position only
        est.predict(1.0, float(k))
        est.measure(float(k), (SPEED * k, 0.0, 0.0), None, 0.5)
    assert est.p[0] == pytest.approx(SPEED * 99, abs=1e-3) and est.v[0] == pytest.approx(SPEED, abs=1e-3)
    assert not est.measure(99.5, (SPEED * 99, 0.0, 0.0), None, 0.5)  # the same report again: not fused
    assert not est.measure(99.5, (SPEED * 99.5, 0.0, 0.0), None, 0.5)  # a new one 0.5 s on: not yet (PX4: more)
    assert est.measure(99.5, (SPEED * 99.5, 0.0, 0.0), (SPEED, 0.0, 0.0), 0.5)  # with a velocity: that is fused
    est.predict(0.5, 102.6)  # 3.1 s without a report: stale, stands where it was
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
    hb = Telemetry(v.stack, 1).status.heartbeat()
    assert hb.custom_mode == custom_mode(Mode.FOLLOW) == px4_modes.encode(4, 8)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    origin = v.stack.estimator.origin
    lat, lon, alt = ned_to_geodetic(origin, 20.0, -5.0, c.home[2])
    handler = FollowTargetInput(v.stack, None)

    def msg(caps, vel=(1.0, 0.0, 0.0)):
        return mavlink.MAVLink_follow_target_message(
            0,
            caps,
            round(lat * 1e7),
            round(lon * 1e7),
            alt,
            list(vel),
            [0.0] * 3,
            [1.0, 0, 0, 0],
            [0.0] * 3,
            [0.0] * 3,
            0,
        )

    est = c.navigator.modes[Mode.FOLLOW].estimator
    handler.on_follow_target(msg(CAP_VEL), None)  # no position capability: no target
    assert est.p is None
    handler.on_follow_target(msg(CAP_POS | CAP_VEL), None)
    assert est.p == pytest.approx((20.0, -5.0, c.home[2]), abs=0.02) and est.v == (1.0, 0.0, 0.0)
    # MAVSDK 4 sets only the POS bit, its velocity given or NaN: a finite velocity is used (as PX4
    # uses it); zeros without the VEL bit are the spec's "unknown"
    for vel, used in (((2.0, 0.5, 0.0), True), ((math.nan,) * 3, False), ((0.0, 0.0, 0.0), False)):
        est.reset()
        handler.on_follow_target(msg(CAP_POS, vel), None)
        assert est.v == (vel if used else (0.0, 0.0, 0.0)), vel


# --- PX4's follow-me tests (test/mavsdk_tests/autopilot_tester_follow_me.py), in-process
ANGLE_CHANGES = {5: 180.0, 20: 0.0, 35: 45.0, 55: -45.0}  # sample (1 s each): the follow angle set there
PX4_TOLERANCE = 11.0  # m, each axis of the offset, PX4's test's
STAIRCASE = 2.0  # m: PX4's test target jumps 2 m at each report and is checked just before the next


@pytest.fixture(scope="module")
def at_ten_metres(hovering):
    """Holding 10 m above home, as PX4's follow-me tests take off."""
    v = copy.deepcopy(hovering)
    p = v.plant.state.position
    assert v.commander.nav_commands.reposition((p[0], p[1], v.commander.home[2] - 10.0), None, None).ok
    v.run(8.0)
    return v


def px4_noise(count: int, std: float) -> tuple[float, float, float]:
    rng = random.Random(count)  # PX4's test: a generator seeded with the target's update count
    return rng.gauss(0.0, std), rng.gauss(0.0, std), rng.gauss(0.0, std)


def straight_line(v, speed: float, with_velocity: bool, noisy: bool, period: float = 1.0):
    """PX4's straight_line_test: a target starting where the vehicle is, moving north ``speed`` m per
    sample from sample 6 on, reported every sample (``period`` s), FLW_TGT_FA set at ANGLE_CHANGES (with
    FLW_TGT_HT 10, FLW_TGT_DST 8, FLW_TGT_RS 0.1, FLW_TGT_MAX_VEL 15, as MAVSDK's set_config), and each
    sample from 10 after a change checked: returns [(sample, angle, offset north, offset east, height)]
    and the no-flip watch."""
    c, home = v.commander, v.commander.home
    p = v.plant.state.position
    target = [p[0], p[1]]
    assert c.set_mode(Mode.FOLLOW).ok
    checks, watch, angle, check_from, count = [], Watch(), None, min(ANGLE_CHANGES) + 10, 0
    for i in range(75):
        s = v.plant.state
        if i in ANGLE_CHANGES:
            angle = ANGLE_CHANGES[i]
            for name, value in (
                ("FLW_TGT_HT", 10.0),
                ("FLW_TGT_DST", 8.0),
                ("FLW_TGT_FA", angle),
                ("FLW_TGT_RS", 0.1),
                ("FLW_TGT_MAX_VEL", 15.0),
            ):
                v.params.set(name, value)
            check_from = i + 10
        if i >= check_from:
            checks.append((i, angle, s.position[0] - target[0], s.position[1] - target[1], home[2] - s.position[2]))
        moving = i > min(ANGLE_CHANGES)
        if moving:
            target[0] += speed
            count += 1
        n = px4_noise(count, 1.0) if noisy else (0.0, 0.0, 0.0)
        nv = px4_noise(count, 0.1) if noisy else (0.0, 0.0, 0.0)
        vel = (nv[0] + (speed / period if moving else 0.0), nv[1], nv[2]) if with_velocity else None
        c.nav_commands.follow_target((target[0] + n[0], target[1] + n[1], home[2] + n[2]), vel)
        v.run(period, watch)
    assert c.mode is Mode.FOLLOW
    return checks, watch


def offset_errors(checks) -> dict:
    """The worst error of the offset from the expected one (FLW_TGT_DST at the angle from north, PX4's
    check: each axis), per angle."""
    worst: dict = {}
    for i, angle, dn, de, height in checks:
        a = math.radians(angle)
        err = max(abs(dn - 8.0 * math.cos(a)), abs(de - 8.0 * math.sin(a)))
        worst[angle] = max(worst.get(angle, 0.0), err)
        assert abs(height - 10.0) <= 1.5, (i, height)  # PX4's altitude check
    assert len(worst) == len(ANGLE_CHANGES)
    return worst


@pytest.mark.parametrize(
    "with_velocity, noisy, tolerance",
    [(False, False, STAIRCASE + 0.3), (True, False, STAIRCASE + 0.1), (False, True, 9.0), (True, True, 4.5)],
    ids=["position", "position and velocity", "position with PX4's noise", "position and velocity with PX4's noise"],
)
def test_follow_angle_changes_as_px4_streaming_test(at_ten_metres, with_velocity, noisy, tolerance):
    """PX4's test_follow_target_streaming: 2 m/s north at 1 Hz; 10 s after each change the vehicle is at
    FLW_TGT_DST from the target at the follow angle from its course (180 behind, 0 ahead, 45 front
    right, -45 front left). Measured, worst over each angle's checks: 2.22 m (position), 2.05 m (with
    velocity; both the staircase target's 2 m), with PX4's noise (1 m, 0.1 m/s) 7.7 m (position: the
    target's course from noisy 1 Hz positions as it starts, the checks behind it 3.9 to 8.1 m with the
    reports 0 to 0.1 s late) and 3.7 m (with velocity, 3.5 to 3.7 m); PX4's test allows 11 m."""
    checks, watch = straight_line(copy.deepcopy(at_ten_metres), 2.0, with_velocity, noisy)
    worst = offset_errors(checks)
    print("follow-me streaming, worst offset error per angle (m):", {a: round(e, 2) for a, e in worst.items()})
    assert max(worst.values()) < min(tolerance, PX4_TOLERANCE), worst
    assert watch.tilt < TILT_MAX


def test_follow_angle_from_north_for_a_slow_target(at_ten_metres):
    """Below 1 m/s PX4 does not track the target's course: the follow angle is measured from north, the
    course PX4 starts with. PX4's streaming test with the target at 0.5 m/s (as if its one report a
    second came every 4 s of the vehicle's clock): after each change the vehicle sits at the angle from
    north. Measured: worst 0.62 m (before, the angle stayed where it first was: 15.3 m off)."""
    checks, watch = straight_line(copy.deepcopy(at_ten_metres), 2.0, False, False, period=4.0)
    worst = offset_errors(checks)
    print("follow-me, a 0.5 m/s target: worst offset error per angle (m):", {a: round(e, 2) for a, e in worst.items()})
    assert max(worst.values()) < STAIRCASE + 1.0, worst
    assert watch.tilt < TILT_MAX


def test_follow_sticks_adjust_height_distance_and_angle(at_ten_metres):
    """PX4's test_follow_target_rc_adjustment: a standing target where the vehicle is, FLW_TGT_FA 0 (in
    front: north), FLW_TGT_DST 10, FLW_TGT_HT 10, FLW_TGT_MAX_VEL 8; MANUAL_CONTROL at 50 Hz: 3 s of full
    throttle raise the follow height (PX4: 1.5 m/s, the test wants more than half: 2.25 m), 3 s of full
    pitch forward move the distance out (2 m/s; more than a quarter: 1.5 m), 3 s of full roll right turn
    the angle clockwise (min(1.5 rad/s, 8 m/s / distance); more than half). Measured: 2.58 m, 3.45 m,
    1.25 rad (the settings move only while the vehicle keeps up, as PX4's)."""
    v = copy.deepcopy(at_ten_metres)
    c, home = v.commander, v.commander.home
    for name, value in (("FLW_TGT_HT", 10.0), ("FLW_TGT_DST", 10.0), ("FLW_TGT_FA", 0.0), ("FLW_TGT_MAX_VEL", 8.0)):
        v.params.set(name, value)
    p = v.plant.state.position
    target = (p[0], p[1], home[2])
    assert c.set_mode(Mode.FOLLOW).ok
    watch = Watch()

    def measure():
        s = v.plant.state.position
        return (
            home[2] - s[2],
            math.hypot(s[0] - target[0], s[1] - target[1]),
            math.atan2(s[1] - target[1], s[0] - target[0]),
        )

    def fly(seconds: float, x: float, y: float, z: float):
        for _ in range(round(seconds * 50)):
            c.nav_commands.follow_target(target, None)
            assert c.nav_commands.manual_control(x * 1000, y * 1000, z * 1000, 0.0).ok
            v.run(0.02, watch)

    fly(5.0, 0.0, 0.0, 0.5)
    h0, d0, a0 = measure()
    assert a0 == pytest.approx(0.0, abs=0.05) and d0 == pytest.approx(10.0, abs=0.3)  # in front: north
    fly(3.0, 0.0, 0.0, 1.0)
    fly(2.0, 0.0, 0.0, 0.5)
    h1, d1, _ = measure()
    fly(3.0, 1.0, 0.0, 0.5)
    fly(2.0, 0.0, 0.0, 0.5)
    _, d2, a2 = measure()
    fly(3.0, 0.0, 1.0, 0.5)
    fly(2.0, 0.0, 0.0, 0.5)
    _, d3, a3 = measure()
    turned = math.remainder(a3 - a2, 2 * math.pi)
    print(f"sticks: height +{h1 - h0:.2f} m, distance +{d2 - d1:.2f} m, angle +{turned:.2f} rad")
    assert h1 - h0 > 1.5 * 3.0 * 0.5
    assert d2 - d1 > 2.0 * 3.0 * 0.25
    assert turned > min(1.5, 8.0 / d3) * 3.0 * 0.5
    assert c.mode is Mode.FOLLOW
    assert watch.tilt < TILT_MAX


@pytest.mark.parametrize("angle_at, angle", [(0.5, 180.0), (3.3, 0.0), (6.1, -135.0), (9.7, 90.0)])
def test_follow_angle_change_at_any_moment_never_flips(at_ten_metres, angle_at, angle):
    """No-flip: a target running north at 5 m/s reported at 5 Hz, FLW_TGT_FA changed mid-flight (also by
    180 deg, the whole way round) with FLW_TGT_MAX_VEL 20 and the sticks pushed at once: the peak tilt
    stays within MPC_TILTMAX_AIR, the reference's acceleration jerk-limited."""
    v = copy.deepcopy(at_ten_metres)
    c, home = v.commander, v.commander.home
    v.params.set("FLW_TGT_MAX_VEL", 20.0)
    v.params.set("FLW_TGT_HT", 10.0)
    p = v.plant.state.position
    assert c.set_mode(Mode.FOLLOW).ok
    watch, t0 = Watch(), v.time
    for _ in range(100):  # 20 s
        t = v.time - t0
        if abs(t - angle_at) < 0.1:
            v.params.set("FLW_TGT_FA", angle)
        sticks = (1000.0, -1000.0, 1000.0) if angle_at + 2.0 < t < angle_at + 4.0 else (0.0, 0.0, 500.0)
        c.nav_commands.manual_control(*sticks, 0.0)
        c.nav_commands.follow_target((p[0] + 5.0 * t, p[1], home[2]), (5.0, 0.0, 0.0))
        v.run(0.2, watch)
    assert c.mode is Mode.FOLLOW
    assert_upright(v, watch, what=f"follow angle {angle} at {angle_at} s")
