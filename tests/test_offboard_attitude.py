"""Offboard beyond position: attitude and body-rate setpoints (SET_ATTITUDE_TARGET), body-frame
velocities, acceleration-only setpoints and feedforward tracking, in-process (SimulatedVehicle on
the plant's truth, no sockets); and SET_ATTITUDE_TARGET's type_mask as PX4 reads it.

Numbers asserted come from the physics: the thrust T tilted by phi gives the horizontal
acceleration T sin(phi) / m, which is g tan(phi) when T = m g / cos(phi) holds the height. The
tricopter's tail rotor, tilted to balance the rotors' drag torque (0.056 rad at hover), also pushes
sideways along body y (0.27 m/s^2 at hover thrust: in Hold the position loop trims it away by rolling
1.6 deg); a setpoint of +phi and one of -phi see it alike, so their half difference is the tilt's alone.
"""

from __future__ import annotations

import copy
import math

import pytest

from trisitl_foundation.mavlink_io import mavlink
from trisitl_foundation.rotations import euler_from_rot, quat_to_rot, rot_from_euler, rot_to_quat
from trisitl.headless import SimulatedVehicle

from autopilot.control.controller import AttitudeReference
from autopilot.mavlink.offboard_input import OffboardInput
from autopilot.system.modes import LandedState, Mode
from autopilot.navigator.offboard import SetpointFrame
from autopilot.navigator.offboard_attitude import AttitudeSetpoint

DT = 0.004  # s, plant step and control period
G = 9.81


@pytest.fixture(scope="module")
def hovering(hover_snapshot):
    """Holding at 2.5 m, settled (nose north): take_off(..., climb=8.0), the session's 6 s of climb and hold
    (conftest.py) and 2 s more."""
    v = copy.deepcopy(hover_snapshot)
    v.run(2.0)
    assert v.commander.mode is Mode.HOLD and v.commander.landed is LandedState.IN_AIR
    return v


def euler(v: SimulatedVehicle):
    return euler_from_rot(quat_to_rot(v.plant.state.quaternion))


def tilt_deg(v: SimulatedVehicle) -> float:
    w, x, y, z = v.plant.state.quaternion
    return math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y)))))


def attitude_stream(q=None, rates=None, yaw_rate=None, thrust=None, every=5, watch=None):
    """each_step: one SET_ATTITUDE_TARGET's worth at 250 / every Hz (50 Hz)."""

    def each(v):
        if int(round(v.plant.time / DT)) % every == 0:
            r = v.commander.nav_commands.offboard_attitude(q, rates, yaw_rate, thrust)
            assert r.ok, r.reason
        if watch is not None:
            watch(v)

    return each


def in_offboard(v: SimulatedVehicle, each) -> None:
    """Stream 0.2 s, then OFFBOARD (as MAVSDK's offboard.start() needs the stream first)."""
    v.run(0.2, each)
    assert v.commander.set_mode(Mode.OFFBOARD).ok


def q_of(roll_deg: float, pitch_deg: float = 0.0, yaw: float = 0.0):
    return rot_to_quat(rot_from_euler(math.radians(roll_deg), math.radians(pitch_deg), yaw))


# ============================================================ attitude setpoints
def test_roll_setpoint_tilts_to_it_and_accelerates_sideways_at_g_tan(hovering):
    """10 deg of roll with the thrust that holds the height (hover / cos 10 deg): the vehicle rolls
    to 10 deg and accelerates east at g tan(10 deg) = 1.730 m/s^2, its height held.
    Measured: roll 10.00 / -10.00 deg, half difference 1.730 m/s^2, mean vertical 0.00 m/s^2."""
    hover = hovering.commander.navigator.hover_thrust
    phi = math.radians(10.0)
    acc = {}
    for sign in (1, -1):
        v = copy.deepcopy(hovering)
        each = attitude_stream(q_of(10.0 * sign), thrust=hover / math.cos(phi))
        in_offboard(v, each)
        v.run(2.0, each)  # the attitude loop (k_R 12.8, k_Omega 7.2: critically damped at 3.6 rad/s) settles
        assert math.degrees(euler(v)[0]) == pytest.approx(10.0 * sign, abs=0.1)
        assert isinstance(v.commander.reference, AttitudeReference)
        v0 = v.plant.state.velocity
        v.run(1.0, each)
        acc[sign] = tuple(b - a for a, b in zip(v0, v.plant.state.velocity))  # over 1 s
        assert math.degrees(euler(v)[0]) == pytest.approx(10.0 * sign, abs=0.1)
        assert v.commander.mode is Mode.OFFBOARD
    lateral = 0.5 * (acc[1][1] - acc[-1][1])
    assert lateral == pytest.approx(G * math.tan(phi), abs=0.02)
    assert 0.5 * (acc[1][2] + acc[-1][2]) == pytest.approx(0.0, abs=0.02)
    assert abs(acc[1][0]) < 0.01 and abs(acc[-1][0]) < 0.01


def test_thrust_above_hover_climbs(hovering):
    """Level, 1.2 x the hover thrust: climbs at 0.2 g (1.96 m/s^2). Measured 1.958 m/s^2."""
    v = copy.deepcopy(hovering)
    hover = v.commander.navigator.hover_thrust
    each = attitude_stream(q_of(0.0), thrust=1.2 * hover)
    in_offboard(v, each)
    v.run(1.0, each)
    vz0 = v.plant.state.velocity[2]
    v.run(1.0, each)
    assert v.plant.state.velocity[2] - vz0 == pytest.approx(-0.2 * G, abs=0.03)
    assert tilt_deg(v) < 0.1


def test_body_yaw_rate_setpoint_turns_at_that_rate(hovering):
    """Body rates (0, 0, 30 deg/s) at hover thrust: the heading turns at 30 deg/s, level.
    Measured: 30.03 deg/s over 2 s, body rate 30.00 deg/s."""
    v = copy.deepcopy(hovering)
    hover = v.commander.navigator.hover_thrust
    each = attitude_stream(rates=(0.0, 0.0, math.radians(30.0)), thrust=hover)
    tilt = tilt_deg(v)  # Hold's trim (1.6 deg of roll against the tail's push), kept: rates integrate from it
    in_offboard(v, each)
    v.run(2.0, each)
    y0 = euler(v)[2]
    v.run(2.0, each)
    turned = (euler(v)[2] - y0 + math.pi) % (2 * math.pi) - math.pi
    assert math.degrees(turned) / 2.0 == pytest.approx(30.0, abs=0.3)
    assert math.degrees(v.plant.state.angular_velocity[2]) == pytest.approx(30.0, abs=0.3)
    assert tilt_deg(v) == pytest.approx(tilt, abs=0.2)


def test_attitude_with_yaw_rate_feedforward_and_ignored_thrust(hovering):
    """An attitude with a yaw rate flies the attitude (PX4: the attitude wins; the yaw rate is a
    feedforward); a thrust ignored keeps the last one given (PX4 would fly zero thrust)."""
    v = copy.deepcopy(hovering)
    c = v.commander
    hover = c.navigator.hover_thrust
    in_offboard(v, attitude_stream(q_of(5.0), thrust=0.9 * hover))
    each = attitude_stream(q_of(5.0), yaw_rate=0.1)  # thrust ignored from here
    v.run(2.0, each)
    ref = c.reference
    assert ref.thrust == pytest.approx(0.9 * hover) and ref.omega_d[2] == pytest.approx(0.1 * math.cos(math.radians(5)))
    assert math.degrees(euler(v)[0]) == pytest.approx(5.0, abs=0.2)


def test_tilt_beyond_the_limit_is_clamped(hovering):
    """80 deg of roll asked for, with the thrust that holds the height at 45 deg: flown at
    MPC_TILTMAX_AIR (45 deg). Measured peak 44.5 deg."""
    v = copy.deepcopy(hovering)
    peak = [0.0]
    each = attitude_stream(
        q_of(80.0),
        thrust=v.commander.navigator.hover_thrust / math.cos(math.radians(45.0)),
        watch=lambda s: peak.__setitem__(0, max(peak[0], tilt_deg(s))),
    )
    in_offboard(v, each)
    v.run(2.0, each)
    assert v.stack.control.limited
    assert 43.0 < peak[0] <= 45.5
    assert tilt_deg(v) == pytest.approx(45.0, abs=0.6)


def test_chi_is_frozen_and_losing_the_stream_holds_without_a_jump(hovering):
    """The integrator is kept (not reset, not wound) while attitude setpoints fly; when they stop,
    COM_OF_LOSS_T later the offboard-loss failsafe (COM_OBL_ACT 1: Hold) brakes from the speed the
    attitude gave (3 m/s sideways) and holds, upright."""
    v = copy.deepcopy(hovering)
    c = v.commander
    each = attitude_stream(q_of(10.0), thrust=c.navigator.hover_thrust / math.cos(math.radians(10.0)))
    in_offboard(v, each)
    chi = v.stack.controller.position.chi
    v.run(2.0, each)
    assert v.stack.controller.position.chi == chi
    assert v.plant.state.velocity[1] > 2.0
    peak = [0.0]
    v.run(1.0 + 4.0, lambda s: peak.__setitem__(0, max(peak[0], tilt_deg(s))))
    assert c.mode is Mode.HOLD and c.failsafe == "offboard setpoints lost"
    assert "Failsafe: offboard lost, switching to AUTO_LOITER" in v.texts()
    assert peak[0] < 25.0 and math.hypot(*v.plant.state.velocity[:2]) < 0.2


# ===================================================== velocity / acceleration setpoints
def position_stream(frame, p=None, vel=None, acc=None, yaw=None, yaw_rate=None, every=5, at=None):
    """each_step streaming a SET_POSITION_TARGET; ``at(t)`` (plant time) gives (p, v, a) instead."""

    def each(v):
        if int(round(v.plant.time / DT)) % every == 0:
            sp = (p, vel, acc) if at is None else at(v.plant.time)
            r = v.commander.nav_commands.offboard_setpoint(frame, *sp, yaw, yaw_rate)
            assert r.ok, r.reason

    return each


def test_body_frame_velocity_after_a_yaw_goes_along_the_heading(hovering):
    """Nose turned to 120 deg (DO_REPOSITION's yaw), then BODY_NED velocity (2, 0, 0) forward and
    (0, 1, 0) right: the vehicle flies along and across its heading (PX4 turns BODY_NED velocities
    by the heading)."""
    v = copy.deepcopy(hovering)
    c = v.commander
    yaw = math.radians(120.0)
    assert c.nav_commands.reposition(None, yaw, None).ok
    v.run(4.0)
    assert euler(v)[2] == pytest.approx(yaw, abs=0.01)
    for body, expect in (
        ((2.0, 0.0, 0.0), (2 * math.cos(yaw), 2 * math.sin(yaw))),
        ((0.0, 1.0, 0.0), (-math.sin(yaw), math.cos(yaw))),
    ):
        each = position_stream(SetpointFrame.BODY_NED, vel=body, yaw=yaw)
        if c.mode is not Mode.OFFBOARD:
            in_offboard(v, each)
        v.run(4.0, each)
        vn, ve, vd = v.plant.state.velocity
        assert (vn, ve) == pytest.approx(expect, abs=0.05) and abs(vd) < 0.05


def test_acceleration_only_setpoint_produces_the_acceleration(hovering):
    """LOCAL_NED acceleration (1, -0.5, 0) alone: the vehicle accelerates at it (after MPC_JERK_MAX's
    ramp, 0.14 s). Measured over 1 s: (1.000, -0.500, 0.000) m/s^2."""
    v = copy.deepcopy(hovering)
    each = position_stream(SetpointFrame.LOCAL_NED, acc=(1.0, -0.5, 0.0), yaw=0.0)
    in_offboard(v, each)
    v.run(0.5, each)
    v0 = v.plant.state.velocity
    v.run(1.0, each)
    acc = tuple(b - a for a, b in zip(v0, v.plant.state.velocity))
    assert acc == pytest.approx((1.0, -0.5, 0.0), abs=0.03)


def test_position_with_velocity_and_acceleration_feedforward_tracks(hovering):
    """A circle of 3 m at 0.5 rad/s (1.5 m/s, 0.75 m/s^2) streamed with its velocity and acceleration
    follows it within 0.1 m; the same positions alone lag (PX4's cascade: k_p 1/s on the error).
    Measured: 0.060 m with feedforward, 1.44 m without."""
    r, w = 3.0, 0.5
    here = hovering.plant.state.position

    def circle(t):
        t = max(0.0, t - t0)
        c, s = math.cos(w * t), math.sin(w * t)
        return (
            (here[0] + r * c - r, here[1] + r * s, here[2]),
            (-r * w * s, r * w * c, 0.0),
            (-r * w * w * c, -r * w * w * s, 0.0),
        )

    err = {}
    for ff in (True, False):
        v = copy.deepcopy(hovering)
        t0 = v.plant.time + 0.2
        at = circle if ff else (lambda t: (circle(t)[0], None, None))
        each = position_stream(SetpointFrame.LOCAL_NED, yaw=0.0, at=at)
        in_offboard(v, each)
        worst = [0.0]

        def watch(s, each=each, t0=t0, worst=worst):
            each(s)
            if s.plant.time > t0 + 3.0:
                worst[0] = max(worst[0], math.dist(s.plant.state.position, circle(s.plant.time)[0]))

        v.run(6.0, watch)
        err[ff] = worst[0]
    assert err[True] < 0.1
    assert err[False] > 10 * err[True]


# ========================================================= SET_ATTITUDE_TARGET on the wire
class FakeLinks:
    """The ground-station links as an input handler sees them: its routes, what it says back."""

    system_id = 1

    def __init__(self):
        self.routes, self.said = {}, []

    def route(self, name, handler):
        self.routes[name] = handler

    def say_to(self, peer, severity, text):
        self.said.append(text)


def decoded(airframe, type_mask, q=(1.0, 0.0, 0.0, 0.0), rates=(0.1, 0.2, 0.3), thrust=0.6):
    v = SimulatedVehicle(airframe)
    links = FakeLinks()
    OffboardInput(v.stack, links).register()
    msg = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, type_mask, list(q), *rates, thrust)
    links.routes["SET_ATTITUDE_TARGET"](msg, None)
    return v.commander.offboard.setpoint, links.said


def test_set_attitude_target_type_mask_as_px4_reads_it(airframe):
    # MAVSDK set_attitude: body rates ignored (7): the attitude and thrust
    sp, said = decoded(airframe, 7, q=rot_to_quat(rot_from_euler(0.2, 0.0, 0.0)))
    assert isinstance(sp, AttitudeSetpoint) and not said
    assert euler_from_rot(sp.attitude)[0] == pytest.approx(0.2) and sp.body_rates is None
    assert sp.yaw_rate is None and sp.thrust == pytest.approx(0.6)
    # MAVSDK set_attitude_rate: attitude ignored (128): the rates and thrust
    sp, _ = decoded(airframe, 128)
    assert sp.attitude is None and sp.body_rates == pytest.approx((0.1, 0.2, 0.3)) and sp.thrust == pytest.approx(0.6)
    # yaw rate ignored: zero; thrust ignored: None (the last one given)
    sp, _ = decoded(airframe, 128 | 4 | 64)
    assert sp.body_rates == pytest.approx((0.1, 0.2, 0.0)) and sp.thrust is None
    # both given: the attitude is flown, the yaw rate its feedforward
    sp, _ = decoded(airframe, 0)
    assert sp.attitude is not None and sp.body_rates is None and sp.yaw_rate == pytest.approx(0.3)
    # neither (attitude and the roll rate ignored): refused, nothing stored
    for mask in (128 | 1, 128 | 2, 128 | 7 | 64):
        sp, said = decoded(airframe, mask)
        assert sp is None and said == ["Attitude setpoint ignored: no attitude nor body rates"]
    sp, said = decoded(airframe, 7, thrust=1.5)
    assert sp is None and said == ["Attitude setpoint ignored: thrust not in 0..1"]
    sp, said = decoded(airframe, 7, q=(0.0, 0.0, 0.0, 0.0))
    assert sp is None and said == ["Attitude setpoint ignored: quaternion not unit"]
    sp, said = decoded(airframe, 128, rates=(10.0, 0.0, 0.0))
    assert sp is None and said == ["Attitude setpoint ignored: rate out of range"]


def test_attitude_target_telemetry_is_the_setpoint_flown(hovering):
    """ATTITUDE_TARGET (streamed, 2 Hz to a GCS, 10 Hz to an API link) carries the attitude, rates
    and thrust the controller flew: the clamped attitude (45 deg for 60 deg asked) and the thrust."""
    from autopilot.mavlink.telemetry import DEFAULT_RATES, Telemetry

    assert DEFAULT_RATES["api"]["ATTITUDE_TARGET"] == 10
    v = copy.deepcopy(hovering)
    thrust = 0.6
    each = attitude_stream(q_of(60.0), yaw_rate=0.2, thrust=thrust)
    in_offboard(v, each)
    v.run(0.5, each)
    m = Telemetry(v.stack, 1).state.attitude_target()
    assert m.get_type() == "ATTITUDE_TARGET"
    assert math.degrees(euler_from_rot(quat_to_rot(tuple(m.q)))[0]) == pytest.approx(45.0, abs=1e-3)
    assert m.thrust == pytest.approx(thrust, abs=1e-6)
    assert m.body_yaw_rate == pytest.approx(0.2 * math.cos(math.radians(45.0)), abs=1e-6)


def test_attitude_setpoint_lifts_off_above_hover_and_lands_below_half_of_it(airframe):
    """Armed on the ground, level at thrust 0.6 (> 0.456, the hover thrust): lifts off and climbs;
    then 0.2 (< half the hover thrust): comes down, ground contact, auto-disarm (COM_DISARM_LAND)."""
    v = SimulatedVehicle(airframe)
    v.run(0.2)
    c = v.commander
    assert c.arm().ok
    each = attitude_stream(q_of(0.0), thrust=0.6)
    in_offboard(v, each)
    v.run(2.0, each)
    assert c.landed is LandedState.IN_AIR and -v.plant.state.position[2] > 3.0
    v.run(6.0, attitude_stream(q_of(0.0), thrust=0.2))
    assert not c.armed and v.texts()[-2:] == ["Landing detected", "Disarmed (landed)"]


def test_body_ned_velocity_turns_by_the_heading_and_acceleration_by_the_attitude(hovering):
    """PX4's MAV_FRAME_BODY_NED: a velocity is turned by the heading only (level: its down stays
    down), an acceleration by the whole attitude (R times it); here Hold's 1.6 deg of roll trim."""
    from trisitl_foundation.rotations import mat_vec

    c = copy.deepcopy(hovering).commander
    R = c.estimate.R
    assert c.nav_commands.offboard_setpoint(
        SetpointFrame.BODY_NED, None, (0.0, 1.0, 0.0), (0.0, 1.0, 0.0), None, None
    ).ok
    sp = c.offboard.setpoint
    yaw = euler_from_rot(R)[2]
    assert sp.velocity == pytest.approx((-math.sin(yaw), math.cos(yaw), 0.0), abs=1e-12)
    assert sp.acceleration == pytest.approx(mat_vec(R, (0.0, 1.0, 0.0)), abs=1e-12)
    assert abs(sp.acceleration[2]) > 0.02  # the roll trim tips it
