"""Failsafe arbitration (autopilot/commander/failsafe.py): pure, milliseconds."""

from autopilot.commander.failsafe import Action, Condition, FailsafeArbiter

LINK = Condition("link lost", Action.RTL, "link", 4)
BATTERY = Condition("battery critical", Action.LAND, "battery", 2)
POSITION = Condition("position lost", Action.LAND, "position", 2, user_can_override=False)
WARN = Condition("low battery", Action.WARN, "low", 4)


def never(action):
    return False


def test_nothing_to_do_without_conditions():
    assert FailsafeArbiter().update([], never) is None


def test_a_new_condition_is_acted_on_once():
    a = FailsafeArbiter()
    assert a.update([LINK], never) is LINK
    assert a.update([LINK], never) is None  # still there, the user may have taken over: no repeat


def test_the_most_severe_action_wins_when_several_hold():
    a = FailsafeArbiter()
    assert a.update([LINK, BATTERY], never) is BATTERY
    assert FailsafeArbiter().update([WARN, LINK], never) is LINK


def test_a_more_severe_condition_joining_takes_over():
    a = FailsafeArbiter()
    assert a.update([LINK], never) is LINK
    assert a.update([LINK, BATTERY], never) is BATTERY


def test_a_condition_the_user_cannot_override_is_applied_again():
    a = FailsafeArbiter()
    assert a.update([POSITION], never) is POSITION
    assert a.update([POSITION], lambda action: action is Action.LAND) is None  # landing: in effect
    assert a.update([POSITION], lambda action: False) is POSITION  # the user switched away: back to Land


def test_a_condition_that_clears_and_returns_is_new_again():
    a = FailsafeArbiter()
    assert a.update([LINK], never) is LINK
    assert a.update([], never) is None
    assert a.update([LINK], never) is LINK


def test_warn_and_none_change_no_mode_but_warn_is_reported():
    a = FailsafeArbiter()
    assert a.update([WARN], never) is WARN
    assert a.update([Condition("x", Action.NONE, "", 6)], never) is None


def test_appeared_and_cleared_are_reported_per_update():
    a = FailsafeArbiter()
    a.update([LINK], never)
    assert a.appeared == [LINK] and a.cleared == []
    a.update([LINK, BATTERY], never)
    assert a.appeared == [BATTERY] and a.cleared == []
    a.update([BATTERY], never)
    assert a.appeared == [] and a.cleared == [LINK]
    a.update([], never)
    assert a.appeared == [] and a.cleared == [BATTERY]
    a.update([], never)
    assert a.appeared == [] and a.cleared == []
