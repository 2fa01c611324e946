"""The mission and the fence as the commander keeps them, pure: PX4's feasibility check of the
stored mission, what a new mission or fence does to the flight, the current item set by a command,
and the mission's state for the ground station.

The stores themselves (``autopilot/missions/mission.py``) are filled by the shell's mission
protocol, which tells this piece when one was replaced.
"""

from __future__ import annotations

from typing import Callable

from autopilot.commander.vehicle_status import VehicleView
from autopilot.missions.mission import MissionProgress
from autopilot.missions.mission_feasibility import Finding, MissionFeasibility
from autopilot.navigator.navigator import Navigator
from autopilot.system.command_result import ACCEPTED, CommandResult, denied
from autopilot.system.events import CRITICAL, WARNING, EventQueue
from autopilot.system.modes import Mode
from autopilot.system.params import ParamStore


class PlanBookkeeping:
    """Reads the vehicle through its view, asks the navigator through its methods and the commander
    for a mode (``enter``)."""

    def __init__(
        self,
        mission: MissionProgress,
        vehicle: VehicleView,
        navigator: Navigator,
        params: ParamStore,
        events: EventQueue,
        enter: Callable[[Mode], None],
    ):
        self.mission = mission
        self.vehicle = vehicle
        self.navigator = navigator
        self.params = params
        self.events = events
        self.enter = enter  # the commander's mode entry
        self.feasibility = MissionFeasibility()  # PX4's mission feasibility check (autopilot/missions/)

    def findings(self) -> list[Finding]:
        """PX4's feasibility findings on the stored mission with this home, fence and MIS_DIST_1WP,
        checked again (and said) when one of them changed."""
        v = self.vehicle
        return self.feasibility.update(
            self.mission.store.items,
            v.origin,
            v.home,
            v.current_fence(),
            self.params["MIS_DIST_1WP"],
            lambda text: self.events.say(CRITICAL, text),
        )

    def home_set(self) -> None:
        """Home was set for the first time: PX4 checks a mission stored without a home once it has one."""
        if self.mission.store.items:
            self.findings()

    def mission_replaced(self) -> None:
        """A new mission was accepted: start it afresh; leave mission mode if flying it. PX4 checks its
        feasibility now (it is stored whatever the check finds; Mission mode is refused if infeasible)."""
        self.findings()
        self.mission.restart()
        self.navigator.mission_replaced()
        if self.vehicle.mode is Mode.MISSION:
            self.events.say(WARNING, "Mission changed in flight: holding")
            self.enter(Mode.HOLD)

    def fence_replaced(self) -> None:
        """A new fence was accepted: built now (the zones PX4 leaves out said), the mission checked against
        it (PX4 checks the mission again when the geofence changed)."""
        self.findings()

    def set_mission_current(self, seq: int) -> CommandResult:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: item ``seq`` next; flown from here in Mission mode."""
        if not self.mission.set_current(seq):
            return denied(f"Mission: no item {seq}")
        e = self.vehicle.estimate
        if self.vehicle.mode is Mode.MISSION and e is not None:
            self.navigator.mission_jump_to(seq, e)
        return ACCEPTED

    def mission_state(self) -> str:
        """MISSION_CURRENT's mission_state: none, not_started, active, paused or complete."""
        m = self.mission
        if not m.store.items:
            return "none"
        if m.finished:
            return "complete"
        if self.vehicle.mode is Mode.MISSION:
            return "active"
        return "paused" if m.started else "not_started"
