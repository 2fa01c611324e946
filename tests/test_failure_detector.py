"""The failure detector (autopilot/commander/failure_detector.py): pure, milliseconds."""

import math

from trisitl.foundation.rotations import IDENTITY, rot_from_euler

from autopilot.commander.failure_detector import RATE, TRIGGER_TIME, FailureDetector


def test_level_flight_never_triggers():
    d = FailureDetector()
    assert not any(d.update(0.01 * k, IDENTITY, (0.0, 0.0, 1.0)) for k in range(1000))


def test_tilt_past_60_deg_for_the_trigger_time():
    d = FailureDetector()
    R = rot_from_euler(math.radians(61.0), 0.0, 0.0)
    assert not d.update(0.0, R, (0, 0, 0))
    assert not d.update(TRIGGER_TIME - 0.01, R, (0, 0, 0))
    assert d.update(TRIGGER_TIME, R, (0, 0, 0))


def test_59_deg_is_still_flying_and_recovery_resets_the_timer():
    d = FailureDetector()
    assert not d.update(0.0, rot_from_euler(math.radians(59.0), 0.0, 0.0), (0, 0, 0))
    R = rot_from_euler(0.0, math.radians(70.0), 0.0)
    d.update(1.0, R, (0, 0, 0))
    d.update(1.3, IDENTITY, (0, 0, 0))  # back upright
    d.update(1.4, R, (0, 0, 0))
    assert not d.update(1.8, R, (0, 0, 0))
    assert d.update(1.9, R, (0, 0, 0))


def test_tumbling_upright_counts_too():
    d = FailureDetector()
    fast = (RATE * 1.01, 0.0, 0.0)
    d.update(0.0, IDENTITY, fast)
    assert d.update(TRIGGER_TIME, IDENTITY, fast)
