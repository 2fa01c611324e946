"""The commander, pure: arming, the mode state machine and the control step's order (PX4's commander).

It owns the :class:`VehicleStatus` (armed, mode, the failsafe in effect, the time and estimate) and
the pieces cut from it as PX4 cuts its commander, each in its own module:

- ``home.py``: :class:`HomePosition`, set at the first estimate and at arming;
- ``fence_in_force.py``: :class:`FenceInForce`, the geofence built from the stored items and GF_*;
- ``failsafe_response.py``: :class:`FailsafeResponse`, the monitors and the arbiter, whose order the
  commander carries out (a mode, or the motors stopped);
- ``navigator_commands.py``: :class:`NavigatorCommands`, takeoff, land, goto, orbit, follow-me,
  change speed, offboard setpoints and manual control (``commander.nav_commands``);
- ``plans.py``: :class:`PlanBookkeeping`, the mission's feasibility, a new mission or fence, the
  current item, the mission's state (``commander.plans``);
- ``arming.py`` and ``mode_rules.py``: the pre-arm checks and which mode may be entered when;
- ``land_detector.py`` and ``failure_detector.py``.

Commands return a :class:`CommandResult` that the shell turns into a COMMAND_ACK; what the vehicle
says goes out through the event queue. :meth:`Commander.step` runs once per control step with the
estimate the flight stack hands it and returns the reference for the geometric controller, or None
when nothing is to be flown (disarmed, on the ground, no estimate). The navigator reads the vehicle
through a read-only :class:`VehicleView`, the monitors through a :class:`MonitorContext`.
"""

from __future__ import annotations

import math

from trisitl_foundation.rotations import Vec3, euler_from_rot

from autopilot.commander import arming
from autopilot.commander.failsafe import Condition
from autopilot.commander.failsafe_response import ATTITUDE_LOST, ESTIMATE_LOST, FailsafeResponse, motor_failure
from autopilot.commander.failure_detector import FailureDetector, MotorFailureDetector
from autopilot.commander.fence_in_force import FenceInForce
from autopilot.commander.home import HomePosition
from autopilot.commander.land_detector import LandDetector
from autopilot.commander.mode_rules import entry_refusal
from autopilot.commander.monitors import MonitorContext
from autopilot.commander.navigator_commands import NavigatorCommands
from autopilot.commander.plans import PlanBookkeeping
from autopilot.commander.vehicle_status import StatusField, VehicleStatus, VehicleView
from autopilot.control.controller import AttitudeReference, ReferenceSample
from autopilot.estimation.estimator import Estimate
from autopilot.missions.fence_rally import validate_fence, validate_rally
from autopilot.missions.geofence import Fence
from autopilot.missions.mission import MissionProgress, MissionStore
from autopilot.navigator.navigator import Navigator
from autopilot.navigator.offboard import OffboardInput
from autopilot.system.command_result import ACCEPTED, CommandResult, denied
from autopilot.system.events import CRITICAL, INFO, WARNING, EventQueue
from autopilot.system.modes import LandedState, Mode
from autopilot.system.params import ParamStore

FLIGHT_TERMINATION = "Flight termination: motors stopped"  # MAV_CMD_DO_FLIGHTTERMINATION


class Commander:
    # the vehicle's status, one field each (the status record is what the commander's pieces read)
    time: StatusField[float] = StatusField()
    estimate: StatusField[Estimate | None] = StatusField()
    origin: StatusField[tuple[float, float, float] | None] = StatusField()
    armed: StatusField[bool] = StatusField()
    mode: StatusField[Mode] = StatusField()
    failsafe: StatusField[str | None] = StatusField()
    terminated: StatusField[bool] = StatusField()
    sensor_link_problem: StatusField[str | None] = StatusField()  # the plant link's word: a pre-arm problem

    def __init__(
        self,
        weight: float,
        params: ParamStore,
        mission_store: MissionStore | None = None,
        events: EventQueue | None = None,
        fence_store: MissionStore | None = None,
        rally_store: MissionStore | None = None,
        rotor_speed_max: float = math.inf,
    ):
        self.params = params
        self.events = events if events is not None else EventQueue()
        self.status = VehicleStatus()
        self.home_position = HomePosition(self.events)
        self.mission = MissionProgress(mission_store or MissionStore(), self.events)
        self.fence = fence_store or MissionStore(validate=validate_fence)  # the geofence's items
        self.rally = rally_store or MissionStore(validate=validate_rally)  # RTL's safe points
        self.offboard = OffboardInput()
        self.land_detector = LandDetector(weight)
        self.failure_detector = FailureDetector()
        self.motor_detector = MotorFailureDetector(rotor_speed_max)  # fed by the flight stack (ESC report)
        response = self.failsafe_response = FailsafeResponse(self.events)
        # the failsafe pieces the shell reads (FENCE_STATUS, BATTERY_STATUS, the failsafe flags)
        self.failsafes, self.monitors, self.battery = response.arbiter, response.monitors, response.battery
        self.data_link, self.manual_link, self.geofence = response.data_link, response.manual_link, response.geofence
        self.fence_in_force = FenceInForce(
            params, self.fence, self.status, self.home_position, self.land_detector, self.events
        )
        fence = self.fence_in_force.current
        self.vehicle = VehicleView(self.status, self.home_position, self.land_detector, self.rally, fence)
        self.navigator = Navigator(params, self.events, self.vehicle, self.mission, self.offboard)
        self.monitor_context = MonitorContext(
            params,
            self.status,
            self.home_position,
            self.land_detector,
            self.fence_in_force,
            self.offboard,
            self.navigator,
        )
        self.nav_commands = NavigatorCommands(
            self.vehicle, self.navigator, self.offboard, response, params, self.events, self._enter
        )
        self.plans = PlanBookkeeping(self.mission, self.vehicle, self.navigator, params, self.events, self._enter)

    # ================================================================ queries
    def say(self, severity: int, text: str) -> None:
        self.events.say(severity, text)

    @property
    def home(self) -> Vec3 | None:
        """Home in local NED (:class:`HomePosition`); None until the first estimate."""
        return self.home_position.position

    @property
    def home_yaw(self) -> float:
        return self.home_position.yaw

    @property
    def landed(self) -> LandedState:
        return self.land_detector.state

    @property
    def reference(self) -> ReferenceSample | AttitudeReference | None:
        return self.navigator.reference

    @property
    def yaw(self) -> float:
        e = self.status.estimate
        return euler_from_rot(e.R)[2] if e is not None else 0.0

    def estimate_valid(self) -> bool:
        return self.vehicle.estimate_valid()

    def current_fence(self) -> Fence:
        """The geofence in force: the stored items and GF_* (the zones PX4 leaves out said and left out)."""
        return self.fence_in_force.current()

    def preflight_problems(self) -> list[str]:
        return arming.preflight_problems(self)

    # ================================================================ arming
    def arm(self, force: bool = False) -> CommandResult:
        s = self.status
        if s.armed:
            return ACCEPTED
        if s.terminated:
            return denied("Arming denied: " + arming.TERMINATED)
        if not force:
            problems = self.preflight_problems()
            if problems:
                return denied("Arming denied: " + problems[0])
            if self.landed is not LandedState.ON_GROUND:
                return denied("Arming denied: not landed")
        s.armed = True
        s.armed_time = s.time
        self.land_detector.armed(s.time)
        self.failure_detector.reset()
        self.motor_detector.reset()
        if s.estimate is not None:
            self.home_position.set(s.estimate)  # PX4 moves home to where the vehicle arms
            if s.mode is Mode.TAKEOFF:  # armed in Takeoff mode: take off (PX4)
                self._enter(Mode.TAKEOFF)
            else:  # the mode stays; its reference starts still, where the vehicle stands
                self.navigator.rest(s.estimate)
        self.say(INFO, "Armed" + (" (forced)" if force else ""))
        return ACCEPTED

    def disarm(self, force: bool = False, reason: str = "") -> CommandResult:
        s = self.status
        if not s.armed:
            return ACCEPTED
        if not force and self.landed is not LandedState.ON_GROUND:
            return denied("Disarming denied: not landed")
        s.armed = False
        s.failsafe = None
        self.failsafes.reset()
        self.say(INFO, "Disarmed" + (f" ({reason})" if reason else ""))
        return ACCEPTED

    def terminate(self) -> CommandResult:
        """MAV_CMD_DO_FLIGHTTERMINATION (param1 > 0.5): the motors stop at once, wherever the
        vehicle is, and it falls (PX4's flight termination without a parachute)."""
        if self.status.armed:
            self.say(CRITICAL, FLIGHT_TERMINATION)
            self.disarm(force=True, reason="flight termination")
            self.status.failsafe = "flight termination"
            self.status.terminated = True
        return ACCEPTED

    # ================================================================= modes
    def set_mode(self, mode: Mode) -> CommandResult:
        if mode is self.status.mode and mode is not Mode.TAKEOFF:
            return ACCEPTED
        refusal = entry_refusal(self, mode)
        if refusal is not None:
            return refusal
        self._enter(mode)
        return ACCEPTED

    def _enter(self, mode: Mode) -> None:
        s = self.status
        prev = s.mode
        s.mode = mode
        s.failsafe = None
        self.navigator.activate(mode, s.estimate)
        if prev is not mode:
            self.say(INFO, f"Mode {mode.value}")

    # =============================================================== reports
    def actuator_report(self, t: float, commanded, reported) -> None:
        """The motors' ESC report of one sample (rpm, what the motors were given after any
        failure) beside what the allocator asked: the motor failure detector's input."""
        if self.params.get_int("FD_ACT_EN") == 1:
            self.motor_detector.update(t, commanded, reported, self.params["FD_ACT_MOT_TOUT"] * 1e-3)

    def gcs_heartbeat(self) -> None:
        """A ground station's HEARTBEAT (MAV_TYPE_GCS, on the GCS or API link; the view link's viewer only watches)
        arrived now (plant time)."""
        self.failsafe_response.heard(self.data_link, self.status.time, self.params)

    def battery_report(
        self, voltage: float, current: float, remaining: float | None, consumed: float | None = None
    ) -> None:
        """The battery's voltage (V), current (A, NaN unknown), remaining charge (0..1, None: from the
        voltage) and charge drawn (Ah, None unknown) as its monitor reported them
        (autopilot/commander/battery.py)."""
        s = self.status
        self.failsafe_response.battery_report(voltage, current, remaining, consumed, self.params, s.armed, s.time)

    def new_plant_session(self) -> None:
        """The simulator restarted (its clock began again): the vehicle is somewhere else, standing on the
        ground. Disarmed whatever it was doing; no estimate, no home until the new session gives them."""
        self.disarm(force=True, reason="simulator restarted")
        self.home_position.clear()
        self.status.origin = self.status.estimate = None
        self.land_detector.disarmed()
        self.failure_detector.reset()

    # ================================================================== step
    def observe(self, t: float, e: Estimate | None, origin) -> None:
        """Every sensor sample: the time, the estimate and its origin; home at the first estimate."""
        s = self.status
        s.time = t
        s.estimate = e
        s.origin = origin
        if self.home_position.observe(e):
            self.plans.home_set()
        if not s.armed:
            self.land_detector.disarmed()
            self.navigator.disarmed()

    def step(self, e: Estimate | None, dt: float, thrust: float | None) -> ReferenceSample | AttitudeReference | None:
        """One control step while armed; ``thrust`` is the last commanded thrust (None: none yet).
        Returns the reference to fly, or None: nothing to fly (on the ground, or no estimate:
        the flight stack holds its last command)."""
        t = self.status.time
        if self.motor_detector.failed is not None:  # first: no estimate is needed to stop the motors
            self._apply_failsafe([motor_failure(self.motor_detector.failed)])
            return None
        if e is None:
            self._apply_failsafe([ESTIMATE_LOST])
            return None
        if self.failure_detector.update(t, e.R, e.angular_velocity):
            self._apply_failsafe([ATTITUDE_LOST])
            return None
        response = self.failsafe_response
        if response.due(t, e, self.status.mode):  # the failsafe conditions, looked at only when one could hold
            self._apply_failsafe(response.conditions(self.monitor_context, e, t))
        nav = self.navigator
        ref = nav.step(e, dt)
        if nav.next_mode is not None:
            self._enter(nav.next_mode)
        ld = self.land_detector
        touched_down = ld.update(t, e, ref, nav, thrust)
        if touched_down:
            self.say(INFO, "Landing detected")
        if ld.state is LandedState.ON_GROUND:
            nav.on_ground(e, ld.took_off)
            if self.mission.arm_request is not None:
                self._mission_arming()
            self._auto_disarm(t)
            return None
        if self.mission.arm_request is not None:
            self._mission_arming()
        return ref

    def _apply_failsafe(self, conditions: list[Condition]) -> None:
        """What the failsafe response orders, done: a mode entered, or the motors stopped."""
        order = self.failsafe_response.respond(conditions, self.status.mode)
        if order is None:
            return
        if order.terminate:
            self.disarm(force=True, reason=order.name)
            self.status.terminated = True
        elif order.mode is not None:
            self._enter(order.mode)
        self.status.failsafe = order.name

    def _mission_arming(self) -> None:
        """A COMPONENT_ARM_DISARM mission item reached: arm (already armed: nothing) or disarm, as the command
        would (a disarm in the air is refused unless forced); a refusal is said, the mission goes on."""
        arm, p2 = self.mission.arm_request  # type: ignore[misc]  # called with a request only
        self.mission.arm_request = None
        force = math.isfinite(p2) and int(round(p2)) == arming.FORCE_ARM_MAGIC
        r = self.arm(force) if arm == 1.0 else self.disarm(force, "mission item")
        if not r.ok:
            self.say(WARNING, f"Mission: {r.reason}")

    def _auto_disarm(self, t: float) -> None:
        p = self.params
        ld = self.land_detector
        if ld.took_off:
            delay = p["COM_DISARM_LAND"]
            if delay >= 0.0 and ld.landed_since is not None and t - ld.landed_since >= delay:
                self.disarm(reason="landed")
        else:
            delay = p["COM_DISARM_PRFLT"]
            if delay >= 0.0 and t - self.status.armed_time >= delay and self.status.mode is not Mode.TAKEOFF:
                self.disarm(reason="no takeoff")
