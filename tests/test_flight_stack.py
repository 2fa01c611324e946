"""The flight stack (autopilot/flight_stack.py: commander and navigator) on the in-process vehicle (no
sockets): modes, landed states, failsafes and offboard frames."""

import copy
import math

import pytest

from autopilot.system.command_result import Result
from autopilot.navigator.offboard import SetpointFrame
from autopilot.motion_planning.setpoint_tracker import SetpointTracker
from autopilot.system.modes import LandedState, Mode
from trisitl.headless import SimulatedVehicle


@pytest.fixture
def vehicle(airframe):
    v = SimulatedVehicle(airframe)
    v.run(0.2)
    return v


def flying(v, alt=2.5):
    assert v.commander.arm().ok and v.commander.nav_commands.takeoff().ok
    v.run(6.0)
    return held(v, alt)


def held(v, alt=2.5):
    assert v.commander.mode is Mode.HOLD and v.commander.landed is LandedState.IN_AIR
    assert v.plant.state.position[2] == pytest.approx(-alt, abs=0.05)
    return v


@pytest.fixture
def hovering(hover_snapshot):
    """``flying(vehicle)``: the session's take-off of the same vehicle (conftest.py), a copy per test."""
    return held(copy.deepcopy(hover_snapshot))


def dist(a, b):
    return math.dist(a, b)


def test_takeoff_states_and_hold(vehicle):
    v = vehicle
    seen = []
    v.commander.arm()
    v.commander.nav_commands.takeoff()
    v.run(6.0, lambda s: seen.append(s.commander.landed) if not seen or seen[-1] is not s.commander.landed else None)
    assert seen[:3] == [LandedState.ON_GROUND, LandedState.TAKEOFF, LandedState.IN_AIR]
    assert "Takeoff complete" in v.texts() and v.commander.mode is Mode.HOLD
    assert v.plant.state.position[2] == pytest.approx(-2.5, abs=0.05)


def test_arming_needs_an_estimate(airframe):
    v = SimulatedVehicle(airframe)  # no step yet: nothing estimated
    r = v.commander.arm()
    assert r.result is Result.DENIED and "estimate" in r.reason
    assert v.commander.arm(force=True).ok


def test_arming_refuses_gains_that_fail_the_gain_check(vehicle):
    vehicle.params.values["TRI_KOMEGA"] = 0.5  # as if a file had been edited by hand
    r = vehicle.commander.arm()
    assert r.result is Result.DENIED and "gain check" in r.reason


def test_disarm_in_the_air_is_refused_unless_forced(hovering):
    v = hovering
    assert v.commander.disarm().result is Result.DENIED
    assert v.commander.disarm(force=True).ok
    v.run(0.5)
    assert v.plant.state.velocity[2] == pytest.approx(9.81 * 0.5, rel=0.05)  # rotors stopped: free fall


def test_land_then_auto_disarm_after_com_disarm_land(hovering):
    v = hovering
    v.commander.nav_commands.land()
    v.run(12.0)
    t = {text: time for time, _, text in v.statustexts()}
    assert v.plant.on_ground and not v.commander.armed
    assert t["Disarmed (landed)"] - t["Landing detected"] == pytest.approx(2.0, abs=0.02)


def test_preflight_auto_disarm(vehicle):
    v = vehicle
    v.commander.arm()
    v.run(9.9)
    assert v.commander.armed
    v.run(0.2)
    assert not v.commander.armed and any("no takeoff" in s for s in v.texts())


def test_return_to_launch(hovering):
    v = hovering
    v.params.set("RTL_RETURN_ALT", 6.0)
    assert v.commander.set_mode(Mode.OFFBOARD).result is Result.DENIED  # no stream yet
    assert v.commander.nav_commands.reposition((8.0, -6.0, -4.0), None, 3.0).ok
    v.run(8.0)
    assert dist(v.plant.state.position, (8.0, -6.0, -4.0)) < 0.1
    assert v.commander.set_mode(Mode.RTL).ok
    top = [0.0]
    v.run(30.0, lambda s: top.__setitem__(0, min(top[0], s.plant.state.position[2])))
    assert top[0] == pytest.approx(-6.0, abs=0.15)  # climbed to RTL_RETURN_ALT first
    assert v.plant.on_ground and not v.commander.armed
    assert math.hypot(*v.plant.state.position[:2]) < 0.2


def test_offboard_position_velocity_and_body_frames(hovering):
    v = hovering
    fc = v.commander

    def stream(frame, **sp):
        def each(s):
            if int(round(s.plant.time / s.plant.cfg.dt)) % 10 == 0:  # 25 Hz
                fc.nav_commands.offboard_setpoint(
                    frame, sp.get("p"), sp.get("v"), sp.get("a"), sp.get("yaw"), sp.get("yaw_rate")
                )

        return each

    fc.nav_commands.offboard_setpoint(SetpointFrame.LOCAL_NED, (0.0, 0.0, -2.5), None, None, 0.0, None)
    assert fc.set_mode(Mode.OFFBOARD).ok
    v.run(8.0, stream(SetpointFrame.LOCAL_NED, p=(3.0, 1.0, -3.0), yaw=math.pi / 2))
    assert dist(v.plant.state.position, (3.0, 1.0, -3.0)) < 0.05
    assert fc.yaw == pytest.approx(math.pi / 2, abs=0.02)
    # BODY_OFFSET_NED: 2 m "forward" with the nose east is 2 m east
    fc.nav_commands.offboard_setpoint(SetpointFrame.BODY_OFFSET_NED, (2.0, 0.0, 0.0), None, None, 0.0, None)
    target = fc.offboard.setpoint.position
    assert target == pytest.approx((3.0, 3.0, -3.0), abs=0.05)
    v.run(6.0, stream(SetpointFrame.LOCAL_NED, p=target, yaw=math.pi / 2))
    assert dist(v.plant.state.position, target) < 0.05
    # velocity only, body frame: 1 m/s forward (east) for 3 s
    p0 = v.plant.state.position
    v.run(3.0, stream(SetpointFrame.BODY_NED, v=(1.0, 0.0, 0.0)))
    moved = [b - a for a, b in zip(p0, v.plant.state.position)]
    # the reference starts from rest and reaches 1 m/s within the acceleration and jerk limits:
    # the tracker alone, from rest, says how far that is in 3 s
    t = SetpointTracker()
    for _ in range(int(3.0 / 0.004)):
        t.step(0.004, None, (0.0, 1.0, 0.0), None)
    assert 2.5 < t.p[1] < 2.8
    assert moved[1] == pytest.approx(t.p[1], abs=0.1) and abs(moved[0]) < 0.1
    assert v.plant.state.velocity[1] == pytest.approx(1.0, abs=0.05)


def test_a_smoothers_jerk_limit_is_the_one_set_after_its_limits():
    """A mission's smoother takes the MPC_* limits, then MPC_JERK_AUTO as its jerk (navigator/mission.py):
    the acceleration then grows by at most that jerk a step, in the smoother's own rule and in the
    shared integration alike."""
    from autopilot.motion_planning.auto_trajectory import VelocitySmoother

    for tracker in (SetpointTracker(), VelocitySmoother(((0.0, 0.0, 0.0),))):
        tracker.set_limits(5.0, 2.0, 1.0, 2.0, 2.0, 8.0)
        tracker.jerk = 4.0
        assert tracker.jerk == 4.0 and tracker.limits[5] == 4.0
        if isinstance(tracker, VelocitySmoother):
            _, _, a = tracker.follow(0.01, (5.0, 0.0, 0.0))
            assert 0.0 < a[0] <= 4.0 * 0.01 + 1e-12
        else:
            _, _, a = tracker.step(0.01, None, (5.0, 0.0, 0.0), None)
            assert a[0] == pytest.approx(4.0 * 0.01)


def test_bad_setpoints_are_refused_and_change_nothing(hovering):
    v = hovering
    fc = v.commander
    fc.nav_commands.offboard_setpoint(SetpointFrame.LOCAL_NED, (0.0, 0.0, -2.5), None, None, 0.0, None)
    before = fc.offboard.setpoint
    for args in [
        ((math.nan, 0.0, -2.5), None, None, 0.0, None),
        ((1e6, 0.0, -2.5), None, None, 0.0, None),
        (None, (50.0, 0.0, 0.0), None, None, None),
        (None, None, None, None, None),
        ((0.0, 0.0, -2.5), None, None, math.inf, None),
        (None, None, (0.0, 0.0, 99.0), None, None),
    ]:
        r = fc.nav_commands.offboard_setpoint(SetpointFrame.LOCAL_NED, *args)
        assert r.result is Result.DENIED and r.reason
        assert fc.offboard.setpoint is before


@pytest.mark.parametrize("action, mode", [(1, Mode.HOLD), (0, Mode.LAND), (2, Mode.RTL)])
def test_offboard_loss_does_com_obl_act(airframe, action, mode):
    v = SimulatedVehicle(airframe, param_overrides={"COM_OBL_ACT": action})
    v.run(0.2)
    flying(v)
    v.commander.nav_commands.offboard_setpoint(SetpointFrame.LOCAL_NED, (1.0, 0.0, -2.5), None, None, 0.0, None)
    assert v.commander.set_mode(Mode.OFFBOARD).ok
    v.run(0.9)
    assert v.commander.mode is Mode.OFFBOARD
    v.run(0.3)  # past COM_OF_LOSS_T = 1 s without a setpoint
    assert v.commander.mode is mode and v.commander.failsafe == "offboard setpoints lost"
    assert any("offboard lost" in s for s in v.texts())


def test_failure_detector_stops_a_tumbling_vehicle(hovering):
    v = hovering
    v.plant.cfg.disturbance_torque = (6.0, 0.0, 0.0)  # beyond the roll authority (l3 f_max = 4.2 N m)
    v.run(3.0)
    assert not v.commander.armed and v.commander.failsafe == "attitude failure"
    assert any("Failure detector" in s for s in v.texts())
