"""The failsafe matrix, in-process (SimulatedVehicle, ground truth, no sockets): every condition the
commander's monitors watch (autopilot/commander/monitors.py) against every action its parameter
can take, on the plant's truth: the mode, where the vehicle goes (holds where it was, returns
toward home, descends, motors stopped), the STATUSTEXT, the failsafe events, the clearing; and
two conditions at once, the most severe winning (docs/safety.md's failsafe table).

One vehicle hovers 8 m north of home at 4 m (module fixture); each case flies on from a deep copy.
Times from the loss to the action are on the plant clock: a link is lost at the first control step
more than its timeout after the last message (COM_DL_LOSS_T 10 s, COM_RC_LOSS_T 0.5 s), so the
action follows within one 4 ms step.
"""

from __future__ import annotations

import copy
import math

import pytest

from autopilot.system.events import FailsafeEvent
from autopilot.system.modes import LandedState, Mode
from autopilot.navigator.offboard import SetpointFrame
from autopilot.system.params import ParamError
from trisitl.headless import SimulatedVehicle

DT = 0.004  # s, one control step
HERE = (8.0, 0.0, -4.0)  # local NED where the vehicle hovers
WINDOW = 3.0  # s flown after the action


@pytest.fixture(scope="module")
def hovering(airframe):
    v = SimulatedVehicle(airframe, param_overrides={"RTL_RETURN_ALT": 6.0})
    v.run(0.2)
    c = v.commander
    assert c.arm().ok and c.nav_commands.takeoff().ok
    v.run(5.0)
    assert c.nav_commands.reposition(HERE, 0.0, None).ok
    v.run(7.0)
    assert c.mode is Mode.HOLD and math.dist(v.plant.state.position, HERE) < 0.1
    v.events.clear()
    return v


def fly(hovering, **params) -> SimulatedVehicle:
    v = copy.deepcopy(hovering)
    for name, value in params.items():
        v.params.set(name, value)
    return v


def heartbeats(v, seconds: float) -> float:
    """A ground station's HEARTBEAT at 1 Hz for ``seconds``; returns the time of the last one."""
    for _ in range(int(seconds)):
        v.commander.gcs_heartbeat()
        v.run(1.0)
    v.commander.gcs_heartbeat()
    return v.commander.time


def sticks(v, seconds: float) -> float:
    """Centred MANUAL_CONTROL every step for ``seconds``; returns the time of the last one."""
    v.run(seconds, lambda s: s.commander.nav_commands.manual_control(0, 0, 500, 0))
    v.commander.nav_commands.manual_control(0, 0, 500, 0)
    return v.commander.time


def until_failsafe(v, name: str, limit: float) -> float:
    """Fly until the commander acts on ``name``; the plant time it did."""
    for _ in range(int(round(limit / DT))):
        v.run(DT)
        if v.commander.failsafe == name or not v.commander.armed:
            return v.commander.time
    raise AssertionError(f"{name} not acted on within {limit} s: {v.texts()}")


def kinds(v, name: str) -> list[str]:
    return [ev.kind for _, ev in v.events if isinstance(ev, FailsafeEvent) and ev.name == name]


def assert_outcome(v, action: str, start):
    """After WINDOW s: Hold stays put, Return climbs toward RTL_RETURN_ALT and heads home, Land
    descends where it was, Terminate has stopped the motors."""
    v.run(WINDOW)
    p = v.plant.state.position
    c = v.commander
    if action == "hold":
        assert c.mode is Mode.HOLD and math.dist(p, start) < 0.3
    elif action == "return":
        assert c.mode is Mode.RTL
        assert -p[2] > -start[2] + 0.5 or math.hypot(p[0], p[1]) < math.hypot(start[0], start[1]) - 0.5
    elif action == "land":
        assert c.mode is Mode.LAND and p[2] > start[2] + 1.0 and math.hypot(p[0] - start[0], p[1] - start[1]) < 0.3
    elif action == "terminate":
        assert not c.armed and not v.stack.output.armed
    else:
        raise ValueError(action)


ACTIONS = [(1, "hold"), (2, "return"), (3, "land"), (5, "terminate"), (6, "terminate")]  # NAV_DLL_ACT, NAV_RCL_ACT
LINKS = {  # condition: (its action parameter, what keeps it alive, its timeout, what it says)
    "data link lost": ("NAV_DLL_ACT", lambda v: heartbeats(v, 1), 10.0, "Data link lost"),  # COM_DL_LOSS_T
    "manual control lost": ("NAV_RCL_ACT", lambda v: sticks(v, 0.5), 0.5, "Manual control lost"),  # COM_RC_LOSS_T
}


@pytest.mark.parametrize("value,action", ACTIONS)
@pytest.mark.parametrize("name", LINKS)
def test_a_link_lost_takes_its_action(hovering, name, value, action):
    param, alive, timeout, text = LINKS[name]
    v = fly(hovering, **{param: value})
    last = alive(v)
    start = v.plant.state.position
    acted = until_failsafe(v, name, timeout + 2.0)
    assert timeout < acted - last <= timeout + DT  # on the plant clock
    assert text in v.texts()
    assert kinds(v, name)[:2] == ["appeared", "acted"]
    assert_outcome(v, action, start)


def test_data_link_disabled_by_default_and_regained(hovering):
    v = fly(hovering)  # NAV_DLL_ACT 0: PX4's default
    heartbeats(v, 1)
    v.run(12.0)
    assert v.commander.mode is Mode.HOLD and v.commander.failsafe is None and "Data link lost" not in v.texts()
    v = fly(hovering, NAV_DLL_ACT=2)
    heartbeats(v, 1)
    until_failsafe(v, "data link lost", 12.0)
    heartbeats(v, 0)  # the ground station is back
    v.run(DT * 2)
    assert "Data link regained" in v.texts() and kinds(v, "data link lost")[-1] == "cleared"
    assert v.commander.mode is Mode.RTL  # the failsafe's mode stays until the user picks another (PX4)
    assert v.commander.set_mode(Mode.HOLD).ok
    v.run(1.0)
    assert v.commander.mode is Mode.HOLD


def test_user_overrides_the_data_link_failsafe(hovering):
    """PX4: a mode change after the data-link failsafe sticks while the link stays lost."""
    v = fly(hovering, NAV_DLL_ACT=3)
    heartbeats(v, 1)
    until_failsafe(v, "data link lost", 12.0)
    assert v.commander.set_mode(Mode.HOLD).ok
    v.run(2.0)
    assert v.commander.mode is Mode.HOLD


def test_nav_dll_act_refuses_what_it_cannot_mean(hovering):
    v = fly(hovering)
    for bad in (4, 7, -1, 1.5):
        with pytest.raises(ParamError):
            v.params.set("NAV_DLL_ACT", bad)
    with pytest.raises(ParamError):
        v.params.set("NAV_RCL_ACT", 0)  # PX4's NAV_RCL_ACT has no "disabled"


def test_manual_control_regained_clears(hovering):
    v = fly(hovering)  # NAV_RCL_ACT 2: Return, PX4's default
    sticks(v, 0.5)
    until_failsafe(v, "manual control lost", 1.0)
    sticks(v, 0.1)
    assert "Manual control regained" in v.texts() and kinds(v, "manual control lost")[-1] == "cleared"
    assert v.commander.mode is Mode.RTL


@pytest.mark.parametrize("bits,exempt", [(0, False), (1, False), (2, True), (4, False), (7, True)])
def test_com_rcl_except_exempts_its_modes_in_hold(hovering, bits, exempt):
    """COM_RCL_EXCEPT bit 1 (auto modes) exempts Hold; bits 0 (Mission) and 2 (Offboard) do not."""
    v = fly(hovering, COM_RCL_EXCEPT=bits)
    sticks(v, 0.2)
    v.run(1.0)
    assert (v.commander.failsafe is None) is exempt and (v.commander.mode is Mode.HOLD) is exempt


@pytest.mark.parametrize("mode,bit", [(Mode.MISSION, 1), (Mode.OFFBOARD, 4), (Mode.RTL, 2), (Mode.POSCTL, 0)])
def test_com_rcl_except_bits_name_their_modes(hovering, mode, bit):
    """The monitor alone: each mode is exempt by its bit only (Position by none: it needs the sticks)."""
    v = fly(hovering)
    c, m = v.commander, v.commander.manual_link
    m.heard(c.time, c.params)
    c.mode = mode
    for bits in range(8):
        c.params.set("COM_RCL_EXCEPT", bits)
        assert (m.check(c, c.estimate, c.time + 1.0) is None) is bool(bits & bit), bits


@pytest.mark.parametrize("value,action", [(0, "land"), (1, "hold"), (2, "return")])
def test_offboard_lost_takes_com_obl_act(hovering, value, action):
    v = fly(hovering, COM_OBL_ACT=value)
    c = v.commander
    here = v.plant.state.position
    c.nav_commands.offboard_setpoint(SetpointFrame.LOCAL_NED, here, None, None, 0.0, None)
    last = c.time
    assert c.set_mode(Mode.OFFBOARD).ok
    acted = until_failsafe(v, "offboard setpoints lost", 2.0)
    assert 1.0 < acted - last <= 1.0 + DT  # COM_OF_LOSS_T
    assert any(t.startswith("Failsafe: offboard lost") for t in v.texts())
    assert_outcome(v, action, here)


def lose_position(v) -> None:
    """The estimator's horizontal position goes invalid (as the EKF's past its dead-reckoning timeout)."""
    est = v.estimator
    real = est.estimate

    def dead_reckoning(t):
        e = real(t)
        if e is not None:
            e = copy.copy(e)
            e.horizontal_valid = False
        return e

    est.estimate = dead_reckoning


def test_position_lost_lands_and_the_user_cannot_leave_land(hovering):
    v = fly(hovering)
    start = v.plant.state.position
    lose_position(v)
    lost = v.commander.time
    acted = until_failsafe(v, "position lost", 0.1)
    assert acted - lost <= 2 * DT
    assert "Failsafe: position lost (no GPS), landing on dead reckoning" in v.texts()
    v.commander.set_mode(Mode.HOLD)
    assert_outcome(v, "land", start)


def test_two_at_once_the_most_severe_wins(hovering):
    """Manual control lost (Land) while the data link is lost (Hold): Land; the link's Hold appears
    (said, logged) but is not flown. The other order too: Hold first, then Land takes over."""
    v = fly(hovering, NAV_DLL_ACT=1, NAV_RCL_ACT=3)
    heartbeats(v, 1)
    v.run(9.0)
    sticks(v, 0.1)  # lost 0.5 s later: before the data link (10 s after the heartbeat)
    start = v.plant.state.position
    v.run(1.0)  # both lost by now
    assert v.commander.failsafe == "manual control lost"
    assert {"data link lost", "manual control lost"} <= set(v.commander.failsafes.active)
    assert "Data link lost" in v.texts() and "Manual control lost" in v.texts()
    assert kinds(v, "data link lost") == ["appeared"]
    assert_outcome(v, "land", start)
    # position lost joining (a Land the user may not override) keeps Land against a mode change
    lose_position(v)
    v.run(DT * 2)
    v.commander.set_mode(Mode.HOLD)
    v.run(DT * 2)
    assert v.commander.mode is Mode.LAND and v.commander.failsafe == "position lost"

    v = fly(hovering, NAV_DLL_ACT=1, NAV_RCL_ACT=3)
    heartbeats(v, 1)
    v.run(1.0, lambda s: s.commander.nav_commands.manual_control(0, 0, 500, 0))
    sticks(v, 9.5)  # the data link is lost (Hold) while the sticks still come, then they stop (Land)
    assert v.commander.failsafe == "data link lost" and v.commander.mode is Mode.HOLD
    until_failsafe(v, "manual control lost", 1.0)
    start = v.plant.state.position
    assert kinds(v, "manual control lost")[:2] == ["appeared", "acted"]
    assert_outcome(v, "land", start)


def test_a_mode_as_safe_is_kept(hovering):
    """Manual control lost (Return) while landing: it keeps landing, and says so."""
    v = fly(hovering)
    sticks(v, 0.2)
    assert v.commander.nav_commands.land().ok
    until_failsafe(v, "manual control lost", 1.0)
    assert "Failsafe: manual control lost, staying in AUTO_LAND" in v.texts()
    assert_outcome(v, "land", v.plant.state.position)


def test_nothing_lost_nothing_done(hovering):
    v = fly(hovering, NAV_DLL_ACT=2)
    v.run(2.0, lambda s: s.commander.gcs_heartbeat() if s.step_index % 250 == 0 else None)
    assert v.commander.failsafe is None and not v.commander.failsafes.active
    assert v.commander.landed is LandedState.IN_AIR and not [e for _, e in v.events if isinstance(e, FailsafeEvent)]
