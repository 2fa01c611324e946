"""The vehicle's brain, pure: commander (arming, modes, landed state, failsafes),
navigator (the reference of each mode) and the geometric controller.

No sockets, files or clocks: the shell feeds it sensor data with the plant's
time and calls :meth:`FlightController.step` on every HIL_SENSOR; commands
return a :class:`CommandResult` that the shell turns into a COMMAND_ACK.
Human-readable events (STATUSTEXT) queue in ``events``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from trisitl.foundation.airframe import Airframe
from trisitl.foundation.rotations import Vec3, euler_from_rot

from autopilot.allocation import ActuatorLimits
from autopilot.controller import ControlOutput, Gains, GeometricController, ReferenceSample, ResolverConfig
from autopilot.estimator import Estimate, Estimator
from autopilot.mission import (
    NAV_WAYPOINT as NAV_WAYPOINT_CMD,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    LinearLeg,
    MissionRunner,
    MissionStore,
    SmoothLeg,
)
from autopilot.modes import LandedState, Mode
from autopilot.params import ParamStore
from autopilot.setpoint_shaper import SetpointShaper

# STATUSTEXT severities (MAV_SEVERITY)
EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO, DEBUG = range(8)

FORCE_ARM_MAGIC = 21196
MAX_SETPOINT_DISTANCE = 10_000.0  # m from the origin
MAX_SETPOINT_SPEED = 20.0  # m/s
MAX_SETPOINT_ACCEL = 20.0  # m/s^2
YAW_RATE_MAX = math.radians(45.0)  # rad/s, shaped yaw (PX4 MPC_YAWRAUTO_MAX)
LAND_REF_BELOW = 0.5  # m: how far a landing reference may run below the vehicle
FAILURE_TILT_COS = math.cos(math.radians(60.0))
FAILURE_TILT_TIME = 0.5  # s
FAILURE_RATE = 15.0  # rad/s (860 deg/s): no controlled flight of this vehicle turns that fast


class Result(enum.Enum):
    ACCEPTED = "accepted"
    TEMPORARILY_REJECTED = "temporarily_rejected"
    DENIED = "denied"
    UNSUPPORTED = "unsupported"
    FAILED = "failed"


@dataclass(frozen=True)
class CommandResult:
    result: Result
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.result is Result.ACCEPTED


ACCEPTED = CommandResult(Result.ACCEPTED)


class SetpointFrame(enum.Enum):
    LOCAL_NED = 1
    LOCAL_OFFSET_NED = 7
    BODY_NED = 8
    BODY_OFFSET_NED = 9


@dataclass(frozen=True)
class OffboardSetpoint:
    """What the offboard stream asks for, in local NED; None = not given."""

    position: Vec3 | None = None
    velocity: Vec3 | None = None
    acceleration: Vec3 | None = None
    yaw: float | None = None
    yaw_rate: float | None = None


@dataclass(frozen=True)
class ActuatorOutputs:
    rotor_speeds: tuple[float, float, float]  # rpm
    servo_angle: float  # rad
    armed: bool


STOPPED = ActuatorOutputs((0.0, 0.0, 0.0), 0.0, False)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class FlightController:
    def __init__(self, airframe: Airframe, params: ParamStore, estimator: Estimator,
                 mission_store: MissionStore | None = None):
        self.af = airframe
        self.mission = MissionRunner(mission_store or MissionStore())
        self.params = params
        self.estimator = estimator
        self.events: list[tuple[int, str]] = []
        self.armed = False
        self.mode = Mode.HOLD
        self.landed = LandedState.ON_GROUND
        self.home: Vec3 | None = None  # local NED of home
        self.home_yaw = 0.0
        self.time = 0.0
        self.estimate: Estimate | None = None
        self.output = STOPPED
        self.control: ControlOutput | None = None
        self.reference: ReferenceSample | None = None
        self.failsafe: str | None = None
        self.home_changed = False
        self._controller: GeometricController | None = None
        self._next_control = -math.inf
        self._last_control_t: float | None = None
        self._shaper = SetpointShaper(1, 1, 1, 1, 1)
        self._yaw_target = 0.0
        self._yaw_ref = 0.0
        self._speed: float | None = None
        self._offboard: OffboardSetpoint | None = None
        self._offboard_t = -math.inf
        self._offboard_ref: ReferenceSample | None = None
        self._rtl_phase = ""
        self._mission_v_prev: Vec3 = (0.0, 0.0, 0.0)
        self._tilt_since: float | None = None
        self._takeoff_alt_amsl: float | None = None
        self._liftoff_z = 0.0
        self._armed_t = 0.0
        self._took_off = False
        self._landed_since: float | None = None
        self._ground_contact_since: float | None = None
        self.apply_params()

    # =============================================================== settings
    def apply_params(self) -> None:
        """(Re)build the controller from the parameters, keeping the integrator."""
        p = self.params
        gains = Gains(k_x=p["TRI_KX"], k_v=p["TRI_KV"], k_i=p["TRI_KI"], k_R=p["TRI_KR"], k_Omega=p["TRI_KOMEGA"],
                      chi_max=p["TRI_CHI_MAX"], rates_tau=p["TRI_RATES_TAU"])
        resolver = ResolverConfig(kind="newton" if p.get_int("TRI_RESOLVER") == 1 else "closed_form",
                                  exact_model=p.get_int("TRI_ALLOC_MODEL") == 0,
                                  max_iterations=p.get_int("TRI_NR_ITER"))
        old = self._controller
        self._controller = GeometricController(self.af, gains, resolver, ActuatorLimits.from_airframe(self.af))
        if old is not None:
            self._controller.position.chi = old.position.chi
        self.control_period = 1.0 / p["TRI_CTRL_RATE"]
        self._shaper.set_limits(p["MPC_XY_VEL_MAX"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"],
                                p["MPC_ACC_HOR"], p["MPC_ACC_VERT"])

    def say(self, severity: int, text: str) -> None:
        self.events.append((severity, text))

    # ================================================================ queries
    @property
    def yaw(self) -> float:
        return euler_from_rot(self.estimate.R)[2] if self.estimate is not None else 0.0

    def estimate_valid(self) -> bool:
        return self.estimate is not None and self.estimate.horizontal_valid

    def preflight_problems(self) -> list[str]:
        problems = []
        if not self.estimate_valid():
            problems.append("no valid state estimate")
        if self.home is None:
            problems.append("home position not set")
        gc = self.params.gain_check()
        if not gc.ok:
            problems.append(f"gains fail the gain check: {gc.reason}")
        return problems

    # =============================================================== commands
    def arm(self, force: bool = False) -> CommandResult:
        if self.armed:
            return ACCEPTED
        if not force:
            problems = self.preflight_problems()
            if problems:
                return CommandResult(Result.DENIED, "Arming denied: " + problems[0])
            if self.landed is not LandedState.ON_GROUND:
                return CommandResult(Result.DENIED, "Arming denied: not landed")
        self.armed = True
        self._armed_t = self.time
        self._took_off = False
        self._landed_since = self.time
        if self.estimate is not None:
            self._set_home(self.estimate)  # PX4 moves home to where the vehicle arms
        self._controller.reset()
        if self.estimate is not None:
            self._hold_here(self.estimate)
            if self.mode is Mode.TAKEOFF:  # armed in Takeoff mode: take off (PX4)
                self._enter(Mode.TAKEOFF)
        self.say(INFO, "Armed" + (" (forced)" if force else ""))
        return ACCEPTED

    def disarm(self, force: bool = False, reason: str = "") -> CommandResult:
        if not self.armed:
            return ACCEPTED
        if not force and self.landed not in (LandedState.ON_GROUND,):
            return CommandResult(Result.DENIED, "Disarming denied: not landed")
        self.armed = False
        self.output = STOPPED
        self.failsafe = None
        self.say(INFO, "Disarmed" + (f" ({reason})" if reason else ""))
        return ACCEPTED

    def set_mode(self, mode: Mode) -> CommandResult:
        if mode is self.mode and mode is not Mode.TAKEOFF:
            return ACCEPTED
        if mode is Mode.MISSION:
            if not self.mission.store.items:
                return CommandResult(Result.DENIED, "Mission denied: no mission loaded")
            if self.armed and self.landed is LandedState.ON_GROUND:
                item = self.mission.item
                if item is None or item.command != NAV_TAKEOFF:
                    return CommandResult(Result.DENIED, "Mission denied: on the ground, current item is not a takeoff")
        if mode is Mode.MISSION and not self.estimate_valid():
            return CommandResult(Result.TEMPORARILY_REJECTED, "Mission denied: no position estimate")
        if mode is Mode.OFFBOARD and not self._offboard_fresh():
            return CommandResult(Result.DENIED, "Offboard denied: no setpoint stream")
        if mode in (Mode.POSCTL, Mode.HOLD, Mode.RTL, Mode.TAKEOFF, Mode.OFFBOARD) and not self.estimate_valid():
            return CommandResult(Result.TEMPORARILY_REJECTED, f"{mode.value} denied: no position estimate")
        if mode is Mode.RTL and self.home is None:
            return CommandResult(Result.TEMPORARILY_REJECTED, "Return denied: no home position")
        self._enter(mode)
        return ACCEPTED

    def takeoff(self, altitude_amsl: float | None = None) -> CommandResult:
        if not self.armed:
            return CommandResult(Result.DENIED, "Takeoff denied: arm first")
        if not self.estimate_valid():
            return CommandResult(Result.TEMPORARILY_REJECTED, "Takeoff denied: no position estimate")
        if altitude_amsl is not None and not math.isfinite(altitude_amsl):
            altitude_amsl = None
        self._takeoff_alt_amsl = altitude_amsl
        self._enter(Mode.TAKEOFF)
        return ACCEPTED

    def land(self) -> CommandResult:
        if self.estimate is None:  # attitude and height suffice: landing is what a lost position calls for
            return CommandResult(Result.TEMPORARILY_REJECTED, "Land denied: no position estimate")
        self._enter(Mode.LAND)
        return ACCEPTED

    def reposition(self, target: Vec3 | None, yaw: float | None, speed: float | None) -> CommandResult:
        """Goto (DO_REPOSITION): fly to ``target`` (local NED; None keeps position) in Hold."""
        e = self.estimate
        if e is None:
            return CommandResult(Result.TEMPORARILY_REJECTED, "Reposition denied: no position estimate")
        if target is not None:
            if not all(math.isfinite(c) for c in target) or math.sqrt(sum(c * c for c in target)) > MAX_SETPOINT_DISTANCE:
                return CommandResult(Result.DENIED, "Reposition denied: target invalid or too far")
        if not self.armed or self.landed is LandedState.ON_GROUND:
            return CommandResult(Result.TEMPORARILY_REJECTED, "Reposition denied: not flying")
        self._enter(Mode.HOLD)
        if target is not None:
            self._shaper.target = tuple(target)
        if yaw is not None and math.isfinite(yaw):
            self._yaw_target = _wrap(yaw)
        self._speed = speed if speed is not None and math.isfinite(speed) and speed > 0 else self.params["MPC_XY_CRUISE"]
        return ACCEPTED

    def change_speed(self, speed: float) -> CommandResult:
        """DO_CHANGE_SPEED: the speed of goto / return legs; -1 or 0 restores the default."""
        if not math.isfinite(speed) or speed > 20.0:
            return CommandResult(Result.DENIED, "Change speed: speed invalid")
        if speed <= 0.0:
            self._speed = None if self.mode is not Mode.HOLD else self.params["MPC_XY_CRUISE"]
        else:
            self._speed = speed
        return ACCEPTED

    # ---------------------------------------------------------------- mission
    def mission_replaced(self) -> None:
        """A new mission was accepted: start it afresh; leave mission mode if flying it."""
        self.mission.restart()
        if self.mode is Mode.MISSION:
            self.say(WARNING, "Mission changed in flight: holding")
            self._enter(Mode.HOLD)

    def set_mission_current(self, seq: int) -> CommandResult:
        if not self.mission.set_current(seq):
            return CommandResult(Result.DENIED, f"Mission: no item {seq}")
        if self.mode is Mode.MISSION and self.estimate is not None:
            self.mission.goto(seq)
            self._shaper_from_vehicle(self.estimate)
            self._mission_v_prev = self._shaper.v
        return ACCEPTED

    def mission_state(self) -> str:
        m = self.mission
        if not m.store.items:
            return "none"
        if m.finished:
            return "complete"
        if self.mode is Mode.MISSION:
            return "active"
        return "paused" if m.store.current > 0 or m.reached else "not_started"

    def offboard_setpoint(self, frame: SetpointFrame, position: Vec3 | None, velocity: Vec3 | None,
                          acceleration: Vec3 | None, yaw: float | None, yaw_rate: float | None) -> CommandResult:
        """Take one offboard setpoint (already split by type_mask). Bad ones are refused and change nothing."""
        fields = [v for v in (position, velocity, acceleration) if v is not None]
        values = [c for v in fields for c in v] + [v for v in (yaw, yaw_rate) if v is not None]
        if not fields and yaw is None and yaw_rate is None:
            return CommandResult(Result.DENIED, "Offboard setpoint ignored: nothing set")
        if not all(math.isfinite(c) for c in values):
            return CommandResult(Result.DENIED, "Offboard setpoint ignored: not finite")
        if velocity is not None and math.sqrt(sum(c * c for c in velocity)) > MAX_SETPOINT_SPEED:
            return CommandResult(Result.DENIED, "Offboard setpoint ignored: speed out of range")
        if acceleration is not None and math.sqrt(sum(c * c for c in acceleration)) > MAX_SETPOINT_ACCEL:
            return CommandResult(Result.DENIED, "Offboard setpoint ignored: accel out of range")
        if yaw_rate is not None and abs(yaw_rate) > math.radians(360.0):
            return CommandResult(Result.DENIED, "Offboard setpoint ignored: yaw rate out of range")
        e = self.estimate
        if frame in (SetpointFrame.LOCAL_OFFSET_NED, SetpointFrame.BODY_NED, SetpointFrame.BODY_OFFSET_NED) and e is None:
            return CommandResult(Result.TEMPORARILY_REJECTED, "Offboard setpoint ignored: no estimate")
        if frame in (SetpointFrame.BODY_NED, SetpointFrame.BODY_OFFSET_NED):
            c, s = math.cos(self.yaw), math.sin(self.yaw)

            def rot(v):
                return None if v is None else (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])

            velocity, acceleration = rot(velocity), rot(acceleration)
            if position is not None and frame is SetpointFrame.BODY_OFFSET_NED:
                position = rot(position)
        if position is not None and frame in (SetpointFrame.LOCAL_OFFSET_NED, SetpointFrame.BODY_OFFSET_NED):
            position = (e.position[0] + position[0], e.position[1] + position[1], e.position[2] + position[2])
        if position is not None and math.sqrt(sum(c * c for c in position)) > MAX_SETPOINT_DISTANCE:
            return CommandResult(Result.DENIED, "Offboard setpoint ignored: position out of range")
        if yaw is not None and frame is SetpointFrame.BODY_OFFSET_NED:
            yaw = self.yaw + yaw
        self._offboard = OffboardSetpoint(position, velocity, acceleration,
                                          None if yaw is None else _wrap(yaw), yaw_rate)
        self._offboard_t = self.time
        return ACCEPTED

    # ============================================================ mode entry
    def _enter(self, mode: Mode) -> None:
        e = self.estimate
        prev = self.mode
        self.mode = mode
        self.failsafe = None
        self._speed = None
        if e is None:
            return
        if mode in (Mode.HOLD, Mode.POSCTL):
            self._hold_here(e)
        elif mode is Mode.TAKEOFF:
            self._shaper_from_vehicle(e)
            alt = self._takeoff_alt_amsl
            base = self.home[2] if self.home is not None else e.position[2]
            z = min(e.position[2], base - self.params["MIS_TAKEOFF_ALT"])  # MIS_TAKEOFF_ALT above home
            if alt is not None and self.estimator.origin is not None:
                z = -(alt - self.estimator.origin[2])
            self._shaper.target = (e.position[0], e.position[1], z)
            self._speed = self.params["MPC_TKO_SPEED"]
            self._takeoff_alt_amsl = None
            self.say(INFO, f"Takeoff to {-z:.1f} m above the origin")
        elif mode is Mode.LAND:
            self._shaper_from_vehicle(e)
            self._shaper.target = (e.position[0], e.position[1], e.position[2] + 1e4)
            self._speed = self.params["MPC_LAND_SPEED"]
            if self.landed is not LandedState.ON_GROUND:
                self.say(INFO, "Landing")
        elif mode is Mode.RTL:
            self._shaper_from_vehicle(e)
            self._rtl_phase = "climb"
            z_rtl = self.home[2] - self.params["RTL_RETURN_ALT"]
            self._shaper.target = (e.position[0], e.position[1], min(e.position[2], z_rtl))
            self.say(INFO, "Returning to launch")
        elif mode is Mode.OFFBOARD:
            self._shaper_from_vehicle(e)
        elif mode is Mode.MISSION:
            self._shaper_from_vehicle(e)
            m = self.mission
            if m.finished:  # a finished mission restarts from its first item
                m.restart()
                m.goto(0)
            else:
                m.reset_leg()
                m.goto(m.store.current)
            self._mission_v_prev = self._shaper.v
            self.say(INFO, f"Mission: item {m.store.current} {m.item.name if m.item else ''}")
        if prev is not mode:
            self.say(INFO, f"Mode {mode.value}")

    def _shaper_from_vehicle(self, e: Estimate) -> None:
        ref = self.reference
        if ref is not None and self.armed and self.landed is not LandedState.ON_GROUND:
            self._shaper.reset(ref.position, ref.velocity)  # continue from the reference: no bump
        else:
            self._shaper.reset(e.position, (0.0, 0.0, 0.0) if self.landed is LandedState.ON_GROUND else e.velocity)
        self._yaw_target = self._yaw_ref = self.yaw

    def _hold_here(self, e: Estimate) -> None:
        """Hold where the vehicle would stop."""
        self._shaper_from_vehicle(e)
        p, v = self._shaper.p, self._shaper.v
        a = max(0.5, min(self.params["MPC_ACC_HOR"], self.params["MPC_ACC_VERT"]))
        sp = math.sqrt(sum(c * c for c in v))
        stop = (p[0] + v[0] * sp / (2 * a), p[1] + v[1] * sp / (2 * a), p[2] + v[2] * sp / (2 * a))
        self._shaper.target = stop

    def _set_home(self, e: Estimate) -> None:
        self.home = e.position
        self.home_yaw = euler_from_rot(e.R)[2]
        self.home_changed = True

    def _offboard_fresh(self) -> bool:
        return self.time - self._offboard_t <= self.params["COM_OF_LOSS_T"]

    # ================================================================== step
    def step(self, t: float) -> ActuatorOutputs:
        """Run on every sensor sample; the controller runs at TRI_CTRL_RATE on this clock."""
        self.time = t
        e = self.estimator.estimate(t)
        self.estimate = e
        if e is not None and self.home is None:
            self._set_home(e)
            self.say(INFO, "Home position set")
        if not self.armed:
            self.output = STOPPED
            self.landed = LandedState.ON_GROUND
            self.reference = None
            return STOPPED
        if t + 1e-9 < self._next_control:
            return self.output
        dt = self.control_period if self._last_control_t is None else min(t - self._last_control_t, 0.1)
        if dt <= 0.0:
            dt = self.control_period
        self._last_control_t = t
        self._next_control = max(self._next_control + self.control_period, t + 0.5 * self.control_period)
        if e is None:
            if self.mode is not Mode.LAND or self.failsafe is None:
                self.mode = Mode.LAND
                self.failsafe = "estimate lost"
                self.say(CRITICAL, "Failsafe: state estimate lost, landing")
            return self.output  # nothing to fly on: hold the last command
        if self._attitude_failure(t, e):
            return self.output
        self._failsafes(t)
        ref = self._navigate(e, dt)
        self.reference = ref
        self._update_landed(t, e, ref)
        if self.landed is LandedState.ON_GROUND:
            m = self.mission
            if self.mode is Mode.MISSION and m.leg in ("land", "rtl") and self._took_off and not m.finished:
                m.advance()  # the landing item is done once on the ground
                self.say(INFO, "Mission finished: landed")
            self._idle(e)
            self._auto_disarm(t)
            return self.output
        # the estimate has the four fields of a VehicleState (position, velocity, R, angular_velocity):
        # handed over as it is, not copied into one every step
        out = self._controller.update(e, ref, dt)
        self.control = out
        a = out.allocation
        self.output = ActuatorOutputs(a.rotor_speeds, a.servo_angle, True)
        return self.output

    def _idle(self, e: Estimate) -> None:
        wmin = self.af.actuators.rotor_speed_min
        self.output = ActuatorOutputs((wmin, wmin, wmin), 0.0, True)
        self._controller.reset()
        self.control = None
        if self.mode is not Mode.TAKEOFF:
            keep_target = self._shaper.target
            self._shaper.reset(e.position)
            self._shaper.target = keep_target

    # ------------------------------------------------------------ navigation
    def _navigate(self, e: Estimate, dt: float) -> ReferenceSample:
        mode = self.mode
        if mode is Mode.OFFBOARD and self._offboard is not None:
            return self._offboard_reference(e, dt)
        if mode is Mode.MISSION:
            return self._mission_reference(e, dt)
        if mode is Mode.RTL:
            self._rtl_progress(e)
        p, v, a = self._shaper.step(dt, self._speed)
        if self._descending_to_land():
            p, v, a = self._limit_landing_reference(e, p, v, a)
        if mode is Mode.TAKEOFF and self._shaper.arrived:
            self.say(INFO, "Takeoff complete")
            self._enter(Mode.HOLD)
        return ReferenceSample(p, v, a, self._step_yaw(dt))

    # --------------------------------------------------------------- mission
    def _mission_reference(self, e: Estimate, dt: float) -> ReferenceSample:
        m = self.mission
        s = self._shaper
        item = m.item
        if m.finished or item is None:
            p, v, a = s.step(dt)
            if self.landed is not LandedState.ON_GROUND and m.finished:
                self.say(INFO, "Mission finished, holding")
                self._enter(Mode.HOLD)
            return ReferenceSample(p, v, a, self._step_yaw(dt))
        if m.leg is None:
            self._mission_setup(item, e, s.p)
        yaw = self._step_yaw(dt)
        if m.leg == "takeoff":
            p, v, a = s.step(dt, self._speed)
            if s.arrived and abs(e.position[2] - s.target[2]) < self.params["NAV_ACC_RAD"]:
                m.advance()
            return ReferenceSample(p, v, a, yaw)
        if m.leg in ("land", "rtl"):
            if m.leg == "rtl":
                self._rtl_progress(e)
            elif self._rtl_phase == "return" and s.arrived:
                self._rtl_phase = "land"
                s.target = (s.p[0], s.p[1], s.p[2] + 1e4)
                self._speed = self.params["MPC_LAND_SPEED"]
            p, v, a = s.step(dt, self._speed)
            if self._descending_to_land():
                p, v, a = self._limit_landing_reference(e, p, v, a)
            return ReferenceSample(p, v, a, yaw)
        # a leg to a waypoint or loiter point
        m.leg_t += dt
        leg = m.leg
        vp = self._mission_v_prev
        if isinstance(leg, LinearLeg):
            p, v = leg.sample(m.leg_t)
            excess = m.leg_t - leg.duration
            if excess >= 0.0 and self._mission_item_done(e, item):
                nxt = m.item
                if not m.finished and nxt is not None and nxt.command in (NAV_WAYPOINT_CMD, NAV_LOITER_TIME,
                                                                           NAV_LOITER_UNLIM):
                    # straight on into the next leg: the paper's reference never stops. Only an item done
                    # in the step its leg ended carries the overshoot; after a hold or a wait the next
                    # leg starts from its beginning
                    self._mission_setup(nxt, e, leg.end)
                    m.leg_t = excess if excess < dt + 1e-9 else 0.0
                    p, v = m.leg.sample(m.leg_t)
            lim = self.params["TRI_MIS_ACC"]
            a = ((v[0] - vp[0]) / dt, (v[1] - vp[1]) / dt, (v[2] - vp[2]) / dt) if dt > 0 else (0.0, 0.0, 0.0)
            n = math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2)
            if n > lim:
                a = (a[0] * lim / n, a[1] * lim / n, a[2] * lim / n)
        else:
            p, v, a = leg.sample_full(m.leg_t)
            if m.leg_t >= leg.duration:
                self._mission_item_done(e, item)
        self._mission_v_prev = v
        s.reset(p, v)
        return ReferenceSample(p, v, a, yaw)

    def _mission_setup(self, item, e: Estimate, here) -> None:
        """Start flying ``item`` from the reference point ``here``."""
        m, s = self.mission, self._shaper
        home = self.home if self.home is not None else e.position
        target = m.target_ned(item, self.estimator.origin, home, here)
        m.target = target
        if item.command == NAV_TAKEOFF:
            m.leg = "takeoff"
            s.target = (here[0], here[1], min(target[2], here[2]))
            self._speed = self.params["MPC_TKO_SPEED"]
        elif item.command == NAV_RETURN_TO_LAUNCH:
            m.leg = "rtl"
            self._rtl_phase = "climb"
            s.target = (here[0], here[1], min(here[2], home[2] - self.params["RTL_RETURN_ALT"]))
            self._speed = None
        elif item.command == NAV_LAND:
            m.leg = "land"
            far = math.hypot(target[0] - here[0], target[1] - here[1]) > self.params["NAV_ACC_RAD"]
            self._rtl_phase = "return" if far else "land"
            s.target = (target[0], target[1], here[2]) if far else (here[0], here[1], here[2] + 1e4)
            self._speed = self.params["MPC_XY_CRUISE"] if far else self.params["MPC_LAND_SPEED"]
        else:
            speed = m.speed or self.params["MPC_XY_CRUISE"]
            if self.params.get_int("TRI_MIS_REF") == 1:
                m.leg = LinearLeg(tuple(here), target, speed)
            else:
                m.leg = SmoothLeg(tuple(here), target, speed, self.params["MPC_ACC_HOR"], self.params["MPC_JERK_AUTO"])
            m.leg_t = 0.0
            if math.isfinite(item.param4) and item.command == NAV_WAYPOINT_CMD:
                self._yaw_target = _wrap(math.radians(item.param4))

    def _mission_item_done(self, e: Estimate, item) -> bool:
        """At the end of a leg: once inside the acceptance radius, hold param1 s, then advance."""
        m = self.mission
        if item.command == NAV_LOITER_UNLIM:
            return False
        radius = item.param2 if item.command == NAV_WAYPOINT_CMD and item.param2 > 0 else self.params["NAV_ACC_RAD"]
        if m.hold_until is None:
            if math.dist(e.position, m.target) > radius:
                return False
            m.hold_until = self.time + max(0.0, item.param1)
        if self.time + 1e-9 >= m.hold_until:
            m.advance()
            return True
        return False

    def _descending_to_land(self) -> bool:
        if self.mode is Mode.LAND:
            return True
        if self.mode is Mode.RTL or (self.mode is Mode.MISSION and self.mission.leg in ("land", "rtl")):
            return self._rtl_phase == "land"
        return False

    def _limit_landing_reference(self, e: Estimate, p, v, a):
        """Keep a landing reference at most LAND_REF_BELOW below the vehicle: at touchdown
        the vehicle stops, the reference must not run on into the ground (integrator wind-up,
        attitude error); the thrust still falls enough for the land detector."""
        floor = e.position[2] + LAND_REF_BELOW
        if p[2] <= floor:
            return p, v, a
        self._shaper.reset((p[0], p[1], floor), (v[0], v[1], min(v[2], max(e.velocity[2], 0.0))))
        return (p[0], p[1], floor), self._shaper.v, (a[0], a[1], 0.0)

    def _step_yaw(self, dt: float) -> float:
        d = _wrap(self._yaw_target - self._yaw_ref)
        lim = YAW_RATE_MAX * dt
        self._yaw_ref = _wrap(self._yaw_ref + max(-lim, min(lim, d)))
        return self._yaw_ref

    def _rtl_progress(self, e: Estimate) -> None:
        s = self._shaper
        if self._rtl_phase == "climb" and s.arrived:
            self._rtl_phase = "return"
            s.target = (self.home[0], self.home[1], s.p[2])
            self._speed = self.params["MPC_XY_CRUISE"]
        elif self._rtl_phase == "return" and s.arrived:
            self._rtl_phase = "land"
            s.target = (s.p[0], s.p[1], s.p[2] + 1e4)
            self._speed = self.params["MPC_LAND_SPEED"]
            self.say(INFO, "Landing at home")

    def _offboard_reference(self, e: Estimate, dt: float) -> ReferenceSample:
        sp = self._offboard
        s = self._shaper
        if sp.yaw is not None:
            self._yaw_target = sp.yaw
            yaw = self._step_yaw(dt)
        elif sp.yaw_rate is not None:
            yaw = self._yaw_ref = self._yaw_target = _wrap(self._yaw_ref + sp.yaw_rate * dt)
        else:
            yaw = self._step_yaw(dt)
        if sp.position is not None and sp.velocity is None and sp.acceleration is None:
            s.target = sp.position  # position only: shaped
            p, v, a = s.step(dt)
            return ReferenceSample(p, v, a, yaw)
        if sp.position is not None:  # full trajectory setpoint: the sender shapes it
            v = sp.velocity or (0.0, 0.0, 0.0)
            a = sp.acceleration or (0.0, 0.0, 0.0)
            s.reset(sp.position, v)
            return ReferenceSample(sp.position, v, a, yaw)
        # velocity (and/or acceleration) only: integrate the reference position
        v = sp.velocity
        a = sp.acceleration or (0.0, 0.0, 0.0)
        if v is None:
            v = tuple(s.v[i] + a[i] * dt for i in range(3))
        p = tuple(s.p[i] + v[i] * dt for i in range(3))
        s.reset(p, v)
        return ReferenceSample(p, v, a, yaw)

    # --------------------------------------------------------- landed state
    def _update_landed(self, t: float, e: Estimate, ref: ReferenceSample) -> None:
        """PX4-like land detector: ground contact = low thrust and no motion, for 1 s."""
        if self.landed is LandedState.ON_GROUND:
            climbing = self._shaper.target[2] < e.position[2] - 0.05  # a takeoff, goto or setpoint above
            if climbing or ref.position[2] < e.position[2] - 0.05:
                self.landed = LandedState.TAKEOFF
                self._liftoff_z = e.position[2]
                self._ground_contact_since = None
            return
        if self.landed is LandedState.TAKEOFF and e.position[2] < self._liftoff_z - 0.3:
            self.landed = LandedState.IN_AIR
            self._took_off = True
        thrust = self.control.thrust if self.control is not None else self.af.weight
        vx, vy, vz = e.velocity
        if thrust < 0.6 * self.af.weight and vx * vx + vy * vy + vz * vz < 0.0625:  # below 0.25 m/s
            if self._ground_contact_since is None:
                self._ground_contact_since = t
            elif t - self._ground_contact_since >= 1.0:
                self.landed = LandedState.ON_GROUND
                self._ground_contact_since = None
                self._landed_since = t
                if self._took_off:
                    self.say(INFO, "Landing detected")
                return
        else:
            self._ground_contact_since = None
        if self.landed in (LandedState.IN_AIR, LandedState.LANDING):
            landing = self.mode is Mode.LAND or (self.mode is Mode.RTL and self._rtl_phase == "land") or (
                self.mode is Mode.MISSION and self.mission.leg in ("land", "rtl") and self._rtl_phase == "land")
            self.landed = LandedState.LANDING if landing else LandedState.IN_AIR

    def _auto_disarm(self, t: float) -> None:
        p = self.params
        if self._took_off:
            delay = p["COM_DISARM_LAND"]
            if delay >= 0.0 and self._landed_since is not None and t - self._landed_since >= delay:
                self.disarm(reason="landed")
        else:
            delay = p["COM_DISARM_PRFLT"]
            if delay >= 0.0 and t - self._armed_t >= delay and self.mode is not Mode.TAKEOFF:
                self.disarm(reason="no takeoff")

    # ------------------------------------------------------------ failsafes
    def _attitude_failure(self, t: float, e: Estimate) -> bool:
        """PX4's failure detector (FD_FAIL_R/P, FD_FAIL_R_TTRI): tilted past 60 deg, or turning
        faster than FAILURE_RATE, for 0.5 s means the vehicle is lost; stop the motors rather
        than tumble on."""
        R = e.R
        wx, wy, wz = e.angular_velocity
        tilted = R[2][2] < FAILURE_TILT_COS  # the body z axis more than 60 deg from the vertical
        tumbling = wx * wx + wy * wy + wz * wz > FAILURE_RATE ** 2  # a tumble swings through upright too
        if not (tilted or tumbling):
            self._tilt_since = None
            return False
        if self._tilt_since is None:
            self._tilt_since = t
        if t - self._tilt_since < FAILURE_TILT_TIME:
            return False
        self.say(CRITICAL, "Failure detector: tilt beyond 60 deg or tumbling for 0.5 s, motors stopped")
        self.disarm(force=True, reason="attitude failure")
        self.failsafe = "attitude failure"
        return True

    def _failsafes(self, t: float) -> None:
        e = self.estimate
        if e is not None and not e.horizontal_valid and self.mode is not Mode.LAND and \
                self.landed is not LandedState.ON_GROUND:
            self.say(CRITICAL, "Failsafe: position lost (no GPS), landing on dead reckoning")
            self._enter(Mode.LAND)
            self.failsafe = "position lost"
            return
        if self.mode is Mode.OFFBOARD and not self._offboard_fresh():
            act = self.params.get_int("COM_OBL_ACT")
            target = {0: Mode.LAND, 1: Mode.HOLD, 2: Mode.RTL}.get(act, Mode.HOLD)
            if target is Mode.RTL and self.home is None:
                target = Mode.LAND
            self.say(WARNING, f"Failsafe: offboard lost, switching to {target.value}")
            self._enter(target)
            self.failsafe = "offboard setpoints lost"
            self._offboard = None
