"""Injected failures flown in-process (no sockets): the whole flight stack on the plant's exact
model, the failure injected as MAV_CMD_INJECT_FAILURE would (autopilot/system/failure_injection.py),
and what the vehicle does about it (docs/safety.md, "Failure injection")."""

import copy
import math

import pytest

from trisitl_foundation.mavlink_io import mavlink
from trisitl_foundation.rotations import euler_from_rot, quat_to_rot

from autopilot.system.command_result import Result
from autopilot.commander.commander import FLIGHT_TERMINATION
from autopilot.system.failure_injection import (
    TYPE_GARBAGE,
    TYPE_OFF,
    TYPE_STUCK,
    TYPE_WRONG,
    UNIT_BARO,
    UNIT_BATTERY,
    UNIT_GPS,
    UNIT_GYRO,
    UNIT_MAG,
    UNIT_MOTOR,
    UNIT_SERVO,
)
from autopilot.mavlink.commands import CommandContext, NodeServices, run_command
from autopilot.mavlink.telemetry import DEFAULT_RATES, Streams, Telemetry
from autopilot.system.modes import Mode
from trisitl.headless import SimulatedVehicle
from flight_helpers import take_off

TERMINATED = "Motor {n} failure: flight terminated"


@pytest.fixture(scope="module")
def _hover(airframe):
    return take_off(SimulatedVehicle(airframe, param_overrides={"SYS_FAILURE_EN": 1}))


@pytest.fixture
def hover(_hover):
    """A vehicle holding at MIS_TAKEOFF_ALT on ground truth, a fresh copy for each test (one take-off
    for the module: a ground-truth flight continues the same from a copy)."""
    return copy.deepcopy(_hover)


@pytest.fixture
def ekf_flying(ekf_hover_snapshot):
    """On the EKF, the default sensor noise (a couple of seconds on the ground for it to settle): the
    session's take-off (conftest.py), a copy for each test."""
    return copy.deepcopy(ekf_hover_snapshot)


def inject(v, unit, ftype, instance=0):
    r = v.stack.failures.command(v.params.get_int("SYS_FAILURE_EN") == 1, unit, ftype, instance)
    assert r.result == "accepted", r.text


def disarmed_at(v, seconds):
    """Run; the plant time (after now) of the sample that disarmed the vehicle, or None."""
    t0, n = v.time, len(v.events)
    v.run(seconds)
    return next((t - t0 for t, ev in v.events[n:] if getattr(ev, "text", "").startswith("Disarmed")), None)


SAMPLE = 0.004  # s, the plant's step and the controller's period (TRI_CTRL_RATE 250 Hz)
DETECTED = 0.1 + SAMPLE  # FD_ACT_MOT_TOUT, then the commander acts at the next control step


def yaw(v):
    return euler_from_rot(quat_to_rot(v.plant.state.quaternion))[2]


def test_a_dead_motor_terminates_the_flight_and_the_vehicle_falls(airframe, hover):
    """PX4's actuator failure detection: the ESC reports the motor off its command for
    FD_ACT_MOT_TOUT (100 ms); a tri-rotor cannot fly on two rotors, so the motors stop."""
    v, motor = hover, 2
    height = -v.plant.state.position[2]
    t_inject = v.time
    inject(v, UNIT_MOTOR, TYPE_OFF, motor)
    assert disarmed_at(v, 0.3) == pytest.approx(DETECTED, abs=1e-6)
    assert v.commander.failsafe == "motor failure"
    assert TERMINATED.format(n=motor) in v.texts()
    # the dead rotor in the exact model: spun down (30 ms lag) 0.1 s before the others were stopped
    speeds = v.plant.actuators.rotor_speeds
    assert speeds[motor - 1] < 0.2 * min(s for k, s in enumerate(speeds) if k != motor - 1)
    ground = []
    v.run(1.5, lambda s: ground.append(s.time - t_inject) if not ground and s.plant.on_ground else None)
    fall = DETECTED + math.sqrt(2 * height / airframe.g)  # 0.71 s from 2.5 m after the termination
    assert ground and fall - 0.1 < ground[0] < fall + 0.02, (ground, fall)  # a little sooner: it sank first
    assert not v.commander.armed


def test_without_motor_detection_the_dead_rotor_tumbles_it_into_the_attitude_detector(hover):
    v = hover
    v.params.set("FD_ACT_EN", 0)
    inject(v, UNIT_MOTOR, TYPE_OFF, 2)
    t = disarmed_at(v, 2.0)
    assert t is not None and t > 0.5  # the attitude detector needs 0.5 s of tilt or tumble
    assert v.commander.failsafe == "attitude failure"


def test_a_stuck_motor_holds_a_hover_but_not_a_manoeuvre(hover):
    """Jammed at its hover speed the rotor still balances a hover; the first manoeuvre needs it
    to change, cannot, and the detector sees its command 20 % of full speed away."""
    v = hover
    inject(v, UNIT_MOTOR, TYPE_STUCK, 1)
    assert disarmed_at(v, 1.0) is None
    p = v.plant.state.position
    assert v.commander.nav_commands.reposition((p[0] + 3.0, p[1], p[2] - 2.0), None, None).ok
    assert disarmed_at(v, 3.0) is not None
    assert v.commander.failsafe == "motor failure" and TERMINATED.format(n=1) in v.texts()


def services(v):
    streams = {name: Streams(rates) for name, rates in DEFAULT_RATES.items()}
    return NodeServices(v.stack, v.params, Telemetry(v.stack, 1), streams, lambda: None)


def command(v, cmd, *p):
    return run_command(cmd, CommandContext(None, tuple(p) + (0.0,) * (7 - len(p)), None, "gcs", services(v))).result


def test_flight_termination_command_stops_the_motors_in_the_air(hover):
    """MAV_CMD_DO_FLIGHTTERMINATION: param1 > 0.5 terminates (PX4), anything lower is acknowledged
    and changes nothing."""
    v = hover
    assert command(v, mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 0.4).result is Result.ACCEPTED
    assert command(v, mavlink.MAV_CMD_DO_FLIGHTTERMINATION, math.nan).result is Result.DENIED
    assert v.commander.armed
    assert command(v, mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 1.0).result is Result.ACCEPTED
    assert not v.commander.armed and v.commander.failsafe == "flight termination"
    assert FLIGHT_TERMINATION in v.commander.events.drain()[0].text
    v.run(1.2)
    assert v.plant.on_ground and max(v.plant.actuators.rotor_speeds) < 1.0  # rpm: spun down
    # irreversible until the autopilot restarts (MAVLink: "until it has been power-cycled"), forced or not
    for force in (False, True):
        r = v.commander.arm(force=force)
        assert not r.ok and r.reason == "Arming denied: flight terminated, restart the autopilot"
    assert v.commander.preflight_problems()[0] == "flight terminated, restart the autopilot"
    assert command(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 21196.0).result is Result.DENIED


def test_motor_failure_over_the_command_function_acks_and_flies_into_the_detector(hover):
    v = hover
    assert command(v, mavlink.MAV_CMD_INJECT_FAILURE, UNIT_MOTOR, TYPE_OFF, 4).result is Result.DENIED
    assert command(v, mavlink.MAV_CMD_INJECT_FAILURE, UNIT_MOTOR, TYPE_GARBAGE, 1).result is Result.UNSUPPORTED
    assert command(v, mavlink.MAV_CMD_INJECT_FAILURE, UNIT_MOTOR, TYPE_OFF, 1).result is Result.ACCEPTED
    assert disarmed_at(v, 0.3) == pytest.approx(DETECTED, abs=1e-6)


def test_a_stuck_tail_servo_loses_yaw_authority(hover):
    """A yaw setpoint 90 deg away: flown in 2 s with the servo working; with the servo jammed at
    its hover angle the heading does not follow (the rotors' drag torques cannot yaw a
    tri-rotor without rolling it), while the position still holds."""
    ok, stuck = hover, copy.deepcopy(hover)
    inject(stuck, UNIT_SERVO, TYPE_STUCK, 1)
    for v in (ok, stuck):
        v.run(0.1)  # the servo jams in the hover, at the angle it holds there
        assert v.commander.nav_commands.reposition(None, math.pi / 2, None).ok
        v.run(2.5)
    assert math.degrees(yaw(ok)) == pytest.approx(90.0, abs=1.0)
    assert abs(math.degrees(yaw(stuck))) < 2.0  # the yaw error stays at 90 deg
    assert stuck.plant.actuators.alpha == pytest.approx(0.056, abs=0.002)  # jammed at its hover angle
    assert abs(stuck.stack.output.servo_angle) > 0.15  # the controller asks for far more
    assert math.dist(stuck.plant.state.position, ok.plant.state.position) < 0.5
    assert stuck.commander.armed


def test_tail_servo_off_centres_it_and_the_vehicle_spins_up(hover):
    """Servo off: centred (0 rad), the tail rotor's drag torque is no longer balanced and nothing
    can balance it: the vehicle yaws faster and faster until the attitude detector stops it."""
    v = hover
    inject(v, UNIT_SERVO, TYPE_OFF, 0)
    v.run(0.5)
    assert v.plant.actuators.alpha == 0.0
    assert abs(v.plant.state.angular_velocity[2]) > 1.0  # rad/s, and growing
    assert disarmed_at(v, 4.0) is not None and v.commander.failsafe == "attitude failure"


# ----------------------------------------------------------------- sensors, on the EKF
def test_gyro_garbage_loses_the_attitude_and_the_detector_stops_the_motors(ekf_flying):
    v = ekf_flying
    inject(v, UNIT_GYRO, TYPE_GARBAGE)
    assert disarmed_at(v, 4.0) is not None
    assert v.commander.failsafe == "attitude failure"


def test_wrong_sensors_are_gated_out_by_the_ekf_and_the_hover_holds(ekf_flying):
    """mag 0.2 gauss off, baro 10 m off, GPS 20 m off, all at once: every fusion of each fails the
    EKF's innovation gate (25 Hz mag and baro, 10 Hz GPS position), and the vehicle holds on the
    IMU and the GPS velocity."""
    v = ekf_flying
    where = v.plant.state.position
    for unit in (UNIT_MAG, UNIT_BARO, UNIT_GPS):
        inject(v, unit, TYPE_WRONG)
    v.run(2.0)
    r = v.estimator.rejected
    assert (r["mag"], r["baro"], r["gps_pos"]) == (50, 50, 20)
    assert v.commander.armed and v.commander.mode is Mode.HOLD
    assert math.dist(v.plant.state.position, where) < 0.3


def test_a_battery_that_stops_reporting_reads_disconnected_and_may_not_arm(hover):
    """Battery off (PX4's: the report suppressed): REPORT_TIMEOUT later a critical warning, the
    vehicle keeps flying what it flies; landed, arming is refused; ok brings the reports back."""
    inject(hover, UNIT_BATTERY, TYPE_OFF)
    said = len(hover.texts())
    hover.run(2.5)
    assert hover.texts()[said:] == ["Battery disconnected: no report for 2 s"]
    assert hover.commander.mode is Mode.HOLD and hover.commander.armed
    assert any("battery disconnected" in p for p in hover.commander.preflight_problems())
    inject(hover, UNIT_BATTERY, 0)
    hover.run(0.3)
    assert not any("battery" in p for p in hover.commander.preflight_problems())


@pytest.mark.parametrize(
    "level, text, mode",
    [
        (1, "Low battery level, return advised", Mode.HOLD),
        (2, "Failsafe: battery critical, returning", Mode.RTL),
        (3, "Failsafe: battery emergency, landing", Mode.LAND),
    ],
)
def test_a_wrong_battery_reports_the_level_sys_fail_bat_lvl_asks_for(hover, level, text, mode):
    """Battery wrong: the remaining charge reported 1 % below the threshold of SYS_FAIL_BAT_LVL,
    so that stage of COM_LOW_BAT_ACT (3: Return at critical, Land at emergency) acts."""
    hover.params.set("SYS_FAIL_BAT_LVL", level)
    hover.params.set("COM_LOW_BAT_ACT", 3)
    inject(hover, UNIT_BATTERY, TYPE_WRONG)
    hover.run(0.2)
    threshold = {1: "BAT_LOW_THR", 2: "BAT_CRIT_THR", 3: "BAT_EMERGEN_THR"}[level]
    assert hover.commander.battery.remaining == pytest.approx(hover.params[threshold] - 0.01)
    assert text in hover.texts() and hover.commander.mode is mode
