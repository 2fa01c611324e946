"""The navigator, pure: the active mode, the reference it shapes and the state
the modes share (the setpoint shaper, the shaped yaw, the speed override).

The commander decides which mode is active (:meth:`Navigator.activate`);
the navigator starts the new mode from where the vehicle, or the reference it
was flying, is, and steps it once per control step.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, cast

from trisitl_foundation.rotations import Vec3, euler_from_rot

from autopilot.system.command_result import CommandResult
from autopilot.control.controller import AttitudeReference, ReferenceSample
from autopilot.estimation.estimator import Estimate
from autopilot.system.events import EventQueue
from autopilot.system.manual_input import ManualInput
from autopilot.system.modes import LandedState, Mode
from autopilot.navigator.base import NavigatorMode
from autopilot.navigator.vehicle import Vehicle
from autopilot.system.params import ParamStore
from autopilot.motion_planning.setpoint_shaper import SetpointShaper

if TYPE_CHECKING:  # (the modes import this module)
    from autopilot.navigator.follow import FollowTargetMode
    from autopilot.navigator.hold import HoldMode
    from autopilot.navigator.mission import MissionMode
    from autopilot.navigator.orbit import OrbitMode

LAND_REF_BELOW = 0.5  # m: how far a landing reference may run below the vehicle
CLIMB_MARGIN = 0.05  # m: a reference or target this far above the vehicle on the ground lifts it off
CLIMB_SPEED = 0.1  # m/s: so does a reference climbing this fast
TRACKING_POSITION = 1.0  # m: a new mode starts from the vehicle, not the last reference, when this far off
TRACKING_VELOCITY = 1.0  # m/s: likewise


def wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Navigator:
    def __init__(self, params: ParamStore, events: EventQueue, vehicle: Vehicle, mission_progress, offboard_input):
        """``vehicle`` answers what the modes read of the vehicle (``autopilot/navigator/vehicle.py``),
        read-only."""
        from autopilot.navigator import MODE_CLASSES

        self.params = params
        self.events = events
        self.vehicle = vehicle
        self.mission = mission_progress
        self.offboard = offboard_input
        self.manual = ManualInput()  # sticks (MANUAL_CONTROL), filled by the commander's manual_control
        self.shaper = SetpointShaper(1, 1, 1, 1, 1)
        self.yaw_target = 0.0
        self.yaw_ref = 0.0
        self.speed: float | None = None  # along-line speed override of the leg flown now (goto, climb, return)
        self.cruise_speed: float | None = None  # DO_CHANGE_SPEED's horizontal speed; None: MPC_XY_CRUISE
        self.takeoff_altitude_amsl: float | None = None  # the next takeoff's altitude, when given
        # the vehicle's, set by the flight stack: the hover thrust as a fraction of the maximum collective
        # thrust (offboard attitude setpoints' thrust scale; PX4's MPC_THR_HOVER default until then), gravity
        self.hover_thrust = 0.5
        self.g = 9.81
        self.reference: ReferenceSample | AttitudeReference | None = None
        self.start = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # see start_from_vehicle
        self._pending = False  # a mode entered without an estimate: activated at the next step that has one
        self.modes: dict[Mode, NavigatorMode] = {cls.mode: cls(self) for cls in MODE_CLASSES}
        self.active: NavigatorMode = self.modes[Mode.HOLD]
        self.previous_mode: Mode | None = None  # the mode active before the last switch (Return asks)
        self.apply_params()

    def apply_params(self) -> None:
        p = self.params
        self.yaw_rate_max = math.radians(p["MPC_YAWRAUTO_MAX"])
        self.shaper.set_limits(
            p["MPC_XY_VEL_MAX"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"], p["MPC_ACC_HOR"], p["MPC_ACC_VERT"]
        )

    def say(self, severity: int, text: str) -> None:
        self.events.say(severity, text)

    # ------------------------------------------------- what the commander asks
    # The commander talks to the navigator through these, never to a mode itself.
    def entry_requirements(self, mode: Mode) -> tuple[CommandResult | None, bool, bool]:
        """``mode``'s own refusal (None: none), whether it needs a position estimate, and home."""
        m = self.modes[mode]
        return m.refusal(), m.needs_position, m.needs_home

    def goto(self, target: Vec3 | None, yaw: float | None, speed: float | None) -> None:
        """Hold's goto (DO_REPOSITION): fly to ``target`` and hold there."""
        cast("HoldMode", self.modes[Mode.HOLD]).goto(target, yaw, speed)

    def orbit_check(self, request, e: Estimate, home: Vec3 | None, orbiting: bool) -> CommandResult:
        """DO_ORBIT's checks; an accepted request is kept for the orbit to take."""
        return cast("OrbitMode", self.modes[Mode.ORBIT]).check(request, e, home, orbiting)

    def orbit_take(self, e: Estimate) -> None:
        """The accepted DO_ORBIT, taken by the orbit flown now."""
        cast("OrbitMode", self.modes[Mode.ORBIT]).take(e)

    def orbit_circle(self) -> tuple[tuple[float, float], float, float]:
        """The circle flown: centre (local NED north, east), z (NED, m) and the signed radius."""
        orbit = cast("OrbitMode", self.modes[Mode.ORBIT])
        return orbit.centre, orbit.z, orbit.radius

    def follow_target(self, t: float, position: Vec3, velocity: Vec3 | None) -> None:
        """One FOLLOW_TARGET report (local NED) for Follow-me."""
        cast("FollowTargetMode", self.modes[Mode.FOLLOW]).measure(t, position, velocity)

    def mission_replaced(self) -> None:
        cast("MissionMode", self.modes[Mode.MISSION]).replaced()

    def mission_jump_to(self, seq: int, e: Estimate) -> None:
        """MISSION_SET_CURRENT while flying the mission: on to item ``seq`` from here."""
        cast("MissionMode", self.modes[Mode.MISSION]).jump_to(seq, e)

    def change_cruise(self, speed: float | None) -> str:
        """DO_CHANGE_SPEED: the horizontal speed of goto, return and mission legs (None: MPC_XY_CRUISE),
        the leg flown now included if it is a cruise leg; a note for the ground station ("" when none)."""
        self.cruise_speed = speed
        return self.active.cruise_changed()

    def rest(self, e: Estimate) -> None:
        """At arming: the active mode's reference still, where the vehicle stands."""
        self.start_from_vehicle(e)
        self.active.rest(e)

    @property
    def next_mode(self) -> Mode | None:
        """The mode the active one asks for (takeoff done: Hold), or None."""
        return self.active.next_mode

    @property
    def landing(self) -> bool:
        """The active mode descends to land now."""
        return self.active.landing

    # -------------------------------------------------------------- switching
    def activate(self, mode: Mode, e: Estimate | None) -> None:
        """Make ``mode`` active; with no estimate it takes over at the next step that has one. A new
        mode flies at MPC_XY_CRUISE again (PX4 resets the cruise speed as Takeoff, Land and Return start)."""
        if mode is not self.active.mode:
            self.cruise_speed = None
            self.previous_mode = self.active.mode
        self.active = self.modes[mode]
        self.active.next_mode = None
        self.speed = None
        if e is not None:
            self.start_from_vehicle(e)
            self.active.activate(e)
            self._pending = False
        else:
            self._pending = True

    def start_from_vehicle(self, e: Estimate) -> None:
        """Start the shaped reference where the flight is, as PX4's flight tasks take over from
        the previous setpoint: in the air, from the last reference's position, velocity and
        acceleration (the acceleration bounded by MPC_ACC_HOR / MPC_ACC_VERT), or from the
        vehicle's own position and velocity when it was not tracking that reference (more
        than TRACKING_POSITION or TRACKING_VELOCITY off); on the ground, from where it stands."""
        ref = self.reference
        v = self.vehicle
        start = (e.position, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        if v.armed and v.landed is not LandedState.ON_GROUND:
            start = (e.position, e.velocity, (0.0, 0.0, 0.0))
            if ref is not None:
                if (
                    math.dist(ref.position, e.position) <= TRACKING_POSITION
                    and math.dist(ref.velocity, e.velocity) <= TRACKING_VELOCITY
                ):
                    start = (ref.position, ref.velocity, (0.0, 0.0, 0.0))
                start = (start[0], start[1], self.bounded_acceleration(ref.acceleration))
        self.start = start  # where the new mode's reference begins: (p, v, a)
        self.shaper.reset(*start)
        self.yaw_target = self.yaw_ref = euler_from_rot(e.R)[2]

    def cruise(self) -> float:
        """The horizontal speed of goto, return and mission legs: DO_CHANGE_SPEED's, else MPC_XY_CRUISE."""
        return self.cruise_speed if self.cruise_speed is not None else self.params["MPC_XY_CRUISE"]

    def bounded_acceleration(self, a: Vec3) -> Vec3:
        """``a`` within MPC_ACC_HOR horizontally (in norm) and MPC_ACC_VERT vertically."""
        lim_h, lim_z = self.params["MPC_ACC_HOR"], self.params["MPC_ACC_VERT"]
        h = math.hypot(a[0], a[1])
        ax, ay = (a[0], a[1]) if h <= lim_h else (a[0] * lim_h / h, a[1] * lim_h / h)
        return ax, ay, max(-lim_z, min(lim_z, a[2]))

    def configure(self, tracker) -> None:
        """A mode's SetpointTracker within the MPC_* limits."""
        p = self.params
        tracker.set_limits(
            p["MPC_XY_VEL_MAX"],
            p["MPC_Z_VEL_MAX_UP"],
            p["MPC_Z_VEL_MAX_DN"],
            p["MPC_ACC_HOR"],
            p["MPC_ACC_VERT"],
            p["MPC_JERK_MAX"],
        )

    def stop_target(self) -> Vec3:
        """Where the shaped reference would stop from its current speed."""
        p, v = self.shaper.p, self.shaper.v
        a = max(0.5, min(self.params["MPC_ACC_HOR"], self.params["MPC_ACC_VERT"]))
        sp = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        return (p[0] + v[0] * sp / (2 * a), p[1] + v[1] * sp / (2 * a), p[2] + v[2] * sp / (2 * a))

    # ------------------------------------------------------------------ step
    def step(self, e: Estimate, dt: float) -> ReferenceSample | AttitudeReference:
        if self._pending:
            self.activate(self.active.mode, e)
        ref = self.active.step(e, dt)
        self.reference = ref
        return ref

    def shaped(self, e: Estimate, dt: float) -> ReferenceSample:
        """One step of the shaped reference toward its target, kept above the ground when landing."""
        p, v, a = self.shaper.step(dt, self.speed)
        if self.active.landing:
            p, v, a = self._limit_landing_reference(e, p, v, a)
        return ReferenceSample(p, v, a, self.step_yaw(dt))

    def _limit_landing_reference(self, e: Estimate, p, v, a):
        """Keep a landing reference at most LAND_REF_BELOW below the vehicle: at touchdown
        the vehicle stops, the reference must not run on into the ground (integrator wind-up,
        attitude error); the thrust still falls enough for the land detector."""
        floor = e.position[2] + LAND_REF_BELOW
        if p[2] <= floor:
            return p, v, a
        p, v, a = (p[0], p[1], floor), (v[0], v[1], min(v[2], max(e.velocity[2], 0.0))), (a[0], a[1], 0.0)
        target = self.shaper.target
        self.shaper.reset(p, v, a)
        self.shaper.target = target
        return p, v, a

    def step_yaw_rate(self, rate: float, dt: float) -> float:
        """The yaw reference turned at ``rate`` (rad/s) within MPC_YAWRAUTO_MAX."""
        lim = self.yaw_rate_max
        self.yaw_ref = self.yaw_target = wrap(self.yaw_ref + max(-lim, min(lim, rate)) * dt)
        return self.yaw_ref

    def step_yaw(self, dt: float) -> float:
        if self.yaw_target == self.yaw_ref:  # on heading: the usual case
            return self.yaw_ref
        d = wrap(self.yaw_target - self.yaw_ref)
        lim = self.yaw_rate_max * dt
        self.yaw_ref = wrap(self.yaw_ref + max(-lim, min(lim, d)))
        return self.yaw_ref

    # ------------------------------------------------------------- on ground
    def climb_requested(self, e: Estimate, ref: ReferenceSample) -> bool:
        """The reference or its target is above the vehicle: a takeoff, goto or setpoint."""
        z = e.position[2] - CLIMB_MARGIN
        return self.active.target[2] < z or ref.position[2] < z or ref.velocity[2] < -CLIMB_SPEED

    def descent_requested(self, e: Estimate, ref: ReferenceSample) -> bool:
        """The reference asks to go down (an offboard descent, a landing the mode does not call one)."""
        return ref.velocity[2] > CLIMB_SPEED or ref.position[2] > e.position[2] + LAND_REF_BELOW

    def on_ground(self, e: Estimate, took_off: bool) -> None:
        """A control step on the ground: keep the reference at the vehicle (with its target,
        so a climb asked for still lifts it off) and let the mode react to a landing."""
        if took_off:
            self.active.on_ground()
        self.active.hold_on_ground(e)

    def disarmed(self) -> None:
        self.reference = None
