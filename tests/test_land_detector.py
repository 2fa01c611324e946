"""The land detector (autopilot/commander/land_detector.py): pure, milliseconds."""

from types import SimpleNamespace

from autopilot.commander.land_detector import CONTACT_TIME, LandDetector
from autopilot.system.modes import LandedState

W = 1.12 * 9.81


class _Nav:
    """What the detector asks of the navigator."""

    def __init__(self, climb: bool, landing: bool):
        self.climb, self.landing = climb, landing

    def climb_requested(self, e, ref):
        return self.climb

    def descent_requested(self, e, ref):
        return False


def update(d, t, position, velocity, climb_requested, thrust, landing):
    return d.update(
        t, SimpleNamespace(position=position, velocity=velocity), None, _Nav(climb_requested, landing), thrust
    )


def test_a_climb_request_starts_the_takeoff_and_height_means_in_air():
    d = LandDetector(W)
    d.armed(0.0)
    update(d, 0.0, (0, 0, 0), (0, 0, 0), climb_requested=False, thrust=None, landing=False)
    assert d.state is LandedState.ON_GROUND
    update(d, 0.1, (0, 0, 0), (0, 0, 0), climb_requested=True, thrust=None, landing=False)
    assert d.state is LandedState.TAKEOFF and not d.took_off
    update(d, 0.2, (0, 0, -0.2), (0, 0, -1), False, W, False)
    assert d.state is LandedState.TAKEOFF
    update(d, 0.3, (0, 0, -0.31), (0, 0, -1), False, W, False)
    assert d.state is LandedState.IN_AIR and d.took_off


def _in_air():
    d = LandDetector(W)
    d.armed(0.0)
    update(d, 0.0, (0, 0, 0), (0, 0, 0), True, None, False)
    update(d, 0.1, (0, 0, -2), (0, 0, 0), False, W, False)
    assert d.state is LandedState.IN_AIR
    return d


def test_landing_state_follows_the_navigator():
    d = _in_air()
    update(d, 0.2, (0, 0, -2), (0, 0, 0.5), False, 0.9 * W, landing=True)
    assert d.state is LandedState.LANDING
    update(d, 0.3, (0, 0, -2), (0, 0, 0.5), False, 0.9 * W, landing=False)
    assert d.state is LandedState.IN_AIR


def test_touchdown_takes_low_thrust_and_no_motion_for_the_contact_time():
    d = _in_air()
    t = 1.0
    assert not update(d, t, (0, 0, 0), (0, 0, 0), False, 0.5 * W, True)
    assert not update(d, t + CONTACT_TIME - 0.01, (0, 0, 0), (0, 0, 0), False, 0.5 * W, True)
    assert d.state is LandedState.LANDING
    assert update(d, t + CONTACT_TIME, (0, 0, 0), (0, 0, 0), False, 0.5 * W, True)  # just touched down
    assert d.state is LandedState.ON_GROUND and d.landed_since == t + CONTACT_TIME


def test_motion_or_thrust_resets_the_contact_timer():
    d = _in_air()
    update(d, 1.0, (0, 0, 0), (0, 0, 0), False, 0.5 * W, True)
    update(d, 1.5, (0, 0, 0), (0.3, 0, 0), False, 0.5 * W, True)  # moving at 0.3 m/s: not landed
    update(d, 2.2, (0, 0, 0), (0, 0, 0), False, 0.5 * W, True)
    assert d.state is LandedState.LANDING
    update(d, 2.6, (0, 0, 0), (0, 0, 0), False, 0.7 * W, True)  # thrust above 0.6 W
    update(d, 3.7, (0, 0, 0), (0, 0, 0), False, 0.5 * W, True)
    assert d.state is LandedState.LANDING


def test_disarmed_is_on_the_ground():
    d = _in_air()
    d.disarmed()
    assert d.state is LandedState.ON_GROUND


def test_low_thrust_in_the_air_without_a_descent_is_not_a_landing():
    d = _in_air()
    for k in range(40):  # 2 s of low thrust and no motion while holding: not landed
        update(d, 1.0 + 0.05 * k, (0, 0, -2), (0, 0, 0), False, 0.5 * W, landing=False)
    assert d.state is LandedState.IN_AIR
