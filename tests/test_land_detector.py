"""The land detector (autopilot/commander/land_detector.py): pure, milliseconds."""

from autopilot.commander.land_detector import CONTACT_TIME, LandDetector
from autopilot.modes import LandedState

W = 1.12 * 9.81


def test_a_climb_request_starts_the_takeoff_and_height_means_in_air():
    d = LandDetector(W)
    d.armed(0.0)
    d.update(0.0, (0, 0, 0), (0, 0, 0), climb_requested=False, thrust=None, landing=False)
    assert d.state is LandedState.ON_GROUND
    d.update(0.1, (0, 0, 0), (0, 0, 0), climb_requested=True, thrust=None, landing=False)
    assert d.state is LandedState.TAKEOFF and not d.took_off
    d.update(0.2, (0, 0, -0.2), (0, 0, -1), False, W, False)
    assert d.state is LandedState.TAKEOFF
    d.update(0.3, (0, 0, -0.31), (0, 0, -1), False, W, False)
    assert d.state is LandedState.IN_AIR and d.took_off


def _in_air():
    d = LandDetector(W)
    d.armed(0.0)
    d.update(0.0, (0, 0, 0), (0, 0, 0), True, None, False)
    d.update(0.1, (0, 0, -2), (0, 0, 0), False, W, False)
    assert d.state is LandedState.IN_AIR
    return d


def test_landing_state_follows_the_navigator():
    d = _in_air()
    d.update(0.2, (0, 0, -2), (0, 0, 0.5), False, 0.9 * W, landing=True)
    assert d.state is LandedState.LANDING
    d.update(0.3, (0, 0, -2), (0, 0, 0.5), False, 0.9 * W, landing=False)
    assert d.state is LandedState.IN_AIR


def test_touchdown_takes_low_thrust_and_no_motion_for_the_contact_time():
    d = _in_air()
    t = 1.0
    assert not d.update(t, (0, 0, 0), (0, 0, 0), False, 0.5 * W, True)
    assert not d.update(t + CONTACT_TIME - 0.01, (0, 0, 0), (0, 0, 0), False, 0.5 * W, True)
    assert d.state is LandedState.LANDING
    assert d.update(t + CONTACT_TIME, (0, 0, 0), (0, 0, 0), False, 0.5 * W, True)  # just touched down
    assert d.state is LandedState.ON_GROUND and d.landed_since == t + CONTACT_TIME


def test_motion_or_thrust_resets_the_contact_timer():
    d = _in_air()
    d.update(1.0, (0, 0, 0), (0, 0, 0), False, 0.5 * W, True)
    d.update(1.5, (0, 0, 0), (0.3, 0, 0), False, 0.5 * W, True)  # moving at 0.3 m/s: not landed
    d.update(2.2, (0, 0, 0), (0, 0, 0), False, 0.5 * W, True)
    assert d.state is LandedState.LANDING
    d.update(2.6, (0, 0, 0), (0, 0, 0), False, 0.7 * W, True)  # thrust above 0.6 W
    d.update(3.7, (0, 0, 0), (0, 0, 0), False, 0.5 * W, True)
    assert d.state is LandedState.LANDING


def test_disarmed_is_on_the_ground():
    d = _in_air()
    d.disarmed()
    assert d.state is LandedState.ON_GROUND


def test_low_thrust_in_the_air_without_a_descent_is_not_a_landing():
    d = _in_air()
    for k in range(40):  # 2 s of low thrust and no motion while holding: not landed
        d.update(1.0 + 0.05 * k, (0, 0, -2), (0, 0, 0), False, 0.5 * W, landing=False)
    assert d.state is LandedState.IN_AIR
