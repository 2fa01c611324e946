"""The commander's failsafe handling, pure (PX4's commander/failsafe): the monitors asked when one
could see its condition, the arbiter's choice said and turned into a :class:`FailsafeOrder` that the
commander carries out (a mode to enter, or the motors stopped).

The monitors (``monitors.py``) and the arbiter (``failsafe.py``) know nothing of the commander: the
monitors read a :class:`~autopilot.commander.monitors.MonitorContext`, the arbiter takes conditions,
and this module gives back what to do. A new failsafe is a new monitor in ``monitors.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.commander import failure_detector
from autopilot.commander.battery import BatteryEstimate, BatteryMonitor
from autopilot.commander.failsafe import Action, Condition, FailsafeArbiter
from autopilot.commander.failure_detector import MOTOR_MESSAGE
from autopilot.commander.monitors import (
    ACTION_MODES,
    DataLinkLoss,
    GeofenceBreach,
    LinkLoss,
    ManualControlLoss,
    MonitorContext,
    default_monitors,
)
from autopilot.estimation.estimator import Estimate
from autopilot.system.events import CRITICAL, INFO, EventQueue, FailsafeEvent
from autopilot.system.modes import Mode
from autopilot.system.params import ParamStore

ESTIMATE_LOST = Condition(
    "estimate lost", Action.LAND, "Failsafe: state estimate lost, landing", CRITICAL, user_can_override=False
)
ATTITUDE_LOST = Condition(
    "attitude failure", Action.TERMINATE, failure_detector.MESSAGE, CRITICAL, user_can_override=False
)
NO_CONDITIONS: tuple = ()
MODE_SEVERITY = {Mode.HOLD: Action.HOLD, Mode.RTL: Action.RTL, Mode.LAND: Action.LAND}


def motor_failure(motor: int) -> Condition:
    return Condition(
        "motor failure", Action.TERMINATE, MOTOR_MESSAGE.format(n=motor), CRITICAL, user_can_override=False
    )


@dataclass(frozen=True)
class FailsafeOrder:
    """What the commander does for the failsafe acted on: ``name`` is then the failsafe in effect."""

    name: str
    mode: Mode | None  # the mode to enter; None: stay in the mode flown (as safe already), or terminate
    terminate: bool = False  # stop the motors: the flight is over


class FailsafeResponse:
    """The monitors, the arbiter and when to ask them: :attr:`deadline` is the earliest plant time a
    timed monitor could see its condition (-inf: ask now)."""

    def __init__(self, events: EventQueue):
        self.events = events
        self.arbiter = FailsafeArbiter()
        self.monitors = default_monitors()  # one per condition
        self.data_link = next(m for m in self.monitors if isinstance(m, DataLinkLoss))
        self.manual_link = next(m for m in self.monitors if isinstance(m, ManualControlLoss))
        self.battery: BatteryEstimate = next(m for m in self.monitors if isinstance(m, BatteryMonitor)).estimate
        self.geofence = next(m for m in self.monitors if isinstance(m, GeofenceBreach))
        self.deadline = -math.inf

    def heard(self, link: LinkLoss, t: float, params: ParamStore) -> None:
        """A message that keeps ``link`` alive arrived at plant time ``t``."""
        link.heard(t, params)
        self.deadline = min(m.deadline for m in self.monitors)

    def battery_report(
        self,
        voltage: float,
        current: float,
        remaining: float | None,
        consumed: float | None,
        params: ParamStore,
        armed: bool,
        t: float,
    ) -> None:
        self.battery.update(voltage, current, remaining, params, armed, consumed, t)
        self.deadline = min(m.deadline for m in self.monitors)

    def due(self, t: float, e: Estimate, mode: Mode) -> bool:
        """Whether a condition could hold now (the per-sample path: one comparison while nothing is wrong)."""
        return t > self.deadline or not e.horizontal_valid or mode is Mode.OFFBOARD or bool(self.arbiter.active)

    def conditions(self, context: MonitorContext, e: Estimate, t: float) -> list[Condition]:
        """The failsafe conditions that hold now (an empty tuple, not a new list, when none do)."""
        conditions: list[Condition] = NO_CONDITIONS  # type: ignore[assignment]  # () stands for the empty list (no new one)
        for m in self.monitors:
            c = m.check(context, e, t)
            if c is not None:
                conditions = [c] if conditions is NO_CONDITIONS else conditions + [c]
        self.deadline = min(m.deadline for m in self.monitors)
        return conditions

    def respond(self, conditions: list[Condition], mode: Mode) -> FailsafeOrder | None:
        """The arbiter's choice among ``conditions`` in ``mode``, what appeared and cleared said; None when
        there is nothing to do (a warning is said, not ordered)."""
        c = self.arbiter.update(conditions, lambda action: mode is ACTION_MODES.get(action))
        for gone in self.arbiter.cleared:  # the mode a failsafe chose stays until the user picks another (PX4)
            self._event("cleared", gone)
            if gone.cleared_message:
                self.events.say(INFO, gone.cleared_message)
        for new in self.arbiter.appeared:
            self._event("appeared", new)
            if new.appeared_message:
                self.events.say(new.severity, new.appeared_message)
        if c is None:
            return None
        self._event("acted", c)
        if c.action is Action.WARN:  # said whatever the mode
            self.events.say(c.severity, c.message)
            return None
        if (
            c.user_can_override
            and c.action is not Action.TERMINATE
            and MODE_SEVERITY.get(mode, Action.NONE) >= c.action
            and not (c.action is Action.HOLD and mode is Mode.HOLD)
        ):  # already as safe (Land for a Return)
            self.events.say(c.severity, f"Failsafe: {c.name}, staying in {mode.value}")
            return FailsafeOrder(c.name, None)
        self.events.say(c.severity, c.message)
        if c.action is Action.TERMINATE:  # motors stopped: the flight is over
            return FailsafeOrder(c.name, None, terminate=True)
        return FailsafeOrder(c.name, ACTION_MODES[c.action])  # Hold in Hold enters it afresh: a goto brakes

    def _event(self, kind: str, c: Condition) -> None:
        self.events.put(FailsafeEvent(kind, c.name, c.action.name))
