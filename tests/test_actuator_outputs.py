"""PX4's actuator outputs on the in-process vehicle (autopilot/control/outputs.py): a spare output mapped to a
peripheral (PWM_MAIN_FUNC5 = 305, "Peripheral via Actuator Set 5", as PX4's integration tests map it),
driven by MAV_CMD_DO_SET_ACTUATOR as a command and as a mission item, read back as PWM in
ACTUATOR_OUTPUT_STATUS; the rotors and the tail servo stay the controller's, bit for bit."""

import math

import pytest

from trisitl_foundation.hil import controls_from_actuators
from trisitl_foundation.mavlink_io import mavlink
from trisitl.headless import SimulatedVehicle

from autopilot.system.command_result import Result
from autopilot.system.events import MissionItemReached
from autopilot.mavlink.commands import CommandContext, NodeServices, run_command
from autopilot.mavlink.telemetry import DEFAULT_RATES, Streams, Telemetry
from autopilot.missions.mission import (
    DO_SET_ACTUATOR,
    FRAME_LOCAL_NED,
    FRAME_MISSION,
    NAV_LAND,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
)
from autopilot.system.modes import Mode
from autopilot.system.params import ParamError
from flight_helpers import take_off
from test_mission_protocol import Link

NAN = math.nan
DIS, MIN, MAX = 900, 1000, 2000  # pwm_out_sim's PWM_MAIN_DISn / MINn / MAXn defaults (us)


def _pwm(value: float) -> int:
    """PX4's mixer: an actuator value -1..1 linearly onto MIN..MAX."""
    return round(MIN + (value + 1.0) * 0.5 * (MAX - MIN))


def _services(v: SimulatedVehicle) -> NodeServices:
    streams = {name: Streams(rates) for name, rates in DEFAULT_RATES.items()}
    return NodeServices(v.stack, v.params, Telemetry(v.stack, 1), streams, lambda: None)


def _set_actuator(s: NodeServices, p, frame=None) -> Result:
    return run_command(mavlink.MAV_CMD_DO_SET_ACTUATOR, CommandContext(None, tuple(p), frame, "api", s)).result.result


def _hovering(airframe) -> SimulatedVehicle:
    v = SimulatedVehicle(airframe)
    v.params.set("PWM_MAIN_FUNC5", 305)  # disarmed: applied at once
    return take_off(v)


def test_do_set_actuator_moves_the_peripheral_output_and_never_the_rotors_or_servo(airframe):
    v, twin = _hovering(airframe), _hovering(airframe)  # the same flight, the twin without the command
    s = _services(v)
    status = s.telemetry.builders["ACTUATOR_OUTPUT_STATUS"]
    before = status()
    assert before.active == 8 and before.actuator[4] == DIS  # armed, but the set's value is NaN: disarmed value
    assert all(MIN <= before.actuator[i] <= MAX for i in range(4))  # the rotors and the servo as PWM
    # MAVSDK's set_actuator(5, 0.5): param5 = 0.5, the rest NaN, param7 = 0 (set 1..6)
    assert _set_actuator(s, (NAN, NAN, NAN, NAN, 0.5, NAN, 0.0)) is Result.ACCEPTED
    v.run(1.0)
    twin.run(1.0)
    after = status()
    assert after.actuator[4] == _pwm(0.5) == 1750
    assert after.actuator[5:8] == [DIS] * 3  # spare outputs left disabled
    # the rotors and the tail servo: the controller's, exactly as in the flight without the command
    assert v.stack.delivered == twin.stack.delivered and after.actuator[:4] == twin.stack.output_pwm()[:4]
    assert v.plant.px == twin.plant.px and v.plant.pz == twin.plant.pz
    raw = s.telemetry.builders["SERVO_OUTPUT_RAW"]()
    assert (raw.servo1_raw, raw.servo5_raw) == (after.actuator[0], 1750)
    # a value beyond -1..1 is clamped (PX4's interpolate); index 1 (actuators 7..12) is not PX4's: no change
    assert _set_actuator(s, (NAN,) * 4 + (3.0, NAN, 0.0)) is Result.ACCEPTED and status().actuator[4] == MAX
    assert _set_actuator(s, (NAN,) * 4 + (-1.0, NAN, 1.0)) is Result.ACCEPTED and status().actuator[4] == MAX
    # as PX4's FunctionActuatorSet: param7 0 sets all six values, a NaN one too (its output goes to disarmed)
    assert _set_actuator(s, (0.2, NAN, NAN, NAN, NAN, NAN, 0.0)) is Result.ACCEPTED and status().actuator[4] == DIS
    assert _set_actuator(s, (NAN,) * 4 + (-0.5, NAN, 0.0)) is Result.ACCEPTED and status().actuator[4] == _pwm(-0.5)
    # COMMAND_INT: x and y are param5 and param6 * 1e7 (PX4's mavlink_receiver), both INT32_MAX: not given
    assert _set_actuator(s, (NAN,) * 4 + (2_500_000, 0, 0.0), frame=2) is Result.ACCEPTED
    assert status().actuator[4] == _pwm(0.25)
    assert _set_actuator(s, (NAN,) * 4 + (0x7FFFFFFF, 0x7FFFFFFF, 0.0), frame=2) is Result.ACCEPTED
    assert status().actuator[4] == DIS


def test_the_rotor_outputs_keep_their_function_and_a_change_while_armed_waits_for_the_disarm(airframe):
    v = _hovering(airframe)
    s = _services(v)
    for n, function in ((1, 101), (2, 102), (3, 103), (4, 201)):  # wired to the plant: never a peripheral
        with pytest.raises(ParamError, match=f"fixed at {function}"):
            v.params.set(f"PWM_MAIN_FUNC{n}", 305)
        assert v.params[f"PWM_MAIN_FUNC{n}"] == function
    with pytest.raises(ParamError):
        v.params.set("PWM_MAIN_FUNC5", 400)  # landing gear: not an output function served here
    assert _set_actuator(s, (NAN,) * 4 + (0.5, NAN, 0.0)) is Result.ACCEPTED
    v.run(0.1)
    v.params.set("PWM_MAIN_FUNC5", 0)  # armed: stored, applied at the next disarm (PX4's mixer)
    v.run(0.1)
    assert v.stack.output_pwm()[4] == 1750
    v.commander.nav_commands.land()
    for _ in range(30):
        v.run(0.5)
        if not v.commander.armed:
            break
    assert not v.commander.armed
    assert v.stack.output_pwm() == [DIS] * 8  # disarmed: every output at its disarmed value
    assert v.stack.output_map.functions[4] == 0


def test_a_do_set_actuator_mission_item_moves_the_peripheral_on_the_way(airframe):
    link = Link(airframe)
    v = link.v
    v.params.set("PWM_MAIN_FUNC5", 305)
    v.params.set("PWM_MAIN_FUNC6", 302)
    link.upload(
        [  # MISSION_ITEM_INT: x (param5) and y (param6) of a MAV_FRAME_MISSION item are integers, as PX4 reads them
            (FRAME_LOCAL_NED, NAV_TAKEOFF, 0, 0, 0, NAN, 0.0, 0.0, -2.0),
            (FRAME_MISSION, DO_SET_ACTUATOR, NAN, 0.5, NAN, NAN, 1, 0, 0.0),  # set 2 0.5, set 5 (x) 1, set 6 (y) 0
            (FRAME_LOCAL_NED, NAV_WAYPOINT, 0, 0.3, 0, NAN, 1.0, 0.0, -2.0),
            (FRAME_LOCAL_NED, NAV_LAND, 0, 0, 0, NAN, 1.0, 0.0, 0.0),
        ]
    )
    v.run(0.3)
    assert v.commander.arm().ok and v.commander.set_mode(Mode.MISSION).ok
    v.run(0.5)
    assert v.stack.output_pwm()[4] == DIS  # climbing: the item is not reached yet
    reached = []
    for _ in range(40):
        v.run(0.25)
        reached = [ev.seq for _, ev in v.events if isinstance(ev, MissionItemReached)]
        if 1 in reached:
            break
    assert reached[:2] == [0, 1]
    v.run(0.1)
    pwm = v.stack.output_pwm()
    assert pwm[4] == MAX and pwm[5] == 1750 and pwm[6] == DIS  # outputs 5 and 6 follow their sets; 7 is disabled
    out = v.stack.delivered  # the rotors and the servo: the controller's commands as PWM, whatever the set holds
    c = controls_from_actuators(v.af, out.rotor_speeds, out.servo_angle)
    assert out.armed and pwm[:4] == [_pwm(2.0 * c[0] - 1.0), _pwm(2.0 * c[1] - 1.0), _pwm(2.0 * c[2] - 1.0), _pwm(c[3])]
    assert v.stack.actuator_set.values[1] == 0.5 and v.stack.actuator_set.values[4:] == [1.0, 0.0]
    down = link.download()  # the item comes back as it went up
    assert (down[1].command, down[1].param2, down[1].x, down[1].y) == (DO_SET_ACTUATOR, 0.5, 1, 0)


def test_outputs_on_the_ground_and_after_a_termination(airframe):
    v = SimulatedVehicle(airframe)
    v.params.set("PWM_MAIN_FUNC5", 2)  # constant max
    v.params.set("PWM_MAIN_FAIL5", 1200)
    v.run(0.3)
    assert v.stack.output_pwm() == [DIS] * 8  # disarmed
    assert v.commander.arm().ok
    v.run(0.1)
    pwm = v.stack.output_pwm()
    idle = airframe.actuators.rotor_speed_min / airframe.actuators.rotor_speed_max  # the idle speed's fraction
    assert pwm[:3] == [_pwm(2.0 * idle - 1.0)] * 3 and pwm[3] == _pwm(0.0) and pwm[4] == MAX  # servo centred
    assert v.commander.terminate().ok
    v.run(0.1)
    assert v.stack.output_pwm() == [DIS] * 4 + [1200] + [DIS] * 3  # PWM_MAIN_FAILn, -1: the disarmed value


def test_a_changed_pwm_limit_applies_at_the_next_output(airframe):
    """The limits are read once and again after any PWM_MAIN_* change: a PARAM_SET shows in the next output."""
    v = _hovering(airframe)
    v.params.set("PWM_MAIN_FUNC6", 2)  # constant max (armed: applied at the next disarm)
    before = v.stack.output_pwm()
    assert before[4] == DIS and before[5] == DIS
    v.params.set("PWM_MAIN_DIS5", 950)
    v.params.set("PWM_MAIN_MIN1", 1100)
    v.params.set("PWM_MAIN_MAX2", 1900)
    pwm = v.stack.output_pwm()
    out = v.stack.delivered
    c = controls_from_actuators(airframe, out.rotor_speeds, out.servo_angle)
    value = [2.0 * x - 1.0 for x in c[:3]]  # a motor's thrust 0..1 as -1..1, onto its MIN..MAX
    assert pwm[0] == round(1100 + (value[0] + 1.0) * 0.5 * (MAX - 1100))
    assert pwm[1] == round(MIN + (value[1] + 1.0) * 0.5 * (1900 - MIN))
    assert pwm[2] == _pwm(value[2]) and pwm[4] == 950 and pwm[5] == DIS
    assert v.commander.disarm(force=True).ok
    v.run(0.1)
    assert v.stack.output_pwm() == [DIS] * 4 + [950, DIS, DIS, DIS]  # disarmed: every output at its DIS
