"""The failure detectors (autopilot/commander/failure_detector.py), attitude and motors: pure, milliseconds."""

import math

from trisitl_foundation.rotations import IDENTITY, rot_from_euler

from autopilot.commander.failure_detector import (
    MOTOR_DEVIATION,
    RATE,
    TRIGGER_TIME,
    FailureDetector,
    MotorFailureDetector,
)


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


# ------------------------------------------------ motors (ESC report against the command)
WMAX = 9000.0
HOVER = (6078.0, 4301.0, 4301.0)


def test_a_motor_off_its_command_for_the_timeout_has_failed():
    d = MotorFailureDetector(WMAX)
    assert d.update(0.0, HOVER, HOVER, 0.1) is None and not d.watching
    dead = (6078.0, 0.0, 4301.0)
    assert d.update(1.0, HOVER, dead, 0.1) is None and d.watching
    assert d.update(1.096, HOVER, dead, 0.1) is None
    assert d.update(1.1, HOVER, dead, 0.1) == 2  # motor 2 (1-based, as FAILURE_UNIT_SYSTEM_MOTOR's instance)
    assert d.update(1.2, HOVER, HOVER, 0.1) == 2  # latched until re-armed
    d.reset()
    assert d.failed is None and not d.watching


def test_within_the_deviation_or_back_in_time_is_no_failure():
    d = MotorFailureDetector(WMAX)
    near = (6078.0 - MOTOR_DEVIATION * WMAX, 4301.0, 4301.0 + MOTOR_DEVIATION * WMAX)  # a slow spin-up
    assert not any(d.update(0.01 * k, HOVER, near, 0.1) for k in range(100))
    far = (6078.0, 4301.0, 4301.0 + 1.01 * MOTOR_DEVIATION * WMAX)  # a jammed motor above its command
    d.update(2.0, HOVER, far, 0.1)
    d.update(2.09, HOVER, far, 0.1)
    d.update(2.095, HOVER, HOVER, 0.1)  # caught up: the timer starts again
    assert d.update(2.15, HOVER, far, 0.1) is None
    assert d.update(2.25, HOVER, far, 0.1) == 3
