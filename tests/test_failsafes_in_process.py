"""Every failsafe the vehicle has, flown in-process through the flight stack (no sockets):
the condition, the action, the STATUSTEXT, where the vehicle ends up."""

import copy
import math

import pytest

from trisitl_foundation.rotations import rot_to_quat, rot_from_euler

from autopilot.system.failure_injection import TYPE_OFF, TYPE_OK, UNIT_GPS
from autopilot.system.modes import Mode
from sitl_plant.dynamics import RigidBodyState
from trisitl.headless import SimulatedVehicle
from flight_helpers import take_off


def test_gps_off_injected_in_process_lands_on_dead_reckoning_and_recovers(ekf_hover_snapshot):
    """MAV_CMD_INJECT_FAILURE inside the flight stack: the EKF dead-reckons past its 5 s
    no-aid timeout, the position-lost failsafe lands where the GPS went off."""
    v = copy.deepcopy(ekf_hover_snapshot)  # on the EKF, seed 1, SYS_FAILURE_EN 1 (conftest.py)
    assert v.stack.failures.command(True, UNIT_GPS, TYPE_OFF, 0).result == "accepted"
    where = v.plant.state.position
    lost = []
    v.run(20.0, lambda s: lost.append(s.time) if not lost and s.commander.failsafe == "position lost" else None)
    assert lost, v.texts()
    assert "Failsafe: position lost (no GPS), landing on dead reckoning" in v.texts()
    assert v.plant.on_ground and not v.commander.armed
    assert math.hypot(v.plant.state.position[0] - where[0], v.plant.state.position[1] - where[1]) < 1.0
    assert v.stack.failures.command(True, UNIT_GPS, TYPE_OK, 0).result == "accepted"
    v.run(3.0)
    assert v.commander.estimate.horizontal_valid


def test_user_cannot_leave_land_while_the_position_is_lost(airframe):
    v = take_off(
        SimulatedVehicle(
            airframe, estimator="ekf", sensor_noise="default", seed=2, param_overrides={"SYS_FAILURE_EN": 1}
        ),
        settle=2.0,
    )
    v.stack.failures.command(True, UNIT_GPS, TYPE_OFF, 0)
    v.run(7.0)
    assert v.commander.mode is Mode.LAND and v.commander.failsafe == "position lost"
    v.commander.set_mode(Mode.POSCTL)  # refused anyway: no position; LAND stays
    assert v.commander.mode is Mode.LAND


def test_estimate_lost_lands_and_flies_on_when_it_returns(hover_snapshot):
    v = copy.deepcopy(hover_snapshot)  # the session\'s take-off (conftest.py)
    feed = v.estimator.update_ground_truth
    v.estimator.update_ground_truth = lambda *args: None  # the truth stops arriving
    v.run(1.0)
    assert v.commander.mode is Mode.LAND and v.commander.failsafe == "estimate lost" and v.commander.armed
    assert "Failsafe: state estimate lost, landing" in v.texts()
    v.estimator.update_ground_truth = feed
    v.run(12.0)
    assert v.plant.on_ground and not v.commander.armed  # landed once it could see again


def test_an_attitude_it_cannot_recover_stops_the_motors(hover_snapshot):
    """Held at 70 deg of roll (as a vehicle caught in a tree would be; from upside down at
    18 rad/s this controller recovers in 0.3 s, so the detector must not fire on that)."""
    v = copy.deepcopy(hover_snapshot)  # the session\'s take-off (conftest.py)
    q = rot_to_quat(rot_from_euler(math.radians(70.0), 0.0, 0.0))

    def held(s):
        st = s.plant.state
        s.plant.reset(RigidBodyState(st.position, st.velocity, q, (0.0, 0.0, 0.0)), s.plant.time)

    v.run(0.45, held)
    assert v.commander.armed  # not yet 0.5 s
    v.run(0.2, held)
    assert not v.commander.armed and v.commander.failsafe == "attitude failure"
    assert "Failure detector: tilt beyond 60 deg or tumbling for 0.5 s, motors stopped" in v.texts()
    assert not v.stack.output.armed


@pytest.mark.parametrize("action, mode", [(0, Mode.LAND), (1, Mode.HOLD), (2, Mode.RTL)])
def test_offboard_loss_takes_com_obl_act(airframe, action, mode):
    from autopilot.navigator.offboard import SetpointFrame

    v = take_off(SimulatedVehicle(airframe, param_overrides={"COM_OBL_ACT": action}))
    v.commander.nav_commands.offboard_setpoint(SetpointFrame.LOCAL_NED, (1.0, 0.0, -2.5), None, None, 0.0, None)
    assert v.commander.set_mode(Mode.OFFBOARD).ok
    v.run(1.5)  # no more setpoints: lost after COM_OF_LOSS_T = 1 s
    assert v.commander.mode is mode and v.commander.failsafe == "offboard setpoints lost"


def test_position_mode_holds_where_it_was_entered(hover_snapshot):
    v = copy.deepcopy(hover_snapshot)  # the session\'s take-off (conftest.py)
    assert v.commander.nav_commands.reposition((5.0, 0.0, -2.5), None, 3.0).ok
    v.run(1.0)
    assert v.commander.set_mode(Mode.POSCTL).ok
    v.run(5.0)
    here = v.plant.state.position
    v.run(3.0)
    assert math.dist(here, v.plant.state.position) < 0.02 and v.commander.mode is Mode.POSCTL
    assert 0.5 < here[0] < 5.0  # stopped on the way, where it would stop
