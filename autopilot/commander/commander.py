"""The commander, pure: arming, the mode state machine, home, the land and
failure detectors and failsafe arbitration (PX4's commander).

Commands (arm, set_mode, takeoff, ...) return a :class:`CommandResult` that
the shell turns into a COMMAND_ACK; what the vehicle says goes out through
the event queue. :meth:`Commander.step` runs once per control step with the
estimate the flight stack hands it and returns the reference for the
geometric controller, or None when nothing is to be flown (disarmed, on the
ground, no estimate).
"""

from __future__ import annotations

import math

from trisitl_foundation.rotations import Vec3, euler_from_rot

from autopilot.control.command_limits import MIN_TAKEOFF_HEIGHT, target_refusal
from autopilot.system.command_result import ACCEPTED, CommandResult, Result, denied, rejected
from autopilot.commander import arming, failure_detector
from autopilot.commander.failsafe import Action, Condition, FailsafeArbiter
from autopilot.commander.failure_detector import MOTOR_MESSAGE, FailureDetector, MotorFailureDetector
from autopilot.commander.land_detector import LandDetector
from autopilot.commander.monitors import (
    ACTION_MODES,
    BatteryMonitor,
    DataLinkLoss,
    GeofenceBreach,
    ManualControlLoss,
    default_monitors,
)
from autopilot.commander.mode_rules import entry_refusal
from autopilot.control.controller import AttitudeReference, ReferenceSample
from autopilot.estimation.estimator import Estimate
from autopilot.missions.fence_rally import validate_fence, validate_rally
from autopilot.missions.geofence import Fence
from autopilot.system.events import CRITICAL, HOME_CHANGED, INFO, NOTICE, WARNING, EventQueue, FailsafeEvent
from autopilot.missions.mission import MissionProgress, MissionStore
from autopilot.missions.mission_feasibility import Finding, MissionFeasibility
from autopilot.system.modes import LandedState, Mode
from autopilot.navigator.navigator import Navigator
from autopilot.navigator.offboard import OffboardInput, SetpointFrame
from autopilot.navigator.orbit import OrbitRequest
from autopilot.system.params import ParamStore

ESTIMATE_LOST = Condition(
    "estimate lost", Action.LAND, "Failsafe: state estimate lost, landing", CRITICAL, user_can_override=False
)
ATTITUDE_LOST = Condition(
    "attitude failure", Action.TERMINATE, failure_detector.MESSAGE, CRITICAL, user_can_override=False
)
FLIGHT_TERMINATION = "Flight termination: motors stopped"  # MAV_CMD_DO_FLIGHTTERMINATION
NO_CONDITIONS: tuple = ()


def motor_failure(motor: int) -> Condition:
    return Condition(
        "motor failure", Action.TERMINATE, MOTOR_MESSAGE.format(n=motor), CRITICAL, user_can_override=False
    )


MODE_SEVERITY = {Mode.HOLD: Action.HOLD, Mode.RTL: Action.RTL, Mode.LAND: Action.LAND}


class VehicleView:
    """What the navigator's modes read of the commander, and nothing else: the time, armed and
    landed state, home, the geodetic origin, the estimate, the rally points and the fence in force;
    read-only."""

    __slots__ = ("_c",)

    def __init__(self, commander: "Commander"):
        self._c = commander

    @property
    def time(self) -> float:
        return self._c.time

    @property
    def armed(self) -> bool:
        return self._c.armed

    @property
    def landed(self) -> LandedState:
        return self._c.landed

    @property
    def rally(self) -> MissionStore:
        return self._c.rally

    def current_fence(self) -> Fence:
        """The geofence in force (the zones PX4 leaves out left out)."""
        return self._c.geofence.current_fence(self._c)

    @property
    def home(self) -> Vec3 | None:
        return self._c.home

    @property
    def origin(self):
        return self._c.origin

    @property
    def estimate(self) -> Estimate | None:
        return self._c.estimate


class Commander:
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
        self.mission = MissionProgress(mission_store or MissionStore(), self.events)
        self.fence = fence_store or MissionStore(validate=validate_fence)  # the geofence's items
        self.rally = rally_store or MissionStore(validate=validate_rally)  # RTL's safe points
        self.offboard = OffboardInput()
        self.navigator = Navigator(params, self.events, VehicleView(self), self.mission, self.offboard)
        self.land_detector = LandDetector(weight)
        self.failure_detector = FailureDetector()
        self.motor_detector = MotorFailureDetector(rotor_speed_max)  # fed by the flight stack (ESC report)
        self.failsafes = FailsafeArbiter()
        self.monitors = default_monitors()  # autopilot/commander/monitors.py: one per condition
        self.data_link = next(m for m in self.monitors if isinstance(m, DataLinkLoss))
        self.manual_link = next(m for m in self.monitors if isinstance(m, ManualControlLoss))
        self.battery = next(m for m in self.monitors if isinstance(m, BatteryMonitor)).estimate
        self.geofence = next(m for m in self.monitors if isinstance(m, GeofenceBreach))
        self.feasibility = (
            MissionFeasibility()
        )  # PX4's mission feasibility check (autopilot/missions/mission_feasibility.py)
        self._deadline = -math.inf  # the earliest plant time a timed monitor could see its condition (-inf: ask now)
        self.armed = False
        # the flight was terminated (DO_FLIGHTTERMINATION or a failsafe's): irreversible until the autopilot restarts
        # (MAVLink's "until it has been power-cycled"); arming, forced or not, is refused
        self.terminated = False
        self.mode = Mode.HOLD
        self.home: Vec3 | None = None  # local NED of home
        self.home_yaw = 0.0
        self.origin: tuple[float, float, float] | None = None  # lat, lon, alt of local NED (0, 0, 0)
        self.time = 0.0
        self.estimate: Estimate | None = None
        self.failsafe: str | None = None  # the failsafe in effect, by name
        self.sensor_link_problem: str | None = (
            None  # why no sensor data arrives (the plant link's word), a pre-arm problem
        )
        self._armed_t = 0.0

    # ================================================================ queries
    def say(self, severity: int, text: str) -> None:
        self.events.say(severity, text)

    @property
    def landed(self) -> LandedState:
        return self.land_detector.state

    @property
    def reference(self) -> ReferenceSample | AttitudeReference | None:
        return self.navigator.reference

    @property
    def yaw(self) -> float:
        return euler_from_rot(self.estimate.R)[2] if self.estimate is not None else 0.0

    def estimate_valid(self) -> bool:
        return self.estimate is not None and self.estimate.horizontal_valid

    def preflight_problems(self) -> list[str]:
        return arming.preflight_problems(self)

    def mission_state(self) -> str:
        m = self.mission
        if not m.store.items:
            return "none"
        if m.finished:
            return "complete"
        if self.mode is Mode.MISSION:
            return "active"
        return "paused" if m.started else "not_started"

    # =============================================================== commands
    def arm(self, force: bool = False) -> CommandResult:
        if self.armed:
            return ACCEPTED
        if self.terminated:
            return denied("Arming denied: " + arming.TERMINATED)
        if not force:
            problems = self.preflight_problems()
            if problems:
                return denied("Arming denied: " + problems[0])
            if self.landed is not LandedState.ON_GROUND:
                return denied("Arming denied: not landed")
        self.armed = True
        self._armed_t = self.time
        self.land_detector.armed(self.time)
        self.failure_detector.reset()
        self.motor_detector.reset()
        if self.estimate is not None:
            self._set_home(self.estimate)  # PX4 moves home to where the vehicle arms
            if self.mode is Mode.TAKEOFF:  # armed in Takeoff mode: take off (PX4)
                self._enter(Mode.TAKEOFF)
            else:  # the mode stays; its reference starts still, where the vehicle stands
                self.navigator.start_from_vehicle(self.estimate)
                self.navigator.active.rest(self.estimate)
        self.say(INFO, "Armed" + (" (forced)" if force else ""))
        return ACCEPTED

    def disarm(self, force: bool = False, reason: str = "") -> CommandResult:
        if not self.armed:
            return ACCEPTED
        if not force and self.landed is not LandedState.ON_GROUND:
            return denied("Disarming denied: not landed")
        self.armed = False
        self.failsafe = None
        self.failsafes.reset()
        self.say(INFO, "Disarmed" + (f" ({reason})" if reason else ""))
        return ACCEPTED

    def terminate(self) -> CommandResult:
        """MAV_CMD_DO_FLIGHTTERMINATION (param1 > 0.5): the motors stop at once, wherever the
        vehicle is, and it falls (PX4's flight termination without a parachute)."""
        if self.armed:
            self.say(CRITICAL, FLIGHT_TERMINATION)
            self.disarm(force=True, reason="flight termination")
            self.failsafe = "flight termination"
            self.terminated = True
        return ACCEPTED

    def actuator_report(self, t: float, commanded, reported) -> None:
        """The motors' ESC report of one sample (rpm, what the motors were given after any
        failure) beside what the allocator asked: the motor failure detector's input."""
        if self.params.get_int("FD_ACT_EN") == 1:
            self.motor_detector.update(t, commanded, reported, self.params["FD_ACT_MOT_TOUT"] * 1e-3)

    def set_mode(self, mode: Mode) -> CommandResult:
        if mode is self.mode and mode is not Mode.TAKEOFF:
            return ACCEPTED
        refusal = entry_refusal(self, mode)
        if refusal is not None:
            return refusal
        self._enter(mode)
        return ACCEPTED

    def takeoff(self, altitude_amsl: float | None = None) -> CommandResult:
        if not self.armed:
            return denied("Takeoff denied: arm first")
        if not self.estimate_valid():
            return rejected("Takeoff denied: no position estimate")
        if altitude_amsl is not None and not math.isfinite(altitude_amsl):
            altitude_amsl = None  # NaN: the default height, MIS_TAKEOFF_ALT
        if altitude_amsl is not None and self.origin is not None and self.home is not None:
            target = (self.home[0], self.home[1], -(altitude_amsl - self.origin[2]))
            height = self.home[2] - target[2]
            if height < MIN_TAKEOFF_HEIGHT:
                # not above home (a client that sent a relative altitude, 0, ...): PX4 takes off to its
                # minimum takeoff altitude instead; so does this vehicle, and says so
                self.say(
                    NOTICE,
                    f"Takeoff: {altitude_amsl:.1f} m AMSL is {-height:.1f} m below home; taking off to MIS_TAKEOFF_ALT",
                )
                altitude_amsl = None
            else:
                bad = target_refusal("Takeoff denied", target, self.home, MIN_TAKEOFF_HEIGHT)
                if bad is not None:
                    return denied(bad)
        self.navigator.takeoff_altitude_amsl = altitude_amsl
        self._enter(Mode.TAKEOFF)
        return ACCEPTED

    def land(self) -> CommandResult:
        if self.estimate is None:  # attitude and height suffice: landing is what a lost position calls for
            return rejected("Land denied: no position estimate")
        self._enter(Mode.LAND)
        return ACCEPTED

    def reposition(self, target: Vec3 | None, yaw: float | None, speed: float | None) -> CommandResult:
        """Goto (DO_REPOSITION): fly to ``target`` (local NED; None keeps position) in Hold."""
        if self.estimate is None:
            return rejected("Reposition denied: no position estimate")
        if target is not None:
            bad = target_refusal("Reposition denied", target, self.home if self.home is not None else (0.0, 0.0, 0.0))
            if bad is not None:
                return denied(bad)
        if not self.armed or self.landed is LandedState.ON_GROUND:
            return rejected("Reposition denied: not flying")
        if target is not None:  # PX4 refuses a goto outside the geofence; here its path too
            bad = self.geofence.path_refusal(
                self, "Reposition denied", [("here", self.estimate.position), ("the target", target)]
            )
            if bad is not None:
                return denied(bad)
        self._enter(Mode.HOLD)
        self.navigator.goto(target, yaw, speed)
        return ACCEPTED

    def orbit(self, request: OrbitRequest) -> CommandResult:
        """DO_ORBIT: enter Orbit, or change the orbit flown (``autopilot/navigator/orbit.py``)."""
        if not self.estimate_valid():
            return rejected("Orbit denied: no position estimate")
        if not self.armed or self.landed is LandedState.ON_GROUND:
            return rejected("Orbit denied: not flying")
        nav = self.navigator
        r = nav.orbit_check(request, self.estimate, self.home, self.mode is Mode.ORBIT)  # type: ignore[arg-type]  # estimate_valid() above
        if not r.ok:
            return r
        if self.mode is Mode.ORBIT:
            nav.orbit_take(self.estimate)  # type: ignore[arg-type]  # (as above)
        else:
            self._enter(Mode.ORBIT)
        return r

    def follow_target(self, position: Vec3, velocity: Vec3 | None) -> None:
        """One FOLLOW_TARGET (local NED): the target Follow-me follows (``autopilot/navigator/follow.py``)."""
        self.navigator.follow_target(self.time, position, velocity)

    def change_speed(self, speed: float) -> CommandResult:
        """DO_CHANGE_SPEED, as PX4's navigator takes it: the horizontal speed of goto (Hold), return
        (RTL) and mission legs from now on, the leg flown now included, until the mode changes (a
        mission keeps it, as its own DO_CHANGE_SPEED items); -1 or 0 restores MPC_XY_CRUISE. Orbit
        and Follow-me keep their own speed, as PX4's (accepted, with a note)."""
        if not math.isfinite(speed) or speed > 20.0:
            return denied("Change speed: speed invalid")
        nav = self.navigator
        nav.cruise_speed = speed if speed > 0.0 else None
        note = nav.active.cruise_changed()
        return CommandResult(Result.ACCEPTED, note) if note else ACCEPTED

    def offboard_setpoint(
        self,
        frame: SetpointFrame,
        position: Vec3 | None,
        velocity: Vec3 | None,
        acceleration: Vec3 | None,
        yaw: float | None,
        yaw_rate: float | None,
    ) -> CommandResult:
        """Take one offboard setpoint (already split by type_mask). Bad ones are refused and change nothing."""
        return self.offboard.accept(self.time, self.estimate, frame, position, velocity, acceleration, yaw, yaw_rate)

    def offboard_attitude(
        self, q, body_rates: Vec3 | None, yaw_rate: float | None, thrust: float | None
    ) -> CommandResult:
        """Take one attitude or body-rate setpoint (SET_ATTITUDE_TARGET, already split by type_mask).
        Bad ones are refused and change nothing."""
        return self.offboard.accept_attitude(self.time, q, body_rates, yaw_rate, thrust)

    def manual_control(self, x: float, y: float, z: float, r: float) -> CommandResult:
        """One MANUAL_CONTROL in PX4's scaling (:class:`autopilot.system.manual_input.ManualInput`)."""
        result = self.navigator.manual.accept(self.time, x, y, z, r)
        if result.ok:
            self._heard(self.manual_link)
        return result

    def gcs_heartbeat(self) -> None:
        """A ground station's HEARTBEAT (MAV_TYPE_GCS, on any link) arrived now (plant time)."""
        self._heard(self.data_link)

    def battery_report(
        self, voltage: float, current: float, remaining: float | None, consumed: float | None = None
    ) -> None:
        """The battery's voltage (V), current (A, NaN unknown), remaining charge (0..1, None: from the
        voltage) and charge drawn (Ah, None unknown) as its monitor reported them
        (autopilot/commander/battery.py)."""
        self.battery.update(voltage, current, remaining, self.params, self.armed, consumed, self.time)
        self._deadline = min(m.deadline for m in self.monitors)

    def _heard(self, link) -> None:
        link.heard(self.time, self.params)
        self._deadline = min(m.deadline for m in self.monitors)

    # ---------------------------------------------------------------- mission
    def mission_findings(self) -> list[Finding]:
        """PX4's feasibility findings on the stored mission with this home, fence and MIS_DIST_1WP,
        checked again (and said) when one of them changed."""
        return self.feasibility.update(
            self.mission.store.items,
            self.origin,
            self.home,
            self.geofence.current_fence(self),
            self.params["MIS_DIST_1WP"],
            lambda text: self.say(CRITICAL, text),
        )

    def mission_replaced(self) -> None:
        """A new mission was accepted: start it afresh; leave mission mode if flying it. PX4 checks its
        feasibility now (it is stored whatever the check finds; Mission mode is refused if infeasible)."""
        self.mission_findings()
        self.mission.restart()
        self.navigator.mission_replaced()
        if self.mode is Mode.MISSION:
            self.say(WARNING, "Mission changed in flight: holding")
            self._enter(Mode.HOLD)

    def fence_replaced(self) -> None:
        """A new fence was accepted: built now (the zones PX4 leaves out said), the mission checked against
        it (PX4 checks the mission again when the geofence changed)."""
        self.mission_findings()

    def set_mission_current(self, seq: int) -> CommandResult:
        if not self.mission.set_current(seq):
            return denied(f"Mission: no item {seq}")
        if self.mode is Mode.MISSION and self.estimate is not None:
            self.navigator.mission_jump_to(seq, self.estimate)
        return ACCEPTED

    # ============================================================ mode entry
    def _enter(self, mode: Mode) -> None:
        prev = self.mode
        self.mode = mode
        self.failsafe = None
        self.navigator.activate(mode, self.estimate)
        if prev is not mode:
            self.say(INFO, f"Mode {mode.value}")

    def new_plant_session(self) -> None:
        """The simulator restarted (its clock began again): the vehicle is somewhere else, standing on the
        ground. Disarmed whatever it was doing; no estimate, no home until the new session gives them."""
        self.disarm(force=True, reason="simulator restarted")
        self.home = self.origin = self.estimate = None
        self.land_detector.disarmed()
        self.failure_detector.reset()

    def _set_home(self, e: Estimate) -> None:
        self.home = e.position
        self.home_yaw = euler_from_rot(e.R)[2]
        self.events.put(HOME_CHANGED)

    # ================================================================== step
    def observe(self, t: float, e: Estimate | None, origin) -> None:
        """Every sensor sample: the time, the estimate and its origin; home at the first estimate."""
        self.time = t
        self.estimate = e
        self.origin = origin
        if e is not None and self.home is None:
            self._set_home(e)
            self.say(INFO, "Home position set")
            if self.mission.store.items:  # PX4 checks a mission stored without a home once it has one
                self.mission_findings()
        if not self.armed:
            self.land_detector.disarmed()
            self.navigator.disarmed()

    def step(self, e: Estimate | None, dt: float, thrust: float | None) -> ReferenceSample | AttitudeReference | None:
        """One control step while armed; ``thrust`` is the last commanded thrust (None: none yet).
        Returns the reference to fly, or None: nothing to fly (on the ground, or no estimate:
        the flight stack holds its last command)."""
        t = self.time
        if self.motor_detector.failed is not None:  # first: no estimate is needed to stop the motors
            self._apply_failsafe([motor_failure(self.motor_detector.failed)])
            return None
        if e is None:
            self._apply_failsafe([ESTIMATE_LOST])
            return None
        if self.failure_detector.update(t, e.R, e.angular_velocity):
            self._apply_failsafe([ATTITUDE_LOST])
            return None
        # the failsafe conditions, looked at only when one could hold (the per-sample path)
        if t > self._deadline or not e.horizontal_valid or self.mode is Mode.OFFBOARD or self.failsafes.active:
            self._apply_failsafe(self._conditions(e))
        nav = self.navigator
        ref = nav.step(e, dt)
        if nav.active.next_mode is not None:
            self._enter(nav.active.next_mode)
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

    def _mission_arming(self) -> None:
        """A COMPONENT_ARM_DISARM mission item reached: arm (already armed: nothing) or disarm, as the command
        would (a disarm in the air is refused unless forced); a refusal is said, the mission goes on."""
        arm, p2 = self.mission.arm_request  # type: ignore[misc]  # called with a request only
        self.mission.arm_request = None
        force = math.isfinite(p2) and int(round(p2)) == arming.FORCE_ARM_MAGIC
        r = self.arm(force) if arm == 1.0 else self.disarm(force, "mission item")
        if not r.ok:
            self.say(WARNING, f"Mission: {r.reason}")

    def _conditions(self, e: Estimate) -> list[Condition]:
        """The failsafe conditions that hold now (an empty tuple, not a new list, when none do)."""
        t = self.time
        conditions: list[Condition] = NO_CONDITIONS  # type: ignore[assignment]  # () stands for the empty list (no new one)
        for m in self.monitors:
            c = m.check(self, e, t)
            if c is not None:
                conditions = [c] if conditions is NO_CONDITIONS else conditions + [c]
        self._deadline = min(m.deadline for m in self.monitors)
        return conditions

    def _apply_failsafe(self, conditions: list[Condition]) -> None:
        arbiter = self.failsafes
        c = arbiter.update(conditions, lambda action: self.mode is ACTION_MODES.get(action))
        for gone in arbiter.cleared:  # the mode a failsafe chose stays until the user picks another (PX4)
            self._failsafe_event("cleared", gone)
            if gone.cleared_message:
                self.say(INFO, gone.cleared_message)
        for new in arbiter.appeared:
            self._failsafe_event("appeared", new)
            if new.appeared_message:
                self.say(new.severity, new.appeared_message)
        if c is None:
            return
        self._failsafe_event("acted", c)
        if c.action is Action.WARN:  # said whatever the mode
            self.say(c.severity, c.message)
            return
        if (
            c.user_can_override
            and c.action is not Action.TERMINATE
            and MODE_SEVERITY.get(self.mode, Action.NONE) >= c.action
            and not (c.action is Action.HOLD and self.mode is Mode.HOLD)
        ):  # already as safe (Land for a Return)
            self.say(c.severity, f"Failsafe: {c.name}, staying in {self.mode.value}")
            self.failsafe = c.name
            return
        self.say(c.severity, c.message)
        if c.action is Action.TERMINATE:  # motors stopped: the flight is over
            self.disarm(force=True, reason=c.name)
            self.terminated = True
        else:  # Hold in Hold enters it afresh: a goto under way brakes and holds
            self._enter(ACTION_MODES[c.action])
        self.failsafe = c.name

    def _failsafe_event(self, kind: str, c: Condition) -> None:
        self.events.put(FailsafeEvent(kind, c.name, c.action.name))

    def _auto_disarm(self, t: float) -> None:
        p = self.params
        ld = self.land_detector
        if ld.took_off:
            delay = p["COM_DISARM_LAND"]
            if delay >= 0.0 and ld.landed_since is not None and t - ld.landed_since >= delay:
                self.disarm(reason="landed")
        else:
            delay = p["COM_DISARM_PRFLT"]
            if delay >= 0.0 and t - self._armed_t >= delay and self.mode is not Mode.TAKEOFF:
                self.disarm(reason="no takeoff")
