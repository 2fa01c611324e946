"""Failsafe arbitration, pure: every condition is an input, the most severe action wins.

As PX4's failsafe framework (commander/failsafe): each control step the
commander lists the conditions that hold now (:class:`Condition`: a name,
the action it calls for, what to say). The arbiter picks the most severe
action among them and tells the commander when to act: when that condition
has just appeared, or again whenever the vehicle is not doing what it calls
for and the user may not override it (PX4's position loss: a user's mode
change does not stick while the position is gone).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class Action(enum.IntEnum):
    """Ordered by severity, as PX4's failsafe actions."""

    NONE = 0
    WARN = 1
    HOLD = 2
    RTL = 3
    LAND = 4
    TERMINATE = 5


@dataclass(frozen=True)
class Condition:
    name: str  # what the commander reports as the failsafe ("position lost")
    action: Action
    message: str  # STATUSTEXT when acted on
    severity: int  # MAV_SEVERITY of the message
    user_can_override: bool = True
    appeared_message: str = ""  # STATUSTEXT when it appears ("Data link lost"), acted on or not
    cleared_message: str = ""  # STATUSTEXT when it clears ("Data link regained")


class FailsafeArbiter:
    def __init__(self):
        self.active: dict[str, Condition] = {}
        self.appeared: list[Condition] = []  # of the last update: what is new, what went away
        self.cleared: list[Condition] = []

    def reset(self) -> None:
        self.active = {}
        self.appeared = self.cleared = []

    def update(self, conditions: list[Condition], in_effect) -> Condition | None:
        """The condition to act on now, or None. ``in_effect(action)`` says whether the
        vehicle already does what ``action`` calls for."""
        if not conditions:  # the usual case, every control step: nothing to build
            if self.active:
                self.appeared, self.cleared = [], list(self.active.values())
                self.active = {}
            elif self.appeared or self.cleared:
                self.appeared = self.cleared = []
            return None
        appeared = [c for c in conditions if c.name not in self.active]
        names = {c.name for c in conditions}
        self.appeared = appeared
        self.cleared = [c for name, c in self.active.items() if name not in names]
        self.active = {c.name: c for c in conditions}
        worst = max(conditions, key=lambda c: c.action)
        if worst.action is Action.NONE:
            return None
        if worst in appeared or (not worst.user_can_override and not in_effect(worst.action)):
            return worst
        return None
