"""Manual control without an RC: MANUAL_CONTROL sticks (PX4's scaling) in Position mode, in-process
(SimulatedVehicle, ground truth). Numbers from the parameters: MPC_VEL_MANUAL (10 m/s at full
stick, capped by MPC_XY_VEL_MAX 5 m/s), MPC_Z_VEL_MAX_UP / _DN (2 / 1 m/s), MPC_HOLD_DZ (0.1)."""

from __future__ import annotations

import copy
import math

import pytest

from trisitl_foundation.rotations import euler_from_rot, quat_to_rot
from trisitl.headless import SimulatedVehicle

from autopilot.system.manual_input import ManualInput, deadzone
from autopilot.system.modes import LandedState, Mode

DT = 0.004


def hovering_in(hover_snapshot, mode: Mode, yaw: float | None = None) -> SimulatedVehicle:
    """Taken off to 2.5 m (the session's take-off, conftest.py), the nose turned to ``yaw`` (None: north),
    then ``mode`` with sticks centred."""
    v = copy.deepcopy(hover_snapshot)
    c = v.commander
    if yaw is not None:
        assert c.nav_commands.reposition(None, yaw, None).ok
    v.run(3.0)
    assert c.nav_commands.manual_control(0, 0, 500, 0).ok and c.set_mode(mode).ok
    return v


@pytest.fixture(scope="module")
def in_position_mode(hover_snapshot):
    """Hovering at 2.5 m in POSCTL, nose turned to 90 deg (east), sticks centred."""
    return hovering_in(hover_snapshot, Mode.POSCTL, math.pi / 2)


def sticks(x=0, y=0, z=500, r=0, every=5):
    """each_step: MANUAL_CONTROL at 50 Hz, as a ground station's joystick sends it."""

    def each(v):
        if int(round(v.plant.time / DT)) % every == 0:
            assert v.commander.nav_commands.manual_control(x, y, z, r).ok

    return each


def test_px4_scaling_and_deadzone():
    m = ManualInput()
    assert m.accept(1.0, 1000, -500, 500, 250).ok
    assert (m.pitch, m.roll, m.throttle, m.yaw) == (1.0, -0.5, 0.0, 0.25)
    assert m.accept(1.0, 0, 0, 1000, 0).ok and m.throttle == 1.0
    assert m.accept(1.0, 0, 0, 0, 0).ok and m.throttle == -1.0
    assert not m.accept(1.0, 1001, 0, 500, 0).ok and not m.accept(1.0, 0, 0, -1, 0).ok
    assert not m.accept(1.0, math.nan, 0, 500, 0).ok
    assert deadzone(0.05, 0.1) == 0.0 and deadzone(0.55, 0.1) == pytest.approx(0.5) and deadzone(-1.0, 0.1) == -1.0
    assert m.sticks(1.2, 0.5, 0.1) == (0.0, 0.0, -1.0, 0.0)
    assert m.sticks(2.0, 0.5, 0.1) == (0.0, 0.0, 0.0, 0.0)  # stale: centred


def test_pitch_stick_flies_forward_along_the_heading_and_centred_sticks_hold(in_position_mode):
    """Nose east, pitch stick at 0.45 (past the 0.1 deadzone: 0.389 of the travel x 10 m/s = 3.89 m/s):
    the vehicle flies east at 3.89 m/s; centred, it brakes and holds where it stopped."""
    v = copy.deepcopy(in_position_mode)
    v.run(5.0, sticks(x=450))
    want = (0.45 - 0.1) / 0.9 * 10.0
    vn, ve, vd = v.plant.state.velocity
    assert ve == pytest.approx(want, abs=0.05) and abs(vn) < 0.05 and abs(vd) < 0.05
    v.run(5.0, sticks())
    stop = v.plant.state.position
    v.run(3.0, sticks())
    assert math.dist(v.plant.state.position, stop) < 0.05 and math.hypot(*v.plant.state.velocity) < 0.02
    assert v.commander.mode is Mode.POSCTL


def test_full_roll_stick_is_capped_by_the_speed_limit_and_throttle_climbs(in_position_mode):
    """Full roll right (10 m/s asked, MPC_XY_VEL_MAX 5 m/s flown) with nose east: south at 5 m/s;
    throttle full up: climbs at MPC_Z_VEL_MAX_UP (2 m/s), full down: descends at _DN (1 m/s)."""
    v = copy.deepcopy(in_position_mode)
    v.run(6.0, sticks(y=1000))
    vn, ve, _ = v.plant.state.velocity
    assert vn == pytest.approx(-5.0, abs=0.05) and abs(ve) < 0.05
    v.run(3.0, sticks(z=1000))
    assert v.plant.state.velocity[2] == pytest.approx(-2.0, abs=0.05)
    v.run(3.0, sticks(z=0))
    assert v.plant.state.velocity[2] == pytest.approx(1.0, abs=0.05)


def test_yaw_stick_turns_and_lost_sticks_hold(in_position_mode):
    """Yaw stick full right: turns at MPC_YAWRAUTO_MAX (45 deg/s; MPC_MAN_Y_MAX 150 asks more); sticks
    that stop coming count as centred after COM_RC_LOSS_T and the manual-control-loss failsafe takes
    NAV_RCL_ACT (here 1, Hold): it holds."""
    v = copy.deepcopy(in_position_mode)
    v.params.set("NAV_RCL_ACT", 1)
    v.run(1.0, sticks(r=1000))
    y0 = euler_from_rot(quat_to_rot(v.plant.state.quaternion))[2]
    v.run(1.0, sticks(r=1000))
    y1 = euler_from_rot(quat_to_rot(v.plant.state.quaternion))[2]
    assert math.degrees((y1 - y0 + math.pi) % (2 * math.pi) - math.pi) == pytest.approx(45.0, abs=1.0)
    v.run(2.0, sticks(x=1000))
    v.run(6.0)  # no more input
    assert math.hypot(*v.plant.state.velocity) < 0.05 and v.commander.mode is Mode.HOLD
    assert v.commander.failsafe == "manual control lost" and "Manual control lost" in v.texts()


def test_throttle_up_on_the_ground_takes_off_in_position_mode(airframe):
    v = SimulatedVehicle(airframe)
    v.run(0.2)
    c = v.commander
    assert c.nav_commands.manual_control(0, 0, 500, 0).ok and c.set_mode(Mode.POSCTL).ok and c.arm().ok
    v.run(1.0, sticks())
    assert c.landed is LandedState.ON_GROUND
    v.run(3.0, sticks(z=900))
    assert c.landed is LandedState.IN_AIR and -v.plant.state.position[2] > 2.0


# ============================================================ Altitude (ALTCTL)
@pytest.fixture(scope="module")
def in_altitude_mode(hover_snapshot):
    """Hovering at 2.5 m in ALTCTL (nose north), sticks centred."""
    return hovering_in(hover_snapshot, Mode.ALTCTL)


def test_altitude_mode_sticks_tilt_and_centred_throttle_holds_the_height(in_altitude_mode):
    """Centred: the height is held (level; the tail's push drifts it sideways, Altitude mode does not
    hold the position). Pitch stick 0.5 (0.444 of the travel x MPC_MAN_TILT_MAX 35 deg = 15.6 deg nose
    down): forward at g tan(15.6 deg) = 2.73 m/s^2, height held. Measured: 0.7 mm in 3 s; pitch
    -15.4 deg, 2.732 m/s^2, 6 mm of height."""
    v = copy.deepcopy(in_altitude_mode)
    z0 = v.plant.state.position[2]
    v.run(3.0, sticks())
    assert abs(v.plant.state.position[2] - z0) < 0.01 and abs(v.plant.state.velocity[2]) < 0.01
    v.run(2.0, sticks(x=500))
    tilt = 0.4 / 0.9 * math.radians(35.0)
    assert euler_from_rot(quat_to_rot(v.plant.state.quaternion))[1] == pytest.approx(-tilt, abs=math.radians(0.5))
    v0 = v.plant.state.velocity
    v.run(1.0, sticks(x=500))
    assert v.plant.state.velocity[0] - v0[0] == pytest.approx(9.81 * math.tan(tilt), abs=0.03)
    assert abs(v.plant.state.position[2] - z0) < 0.02


def test_altitude_mode_throttle_climbs_descends_and_lands(in_altitude_mode):
    """Throttle full up: 2 m/s up (MPC_Z_VEL_MAX_UP); full down: 1 m/s down, to the ground, where the
    land detector sees the contact and the vehicle disarms (COM_DISARM_LAND)."""
    v = copy.deepcopy(in_altitude_mode)
    v.run(2.0, sticks(z=1000))
    assert v.plant.state.velocity[2] == pytest.approx(-2.0, abs=0.05)
    v.run(4.0, sticks(z=0))
    assert v.plant.state.velocity[2] == pytest.approx(1.0, abs=0.05)
    v.run(9.0, sticks(z=0))
    assert not v.commander.armed and v.texts()[-2:] == ["Landing detected", "Disarmed (landed)"]


def test_manual_control_message_goes_to_its_target_only(airframe):
    """MANUAL_CONTROL's ``target`` is the vehicle's system id (MAVSDK sets it); another's is ignored,
    a bad one is refused with a notice."""
    from trisitl_foundation.mavlink_io import mavlink

    from autopilot.mavlink.manual_control import ManualControlInput

    from test_offboard_attitude import FakeLinks

    v = SimulatedVehicle(airframe)
    links = FakeLinks()
    ManualControlInput(v.stack, links).register()
    handler = links.routes["MANUAL_CONTROL"]
    manual = v.commander.navigator.manual
    handler(mavlink.MAVLink_manual_control_message(2, 1000, 0, 500, 0, 0), None)
    assert manual.pitch == 0.0
    handler(mavlink.MAVLink_manual_control_message(1, 1000, -1000, 750, 0, 0), None)
    assert (manual.pitch, manual.roll, manual.throttle) == (1.0, -1.0, 0.5)
    handler(mavlink.MAVLink_manual_control_message(0, 0, 0, -5, 0, 0), None)
    assert links.said == ["Manual control ignored: out of range"] and manual.pitch == 1.0
