"""The failsafe conditions, one small monitor each, pure: a new failsafe is a new monitor.

Every monitor has ``check(commander, e, t) -> Condition | None`` (the condition it sees now, or
None) and says how soon it could hold: :attr:`deadline` is the plant time after which a timed
monitor (a link that went quiet) could see its condition, ``math.inf`` while it cannot; state
monitors (position, offboard) are covered by the commander's own cheap test of the estimate and
the mode. So the commander's per-sample path stays one comparison while nothing is wrong
(:meth:`autopilot.commander.commander.Commander.step`).

Actions of the link losses follow PX4's NAV_DLL_ACT / NAV_RCL_ACT values (docs/safety.md):
1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm (motors stopped: in the air, as Terminate);
NAV_DLL_ACT 0 disables the data-link failsafe. Return without a home lands.
"""

from __future__ import annotations

import math

from autopilot.commander.battery import BatteryMonitor
from autopilot.commander.failsafe import Action, Condition
from autopilot.events import CRITICAL, WARNING
from autopilot.modes import LandedState, Mode

LINK_LOSS_ACTIONS = {1: Action.HOLD, 2: Action.RTL, 3: Action.LAND, 5: Action.TERMINATE, 6: Action.TERMINATE}
ACTION_NAMES = {Action.HOLD: "holding", Action.RTL: "returning", Action.LAND: "landing",
                Action.TERMINATE: "motors stopped"}
# COM_RCL_EXCEPT, PX4's bits: 0 Mission, 1 auto modes (Hold, Takeoff, Land, Return, Orbit), 2 Offboard
RCL_EXCEPT_MODES = ((1, (Mode.MISSION,)), (2, (Mode.HOLD, Mode.TAKEOFF, Mode.LAND, Mode.RTL, Mode.ORBIT)),
                    (4, (Mode.OFFBOARD,)))

POSITION_LOST = Condition("position lost", Action.LAND, "Failsafe: position lost (no GPS), landing on dead reckoning",
                          CRITICAL, user_can_override=False)
OFFBOARD_LOST = "offboard setpoints lost"
OFFBOARD_LOST_ACTIONS = {0: Action.LAND, 1: Action.HOLD, 2: Action.RTL}  # COM_OBL_ACT
ACTION_MODES = {Action.HOLD: Mode.HOLD, Action.RTL: Mode.RTL, Action.LAND: Mode.LAND}


def _without_home(action: Action, c) -> Action:
    return Action.LAND if action is Action.RTL and c.home is None else action


class PositionLoss:
    """No horizontal position in the air: land on dead reckoning; the user may not leave Land."""

    deadline = math.inf

    def check(self, c, e, t: float) -> Condition | None:
        return POSITION_LOST if not e.horizontal_valid and c.landed is not LandedState.ON_GROUND else None


class OffboardLoss:
    """In Offboard, no setpoint for COM_OF_LOSS_T: COM_OBL_ACT."""

    deadline = math.inf

    def check(self, c, e, t: float) -> Condition | None:
        if c.mode is not Mode.OFFBOARD or c.offboard.fresh(t, c.params["COM_OF_LOSS_T"]):
            return None
        action = _without_home(OFFBOARD_LOST_ACTIONS.get(c.params.get_int("COM_OBL_ACT"), Action.HOLD), c)
        return Condition(OFFBOARD_LOST, action, f"Failsafe: offboard lost, switching to {ACTION_MODES[action].value}",
                         WARNING)


class LinkLoss:
    """A link heard at least once and then quiet for its timeout, in the air: the action parameter.
    ``heard(t, params)`` on every message that keeps the link alive (plant time)."""

    name = timeout_param = action_param = lost_text = regained_text = ""

    def __init__(self):
        self.last = -math.inf  # plant time of the last message; -inf: never heard
        self.deadline = math.inf

    def heard(self, t: float, params) -> None:
        self.last = t
        self.deadline = t + params[self.timeout_param]

    def action(self, c) -> Action | None:
        return LINK_LOSS_ACTIONS.get(c.params.get_int(self.action_param))

    def exempt(self, c) -> bool:
        return False

    def check(self, c, e, t: float) -> Condition | None:
        if t <= self.deadline or c.landed is LandedState.ON_GROUND or not c.armed:
            return None
        if t - self.last <= c.params[self.timeout_param]:  # the timeout was raised since: not yet lost
            self.deadline = self.last + c.params[self.timeout_param]
            return None
        action = self.action(c)
        if action is None:  # disabled (NAV_DLL_ACT 0): nothing to watch until the link is heard again
            self.deadline = math.inf
            return None
        if self.exempt(c):
            return None
        action = _without_home(action, c)
        return Condition(self.name, action, f"Failsafe: {self.lost_text.lower()}, {ACTION_NAMES[action]}",
                         CRITICAL, appeared_message=self.lost_text, cleared_message=self.regained_text)


class DataLinkLoss(LinkLoss):
    """No ground-station HEARTBEAT (MAV_TYPE_GCS, either link) for COM_DL_LOSS_T: NAV_DLL_ACT."""

    name = "data link lost"
    timeout_param, action_param = "COM_DL_LOSS_T", "NAV_DLL_ACT"
    lost_text, regained_text = "Data link lost", "Data link regained"


class ManualControlLoss(LinkLoss):
    """MANUAL_CONTROL in use and then none for COM_RC_LOSS_T: NAV_RCL_ACT, except in the modes
    COM_RCL_EXCEPT exempts."""

    name = "manual control lost"
    timeout_param, action_param = "COM_RC_LOSS_T", "NAV_RCL_ACT"
    lost_text, regained_text = "Manual control lost", "Manual control regained"

    def exempt(self, c) -> bool:
        bits = c.params.get_int("COM_RCL_EXCEPT")
        return any(bits & bit and c.mode in modes for bit, modes in RCL_EXCEPT_MODES)


def default_monitors() -> tuple:
    return (PositionLoss(), OffboardLoss(), DataLinkLoss(), ManualControlLoss(), BatteryMonitor())

