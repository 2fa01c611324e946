"""Orbit (MAV_CMD_DO_ORBIT, PX4's POSCTL/ORBIT mode), in-process on SimulatedVehicle: the circle
flown (radius and speed from the plant's truth), both directions, the yaw behaviours, the refusals,
and the command itself through the node's command function (ACK result, ORBIT_EXECUTION_STATUS)."""

from __future__ import annotations

import copy
import math

import pytest

from autopilot.system.command_result import Result
from autopilot.mavlink.commands import CommandContext, NodeServices, run_command
from autopilot.mavlink.telemetry import DEFAULT_RATES, Streams, Telemetry
from autopilot.system.modes import Mode, custom_mode
from autopilot.navigator.orbit import (
    YAW_FRONT_TANGENT,
    YAW_FRONT_TO_CENTRE,
    YAW_INITIAL_HEADING,
    YAW_RC_CONTROLLED,
    OrbitRequest,
)
from trisitl_foundation import px4_modes
from trisitl_foundation.geodesy import geodetic_to_ned
from trisitl_foundation.mavlink_io import mavlink
from trisitl_foundation.rotations import euler_from_rot, quat_to_rot
from trisitl.headless import SimulatedVehicle
from test_no_flip import Watch, assert_upright

RADIUS = 10.0  # m
SPEED = 2.0  # m/s
RADIUS_TOL = 0.5  # m, the issue's
SPEED_TOL = 0.1  # m/s
YAW_TOL = math.radians(3.0)
CENTRE_OFFSET = (5.0, 0.0)  # m from the hovering vehicle: it starts inside the circle, 5 m from it
APPROACH_S = 9.0  # s: out to the circle and up to speed (measured: on it at 2 m/s 8 s after the command)
ORBIT_S = 12.0  # s flown on the circle and measured (24 m, 0.38 of a lap)


def approach_time(distance: float, cruise: float = 3.0, acc: float = 2.0, jerk: float = 4.0) -> float:
    """s PX4 takes to fly ``distance`` m from rest to rest at MPC_XY_CRUISE, MPC_ACC_HOR and MPC_JERK_AUTO
    (the defaults): a jerk-limited ramp up to cruise (``cruise / acc + acc / jerk`` s, half of it in
    distance at cruise), at cruise, and the same ramp down; long enough to reach cruise."""
    ramp = cruise / acc + acc / jerk
    assert distance >= cruise * ramp and cruise >= acc * acc / jerk
    return distance / cruise + ramp


@pytest.fixture(scope="module")
def hovering(hover_snapshot):
    return copy.deepcopy(hover_snapshot)  # the session's take-off (conftest.py)


class Track:
    """The truth's distance from the centre, horizontal speed, angle swept and yaw error, after ``after``."""

    def __init__(self, centre, after: float, yaw_expected=None):
        self.centre, self.after, self.yaw_expected = centre, after, yaw_expected
        self.radii, self.speeds, self.yaw_errors = [], [], []
        self.swept = 0.0
        self._theta = None
        self.watch = Watch()

    def __call__(self, v: SimulatedVehicle) -> None:
        self.watch(v)
        s = v.plant.state
        dn, de = s.position[0] - self.centre[0], s.position[1] - self.centre[1]
        theta = math.atan2(de, dn)
        if v.plant.time < self.after or self._theta is None:
            self._theta = theta
            return
        self.swept += (theta - self._theta + math.pi) % (2 * math.pi) - math.pi
        self._theta = theta
        self.radii.append(math.hypot(dn, de))
        self.speeds.append(math.hypot(s.velocity[0], s.velocity[1]))
        if self.yaw_expected is not None:
            yaw = euler_from_rot(quat_to_rot(s.quaternion))[2]
            want = self.yaw_expected(v, theta)
            self.yaw_errors.append(abs((yaw - want + math.pi) % (2 * math.pi) - math.pi))


def fly_orbit(hovering, radius, yaw_behaviour=None, yaw_expected=None):
    v = copy.deepcopy(hovering)
    p0 = v.plant.state.position
    centre = (p0[0] + CENTRE_OFFSET[0], p0[1] + CENTRE_OFFSET[1])
    r = v.commander.nav_commands.orbit(OrbitRequest(radius, SPEED, yaw_behaviour, centre, None))
    assert r.ok and r.reason == "", r.reason
    assert v.commander.mode is Mode.ORBIT
    track = Track(centre, v.plant.time + APPROACH_S, yaw_expected)
    v.run(APPROACH_S + ORBIT_S, track)
    assert_upright(v, track.watch, what=f"orbit {radius} m")
    assert -v.plant.state.position[2] == pytest.approx(-p0[2], abs=0.1)  # at the altitude it had (NaN)
    return v, track


def facing_centre(v, theta):
    return theta + math.pi


def along_the_tangent_ccw(v, theta):  # counter-clockwise: the velocity is 90 deg before the direction from the centre
    return theta - math.pi / 2


@pytest.mark.parametrize(
    "radius, yaw_behaviour, yaw_expected",
    [
        (RADIUS, None, facing_centre),  # NaN: PX4's default, front to the centre
        (-RADIUS, YAW_FRONT_TANGENT, along_the_tangent_ccw),
    ],
    ids=["clockwise facing the centre", "counter-clockwise front tangent"],
)
def test_orbit_flies_the_circle_at_its_speed(hovering, radius, yaw_behaviour, yaw_expected):
    """10 m at 2 m/s, either way; measured (truth, 9 to 21 s after the command): radius error at most
    0.03 m, speed 2.005 m/s, yaw within 0.3 deg. Then, counter-clockwise, a second DO_ORBIT while
    orbiting, all NaN but the yaw behaviour (initial heading): the same circle, the heading held."""
    v, track = fly_orbit(hovering, radius, yaw_behaviour, yaw_expected)
    err = max(abs(r - RADIUS) for r in track.radii)
    assert err < RADIUS_TOL, err
    assert max(abs(s - SPEED) for s in track.speeds) < SPEED_TOL
    # swept angle: clockwise seen from above is north -> east, theta = atan2(east, north) increasing
    expected = math.copysign(SPEED * ORBIT_S / RADIUS, radius)
    assert track.swept == pytest.approx(expected, rel=0.03)
    assert max(track.yaw_errors) < YAW_TOL
    if radius > 0:
        return
    c = v.commander
    heading = c.yaw
    assert c.nav_commands.orbit(OrbitRequest(None, None, YAW_INITIAL_HEADING, None, None)).ok
    track = Track(c.navigator.modes[Mode.ORBIT].centre, v.plant.time, lambda s, theta: heading)
    v.run(6.0, track)
    assert max(track.yaw_errors) < YAW_TOL
    assert max(abs(r - RADIUS) for r in track.radii) < RADIUS_TOL
    assert min(track.speeds) > SPEED - SPEED_TOL
    assert c.navigator.modes[Mode.ORBIT].radius == -RADIUS


def test_orbit_refusals_change_nothing(hovering, airframe):
    v = copy.deepcopy(hovering)
    c = v.commander
    here = v.plant.state.position[:2]
    bad = {
        "radius 0": OrbitRequest(0.0, SPEED, None, here, None),
        "radius beyond 1000 m": OrbitRequest(1500.0, SPEED, None, here, None),
        "velocity not finite": OrbitRequest(RADIUS, math.inf, None, here, None),
        "velocity negative": OrbitRequest(RADIUS, -1.0, None, here, None),
        "centre not finite": OrbitRequest(RADIUS, SPEED, None, (math.inf, 0.0), None),
        "centre 20 km away": OrbitRequest(RADIUS, SPEED, None, (20_000.0, 0.0), None),
        "RC yaw": OrbitRequest(RADIUS, SPEED, YAW_RC_CONTROLLED, here, None),
        "unknown yaw": OrbitRequest(RADIUS, SPEED, 9, here, None),
    }
    for what, req in bad.items():
        r = c.nav_commands.orbit(req)
        assert r.result is Result.DENIED and r.reason.startswith("Orbit denied"), what
        assert c.mode is Mode.HOLD, what
    r = c.set_mode(Mode.ORBIT)  # a mode change alone: no circle to fly
    assert r.result is Result.DENIED and "DO_ORBIT" in r.reason
    # too fast for the radius: flown at the limit (2 m/s^2 of centripetal acceleration at most,
    # 0.8 MPC_ACC_HOR here: sqrt(1.6 x 10) = 4 m/s), and said
    r = c.nav_commands.orbit(OrbitRequest(RADIUS, 8.0, None, here, None))
    assert r.ok and "limited to 4.0 m/s" in r.reason
    assert c.navigator.modes[Mode.ORBIT].speed == pytest.approx(4.0)
    # on the ground: refused
    g = SimulatedVehicle(airframe)
    g.run(0.2)
    assert g.commander.arm().ok
    assert (
        g.commander.nav_commands.orbit(OrbitRequest(RADIUS, SPEED, None, None, None)).result
        is Result.TEMPORARILY_REJECTED
    )


def _services(v: SimulatedVehicle) -> NodeServices:
    streams = {name: Streams(rates) for name, rates in DEFAULT_RATES.items()}
    return NodeServices(v.stack, v.params, Telemetry(v.stack, 1), streams, lambda: None)


def _command(services, command, p, frame=None):
    return run_command(command, CommandContext(None, tuple(p), frame, "gcs", services))


def test_do_orbit_command_mode_status_and_change_speed(hovering):
    """DO_ORBIT as MAVSDK's action.do_orbit sends it: NaN centre (here), NaN altitude (current);
    the HEARTBEAT shows PX4's POSCTL/ORBIT, ORBIT_EXECUTION_STATUS the circle; DO_CHANGE_SPEED keeps
    the orbit's speed (PX4's multicopter Orbit ignores it)."""
    v = copy.deepcopy(hovering)
    s = _services(v)
    e = v.commander.estimate
    nan = math.nan
    for p in (
        [0.0, 2.0, 0, nan, nan, nan, nan],
        [RADIUS, nan, 0, nan, math.inf, 0.0, nan],
        [RADIUS, 2.0, 0, nan, 91.0, e.lon, nan],
    ):
        out = _command(s, mavlink.MAV_CMD_DO_ORBIT, p)
        assert out.result.result is Result.DENIED and out.result.reason, p
    assert s.telemetry.status.orbit_execution_status() is None  # not orbiting
    out = _command(s, mavlink.MAV_CMD_DO_ORBIT, [-RADIUS, SPEED, YAW_FRONT_TO_CENTRE, nan, nan, nan, nan])
    assert out.result.ok, out.result.reason
    hb = s.telemetry.status.heartbeat()
    assert hb.custom_mode == custom_mode(Mode.ORBIT) == px4_modes.encode(3, 1)
    assert px4_modes.name(hb.custom_mode) == "POSCTL_ORBIT"
    status = s.telemetry.status.orbit_execution_status()
    assert status.radius == -RADIUS and status.frame == mavlink.MAV_FRAME_GLOBAL
    assert status.x == round(e.lat * 1e7) and status.y == round(e.lon * 1e7)
    assert status.z == pytest.approx(e.alt, abs=1e-3)
    v.run(10.0)
    out = _command(s, mavlink.MAV_CMD_DO_CHANGE_SPEED, [1, 4.0, -1, 0])
    assert out.result.ok and "keeps its speed" in out.result.reason
    v.run(3.0)
    sp = math.hypot(*v.plant.state.velocity[:2])
    assert sp == pytest.approx(SPEED, abs=SPEED_TOL)
    # a second DO_ORBIT with the new velocity, the rest NaN: faster on the same circle
    assert _command(s, mavlink.MAV_CMD_DO_ORBIT, [nan, 3.0, nan, nan, nan, nan, nan]).result.ok
    v.run(6.0)
    assert math.hypot(*v.plant.state.velocity[:2]) == pytest.approx(3.0, abs=SPEED_TOL)
    assert s.telemetry.status.orbit_execution_status().radius == -RADIUS


# MAVSDK's do_orbit example: a centre 54.6 m from home, 10 m radius, 2 m/s, 10 m above home, sent as MAVSDK
# (3.17 and 4) sends it: COMMAND_INT, frame GLOBAL_RELATIVE_ALT, z its absolute_altitude_m (AMSL)
EXAMPLE_CENTRE = (47.398036222362471, 8.5450146439425509)
EXAMPLE_HEIGHT = 10.0  # m above home
ON_CIRCLE_M = 2.0  # PX4's horizontal acceptance of the circle (FlightTaskOrbit)


def fly_far_orbit(hovering, centre_deg=EXAMPLE_CENTRE, height=EXAMPLE_HEIGHT, seconds=40.0, before=None):
    """DO_ORBIT (COMMAND_INT as MAVSDK sends it) around a far centre; returns (distance from the centre at
    the command, s to within ON_CIRCLE_M of the circle, peak horizontal speed before it, the track after it,
    the watch over the flight, the vehicle)."""
    v = copy.deepcopy(hovering)
    if before is not None:
        before(v)
    s = _services(v)
    origin, home = v.stack.estimator.origin, v.commander.home
    cn, ce, _ = geodetic_to_ned(origin, centre_deg[0], centre_deg[1], origin[2])
    p0 = v.plant.state.position
    d0 = math.hypot(p0[0] - cn, p0[1] - ce)
    amsl = origin[2] - home[2] + height
    out = _command(
        s,
        mavlink.MAV_CMD_DO_ORBIT,
        [RADIUS, SPEED, YAW_FRONT_TO_CENTRE, math.nan, round(centre_deg[0] * 1e7), round(centre_deg[1] * 1e7), amsl],
        frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    )
    assert out.result.ok, out.result.reason
    t0 = v.plant.time
    seen = {"reached": None, "peak": 0.0}
    track = Track((cn, ce), math.inf)

    def each(v):
        track(v)
        st = v.plant.state
        if seen["reached"] is None:
            seen["peak"] = max(seen["peak"], math.hypot(st.velocity[0], st.velocity[1]))
            if abs(math.hypot(st.position[0] - cn, st.position[1] - ce) - RADIUS) < ON_CIRCLE_M:
                seen["reached"] = v.plant.time - t0
                track.after = v.plant.time + 8.0  # out of the approach's last metres, up to speed

    v.run(seconds, each)
    return d0, seen["reached"], seen["peak"], track, v


def test_orbit_far_away_is_approached_at_cruise_speed_then_flown(hovering):
    """PX4 (FlightTaskOrbit) flies to the circle's closest point at MPC_XY_CRUISE (3 m/s here) and its
    altitude, then orbits: 44.6 m to the circle take 16.9 s at cruise (jerk-limited ramps at MPC_ACC_HOR,
    MPC_JERK_AUTO); never sooner than the distance at cruise (14.2 s to within 2 m). Measured: on the circle
    15.4 s after the command, 3.00 m/s at most on the way; then 10 m within 0.03 m at 2 m/s, 10 m up."""
    d0, reached, peak, track, v = fly_far_orbit(hovering)
    assert d0 == pytest.approx(54.6, abs=0.1)
    cruise = v.params["MPC_XY_CRUISE"]
    print(
        f"orbit {d0:.1f} m from the centre: on the circle {reached:.1f} s after the command, "
        f"peak {peak:.2f} m/s on the way (cruise allows {approach_time(d0 - RADIUS):.1f} s)"
    )
    assert reached is not None, "never reached the circle"
    assert (d0 - RADIUS - ON_CIRCLE_M) / cruise <= reached <= approach_time(d0 - RADIUS)
    assert peak <= cruise + SPEED_TOL
    assert len(track.radii) > 2000
    assert max(abs(r - RADIUS) for r in track.radii) < RADIUS_TOL
    assert max(abs(s - SPEED) for s in track.speeds) < SPEED_TOL
    assert home_height(v) == pytest.approx(EXAMPLE_HEIGHT, abs=0.1)
    assert_upright(v, track.watch, what="far orbit")


def home_height(v) -> float:
    return v.commander.home[2] - v.plant.state.position[2]


def _orbiting(v):
    p = v.plant.state.position
    assert v.commander.nav_commands.orbit(OrbitRequest(RADIUS, 4.0, None, (p[0] + RADIUS, p[1]), None)).ok
    v.run(20.0)  # at 4 m/s on a 10 m circle


@pytest.mark.parametrize(
    "centre, height, before",
    [
        ((47.3986, 8.5456), 4.0, None),  # 96 m north, lower: a long approach at cruise
        ((47.3972, 8.5448), 20.0, None),  # 87 m south-west, 17.5 m up
        (EXAMPLE_CENTRE, EXAMPLE_HEIGHT, _orbiting),  # commanded from an orbit at 4 m/s (2 m/s^2 of centripetal)
    ],
    ids=["96 m north lower", "87 m south-west higher", "from an orbit at speed"],
)
def test_orbit_commanded_from_afar_never_flips(hovering, centre, height, before):
    """No-flip: a far orbit commanded from a hover or from another orbit at speed is reached and flown
    within MPC_TILTMAX_AIR, the reference's acceleration jerk-limited, at cruise speed on the way."""
    d0, reached, peak, track, v = fly_far_orbit(hovering, centre, height, seconds=55.0, before=before)
    assert reached is not None and reached <= approach_time(d0 - RADIUS) + 3.0, (d0, reached)
    assert peak <= max(v.params["MPC_XY_CRUISE"], 4.0 if before else 0.0) + SPEED_TOL
    assert max(abs(r - RADIUS) for r in track.radii) < RADIUS_TOL
    assert_upright(v, track.watch, what=f"orbit from {d0:.0f} m")
