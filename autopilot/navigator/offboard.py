"""Offboard (PX4 OFFBOARD): fly what a companion or ground station streams.

:class:`OffboardInput` takes each SET_POSITION_TARGET_* setpoint (already
split by type_mask), refuses bad ones without changing anything, and puts
the rest into local NED; :class:`OffboardMode` turns the latest into the
reference through the :class:`SetpointTracker` (PX4's cascade: position
error to velocity to acceleration, each within its limit), so a far
position, a velocity step or a trajectory the sender shaped all fly within
the envelope, and a consistent trajectory is followed without lag.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

from trisitl_foundation.rotations import Vec3, euler_from_rot, mat_vec

from autopilot.control.command_limits import MAX_DISTANCE, MAX_HEIGHT
from autopilot.system.command_result import ACCEPTED, CommandResult, denied, rejected
from autopilot.control.controller import ReferenceSample
from autopilot.estimation.estimator import Estimate
from autopilot.system.modes import Mode
from autopilot.navigator.base import NavigatorMode
from autopilot.navigator.navigator import wrap
from autopilot.navigator.offboard_attitude import AttitudeSetpoint, OffboardAttitude, attitude_setpoint
from autopilot.motion_planning.setpoint_tracker import SetpointTracker

MAX_SETPOINT_SPEED = 20.0  # m/s
MAX_SETPOINT_ACCEL = 20.0  # m/s^2
MAX_YAW_RATE = math.radians(360.0)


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


def _norm(v: Vec3) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


class OffboardInput:
    """The latest accepted setpoint (position / velocity / acceleration, or attitude / body rates:
    the latest of either kind is flown) and when it came (plant time)."""

    def __init__(self):
        self.setpoint: OffboardSetpoint | AttitudeSetpoint | None = None
        self.time = -math.inf

    def fresh(self, t: float, timeout: float) -> bool:
        return t - self.time <= timeout

    def accept_attitude(
        self, t: float, q, body_rates: Vec3 | None, yaw_rate: float | None, thrust: float | None
    ) -> CommandResult:
        """One SET_ATTITUDE_TARGET (see :func:`attitude_setpoint`); a refused one changes nothing."""
        sp = attitude_setpoint(q, body_rates, yaw_rate, thrust)
        if isinstance(sp, CommandResult):
            return sp
        last = self.setpoint
        if sp.thrust is None and isinstance(last, AttitudeSetpoint):  # thrust ignored: the last one given
            sp = replace(sp, thrust=last.thrust)
        self.setpoint = sp
        self.time = t
        return ACCEPTED

    def accept(
        self,
        t: float,
        e: Estimate | None,
        frame: SetpointFrame,
        position: Vec3 | None,
        velocity: Vec3 | None,
        acceleration: Vec3 | None,
        yaw: float | None,
        yaw_rate: float | None,
    ) -> CommandResult:
        fields = [v for v in (position, velocity, acceleration) if v is not None]
        if not fields and yaw is None and yaw_rate is None:
            return denied("Offboard setpoint ignored: nothing set")
        values = [c for v in fields for c in v] + [v for v in (yaw, yaw_rate) if v is not None]
        if not all(math.isfinite(c) for c in values):
            return denied("Offboard setpoint ignored: not finite")
        if velocity is not None and _norm(velocity) > MAX_SETPOINT_SPEED:
            return denied("Offboard setpoint ignored: speed out of range")
        if acceleration is not None and _norm(acceleration) > MAX_SETPOINT_ACCEL:
            return denied("Offboard setpoint ignored: accel out of range")
        if yaw_rate is not None and abs(yaw_rate) > MAX_YAW_RATE:
            return denied("Offboard setpoint ignored: yaw rate out of range")
        if frame is not SetpointFrame.LOCAL_NED and e is None:
            return rejected("Offboard setpoint ignored: no estimate")
        if frame in (SetpointFrame.BODY_NED, SetpointFrame.BODY_OFFSET_NED):
            heading = euler_from_rot(e.R)[2]  # type: ignore[union-attr]  # not LOCAL_NED: an estimate (checked above)
            c, s = math.cos(heading), math.sin(heading)

            def rot(v):
                return None if v is None else (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])

            # as PX4 reads MAV_FRAME_BODY_NED: velocity turned by the heading only (FRD with the
            # heading, level), acceleration by the whole attitude (the body FRD frame)
            velocity = rot(velocity)
            acceleration = None if acceleration is None else mat_vec(e.R, acceleration)  # type: ignore[union-attr]  # (as above)
            if position is not None and frame is SetpointFrame.BODY_OFFSET_NED:
                position = rot(position)
            if yaw is not None and frame is SetpointFrame.BODY_OFFSET_NED:
                yaw = heading + yaw
        if position is not None and frame in (SetpointFrame.LOCAL_OFFSET_NED, SetpointFrame.BODY_OFFSET_NED):
            position = (e.position[0] + position[0], e.position[1] + position[1], e.position[2] + position[2])  # type: ignore[union-attr]  # (as above)
        if (
            position is not None
            and math.hypot(position[0], position[1]) > MAX_DISTANCE
            or position is not None
            and abs(position[2]) > MAX_HEIGHT
        ):
            return denied("Offboard setpoint ignored: position out of range")
        self.setpoint = OffboardSetpoint(position, velocity, acceleration, None if yaw is None else wrap(yaw), yaw_rate)
        self.time = t
        return ACCEPTED


class OffboardMode(NavigatorMode):
    """Every setpoint, whatever it gives, goes through the :class:`SetpointTracker`: within
    the speed, acceleration and jerk limits, from where the flight was when the mode began."""

    mode = Mode.OFFBOARD

    def __init__(self, nav):
        super().__init__(nav)
        self.tracker = SetpointTracker()
        self.attitude = OffboardAttitude(nav)
        self.flying_attitude = False  # the last step flew an attitude or body-rate setpoint

    def refusal(self) -> CommandResult | None:
        nav = self.nav
        if not nav.offboard.fresh(nav.vehicle.time, nav.params["COM_OF_LOSS_T"]):
            return denied("Offboard denied: no setpoint stream")
        return None

    def activate(self, e: Estimate) -> None:
        self.nav.configure(self.tracker)
        self.tracker.reset(*self.nav.start)
        self.flying_attitude = False

    @property
    def target(self):
        sp = self.nav.offboard.setpoint
        if isinstance(sp, AttitudeSetpoint):
            e = self.nav.vehicle.estimate
            return self.attitude.target(e) if e is not None else self.tracker.p
        return sp.position if sp is not None and sp.position is not None else self.tracker.p

    @property
    def landing(self) -> bool:
        return self.flying_attitude and self.attitude.landing

    def hold_on_ground(self, e: Estimate) -> None:
        """On the ground the reference stays at the vehicle; a climb the setpoint asks for builds
        up (and lifts it off), a descent does not dig in."""
        t = self.tracker
        t.reset(e.position, (0.0, 0.0, min(t.v[2], 0.0)), (0.0, 0.0, min(t.a[2], 0.0)))

    def step(self, e: Estimate, dt: float) -> ReferenceSample:
        nav = self.nav
        sp = nav.offboard.setpoint
        if sp is None:
            return nav.shaped(e, dt)
        if isinstance(sp, AttitudeSetpoint):  # flown by the attitude controller directly
            if not self.flying_attitude:
                self.flying_attitude = True
                self.attitude.reset(e)
            return self.attitude.step(e, dt, sp)
        if self.flying_attitude:  # back to position / velocity setpoints: from where the vehicle is
            self.flying_attitude = False
            self.tracker.reset(e.position, e.velocity, nav.bounded_acceleration(nav.reference.acceleration))  # type: ignore[union-attr]  # the attitude flown set one
            nav.yaw_target = nav.yaw_ref = euler_from_rot(e.R)[2]
        if sp.yaw is not None:
            nav.yaw_target = sp.yaw
            yaw = nav.step_yaw(dt)
        elif sp.yaw_rate is not None:
            yaw = nav.step_yaw_rate(sp.yaw_rate, dt)
        else:
            yaw = nav.step_yaw(dt)
        p, v, a = self.tracker.step(dt, sp.position, sp.velocity, sp.acceleration)
        return ReferenceSample(p, v, a, yaw)
