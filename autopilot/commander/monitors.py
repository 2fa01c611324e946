"""The failsafe conditions, one small monitor each, pure: a new failsafe is a new monitor.

Every monitor has ``check(context, e, t) -> Condition | None`` (the condition it sees now, or
None; ``context`` is the :class:`MonitorContext`, exactly what monitors read, never the commander)
and says how soon it could hold: :attr:`deadline` is the plant time after which a timed monitor (a
link that went quiet) could see its condition, ``math.inf`` while it cannot; state monitors
(position, offboard) are covered by a cheap test of the estimate and the mode. So the commander's
per-sample path stays one comparison while nothing is wrong
(:meth:`autopilot.commander.failsafe_response.FailsafeResponse.due`).

Actions of the link losses follow PX4's NAV_DLL_ACT / NAV_RCL_ACT values (docs/safety.md):
1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm (motors stopped: in the air, as Terminate);
NAV_DLL_ACT 0 disables the data-link failsafe. Return without a home lands. The geofence's
GF_ACTION: 0 none, 1 warning, 2 Hold, 3 Return, 4 Terminate, 5 Land (PX4's values).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from trisitl_foundation.rotations import Vec3

from autopilot.commander.battery import BatteryMonitor
from autopilot.commander.failsafe import Action, Condition
from autopilot.system.events import CRITICAL, WARNING
from autopilot.missions.geofence import BREACH_NONE, Breach, predicted_position
from autopilot.system.modes import LandedState, Mode

if TYPE_CHECKING:
    from autopilot.commander.fence_in_force import FenceInForce
    from autopilot.commander.home import HomePosition
    from autopilot.commander.land_detector import LandDetector
    from autopilot.commander.vehicle_status import VehicleStatus
    from autopilot.control.controller import AttitudeReference, ReferenceSample
    from autopilot.estimation.estimator import Estimate
    from autopilot.navigator.navigator import Navigator
    from autopilot.navigator.offboard import OffboardInput
    from autopilot.system.params import ParamStore

LINK_LOSS_ACTIONS = {1: Action.HOLD, 2: Action.RTL, 3: Action.LAND, 5: Action.TERMINATE, 6: Action.TERMINATE}
ACTION_NAMES = {
    Action.HOLD: "holding",
    Action.RTL: "returning",
    Action.LAND: "landing",
    Action.TERMINATE: "motors stopped",
}
# COM_RCL_EXCEPT, PX4's bits: 0 Mission, 1 auto modes (Hold, Takeoff, Land, Return, Orbit), 2 Offboard
RCL_EXCEPT_MODES = (
    (1, (Mode.MISSION,)),
    (2, (Mode.HOLD, Mode.TAKEOFF, Mode.LAND, Mode.RTL, Mode.ORBIT)),
    (4, (Mode.OFFBOARD,)),
)

POSITION_LOST = Condition(
    "position lost",
    Action.LAND,
    "Failsafe: position lost (no GPS), landing on dead reckoning",
    CRITICAL,
    user_can_override=False,
)
OFFBOARD_LOST = "offboard setpoints lost"
OFFBOARD_LOST_ACTIONS = {0: Action.LAND, 1: Action.HOLD, 2: Action.RTL}  # COM_OBL_ACT
ACTION_MODES = {Action.HOLD: Mode.HOLD, Action.RTL: Mode.RTL, Action.LAND: Mode.LAND}


@dataclass(frozen=True)
class MonitorContext:
    """What the monitors read, read-only: the parameters, the vehicle's status (armed, mode, estimate,
    origin), home, the landed state, the geofence in force, the offboard input, and the reference
    flown and the shaper's bandwidth (the geofence's prediction brakes on them)."""

    params: "ParamStore"
    status: "VehicleStatus"
    home_position: "HomePosition"
    land_detector: "LandDetector"
    fence: "FenceInForce"
    offboard: "OffboardInput"
    navigator: "Navigator"

    @property
    def armed(self) -> bool:
        return self.status.armed

    @property
    def mode(self) -> Mode:
        return self.status.mode

    @property
    def estimate(self) -> "Estimate | None":
        return self.status.estimate

    @property
    def origin(self) -> tuple[float, float, float] | None:
        return self.status.origin

    @property
    def home(self) -> Vec3 | None:
        return self.home_position.position

    @property
    def landed(self) -> LandedState:
        return self.land_detector.state

    @property
    def reference(self) -> "ReferenceSample | AttitudeReference | None":
        return self.navigator.reference

    @property
    def shaper_omega(self) -> float:
        """The bandwidth (rad/s) of the shaped reference Return and Land brake on."""
        return self.navigator.shaper.omega


def _without_home(action: Action, c: MonitorContext) -> Action:
    return Action.LAND if action is Action.RTL and c.home is None else action


class PositionLoss:
    """No horizontal position in the air: land on dead reckoning; the user may not leave Land."""

    deadline = math.inf

    def check(self, c: MonitorContext, e: "Estimate", t: float) -> Condition | None:
        return POSITION_LOST if not e.horizontal_valid and c.landed is not LandedState.ON_GROUND else None


class OffboardLoss:
    """In Offboard, no setpoint for COM_OF_LOSS_T: COM_OBL_ACT."""

    deadline = math.inf

    def check(self, c: MonitorContext, e: "Estimate", t: float) -> Condition | None:
        if c.mode is not Mode.OFFBOARD or c.offboard.fresh(t, c.params["COM_OF_LOSS_T"]):
            return None
        action = _without_home(OFFBOARD_LOST_ACTIONS.get(c.params.get_int("COM_OBL_ACT"), Action.HOLD), c)
        return Condition(
            OFFBOARD_LOST, action, f"Failsafe: offboard lost, switching to {ACTION_MODES[action].value}", WARNING
        )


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

    def action(self, c: MonitorContext) -> Action | None:
        return LINK_LOSS_ACTIONS.get(c.params.get_int(self.action_param))

    def exempt(self, c: MonitorContext) -> bool:
        return False

    def check(self, c: MonitorContext, e: "Estimate", t: float) -> Condition | None:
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
        return Condition(
            self.name,
            action,
            f"Failsafe: {self.lost_text.lower()}, {ACTION_NAMES[action]}",
            CRITICAL,
            appeared_message=self.lost_text,
            cleared_message=self.regained_text,
        )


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

    def exempt(self, c: MonitorContext) -> bool:
        bits = c.params.get_int("COM_RCL_EXCEPT")
        return any(bits & bit and c.mode in modes for bit, modes in RCL_EXCEPT_MODES)


GEOFENCE = "geofence breached"
GF_ACTIONS = {1: Action.WARN, 2: Action.HOLD, 3: Action.RTL, 4: Action.TERMINATE, 5: Action.LAND}  # GF_ACTION 0: none
GEOFENCE_PERIOD = 0.02  # s (plant), between checks (PX4: 0.2 s); the prediction adds what it flies in one
SHAPED_ACTIONS = (Action.RTL, Action.LAND)  # they brake on the shaped reference, Hold on its tracker
GEOFENCE_IDLE_PERIOD = 0.1  # s (plant): how often a disabled geofence looks whether it has been enabled


class GeofenceBreach:
    """In the air, the position (with GF_PREDICT also where braking now would stop,
    ``autopilot/missions/geofence.py``) outside the fence: GF_ACTION. Looked at every GEOFENCE_PERIOD while a
    fence is enabled (fence items, GF_MAX_HOR_DIST or GF_MAX_VER_DIST), every
    GEOFENCE_IDLE_PERIOD otherwise (to see an upload or a parameter set); between looks, what the
    last one saw. The user may leave the Hold, Return or Land it chose (PX4: "ensure the user can
    escape again"), not a Terminate. Keeps FENCE_STATUS's fields: the breach now, how many, the
    last one's type and plant time."""

    def __init__(self):
        self.deadline = -math.inf
        self.breach: Breach | None = None  # the breach now (predicted or not), None inside
        self.count = 0
        self.kind = BREACH_NONE  # FENCE_BREACH of the last breach
        self.time = 0.0  # s, plant time the last breach began
        self._condition: Condition | None = None

    def check(self, c: MonitorContext, e: "Estimate", t: float) -> Condition | None:
        if t <= self.deadline:  # asked between looks (another condition, Offboard): what the last one saw
            return self._condition
        fence = c.fence.current()
        if not fence.enabled:
            self.deadline = t + GEOFENCE_IDLE_PERIOD
            self.breach = self._condition = None
            return None
        self.deadline = t + GEOFENCE_PERIOD - 1e-9  # the 5th control step at 250 Hz
        p = c.params
        bad, predicted = None, False
        if c.armed and c.landed is not LandedState.ON_GROUND and e.horizontal_valid:
            bad = fence.breach(e.position)
            if bad is None and p.get_int("GF_PREDICT"):
                ref = c.reference  # its acceleration: what the action's mode brakes from
                shaped = GF_ACTIONS.get(p.get_int("GF_ACTION")) in SHAPED_ACTIONS
                stop = predicted_position(
                    e.position,
                    e.velocity,
                    p["MPC_ACC_HOR"],
                    p["MPC_ACC_VERT"],
                    p["MPC_JERK_MAX"],
                    ref.acceleration if ref is not None else (0.0, 0.0, 0.0),
                    GEOFENCE_PERIOD,
                    c.shaper_omega if shaped else 0.0,
                )
                bad, predicted = fence.breach(stop), True
        if bad is None:
            self.breach = self._condition = None
            return None
        if self.breach is None:  # a new breach: counted, and its condition made once
            self.count += 1
            self.kind, self.time, self.breach = bad.kind, t, bad
            self._condition = self._breach_condition(c, bad, predicted)
        return self._condition

    @staticmethod
    def _breach_condition(c: MonitorContext, bad: Breach, predicted: bool) -> Condition | None:
        action = GF_ACTIONS.get(c.params.get_int("GF_ACTION"))
        if action is None:
            return None
        action = _without_home(action, c)
        return Condition(
            GEOFENCE,
            action,
            f"Failsafe: geofence, {ACTION_NAMES.get(action, 'warning only')}",
            CRITICAL,
            user_can_override=action is not Action.TERMINATE,
            appeared_message=f"Geofence {'breach predicted' if predicted else 'breached'}: {bad.what}",
            cleared_message="Geofence breach cleared",
        )

    def arming_problem(self, c: MonitorContext) -> str | None:
        """PX4's pre-arm check: the vehicle outside the fence (a GF_ACTION other than none)."""
        e = c.estimate
        if e is None or not c.params.get_int("GF_ACTION"):
            return None
        fence = c.fence.current()
        if not fence.enabled:
            return None
        bad = fence.breach(e.position)
        return f"outside the geofence ({bad.what})" if bad is not None else None


def default_monitors() -> tuple:
    return (PositionLoss(), OffboardLoss(), DataLinkLoss(), ManualControlLoss(), BatteryMonitor(), GeofenceBreach())
