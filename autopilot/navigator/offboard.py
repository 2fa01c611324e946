"""Offboard (PX4 OFFBOARD): fly what a companion or ground station streams.

:class:`OffboardInput` takes each SET_POSITION_TARGET_* setpoint (already
split by type_mask), refuses bad ones without changing anything, and puts
the rest into local NED; :class:`OffboardMode` turns the latest into the
reference. Position alone is shaped here; position with velocity or
acceleration is a trajectory the sender shaped; velocity (or acceleration)
alone is integrated into a reference position.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from trisitl.foundation.rotations import Vec3, euler_from_rot

from autopilot.command_result import ACCEPTED, CommandResult, denied, rejected
from autopilot.controller import ReferenceSample
from autopilot.estimator import Estimate
from autopilot.modes import Mode
from autopilot.navigator.base import NavigatorMode
from autopilot.navigator.navigator import wrap

MAX_SETPOINT_DISTANCE = 10_000.0  # m from the origin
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
    """The latest accepted setpoint and when it came (plant time)."""

    def __init__(self):
        self.setpoint: OffboardSetpoint | None = None
        self.time = -math.inf

    def fresh(self, t: float, timeout: float) -> bool:
        return t - self.time <= timeout

    def accept(self, t: float, e: Estimate | None, frame: SetpointFrame, position: Vec3 | None,
               velocity: Vec3 | None, acceleration: Vec3 | None, yaw: float | None,
               yaw_rate: float | None) -> CommandResult:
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
            heading = euler_from_rot(e.R)[2]
            c, s = math.cos(heading), math.sin(heading)

            def rot(v):
                return None if v is None else (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])

            velocity, acceleration = rot(velocity), rot(acceleration)
            if position is not None and frame is SetpointFrame.BODY_OFFSET_NED:
                position = rot(position)
            if yaw is not None and frame is SetpointFrame.BODY_OFFSET_NED:
                yaw = heading + yaw
        if position is not None and frame in (SetpointFrame.LOCAL_OFFSET_NED, SetpointFrame.BODY_OFFSET_NED):
            position = (e.position[0] + position[0], e.position[1] + position[1], e.position[2] + position[2])
        if position is not None and _norm(position) > MAX_SETPOINT_DISTANCE:
            return denied("Offboard setpoint ignored: position out of range")
        self.setpoint = OffboardSetpoint(position, velocity, acceleration, None if yaw is None else wrap(yaw), yaw_rate)
        self.time = t
        return ACCEPTED


class OffboardMode(NavigatorMode):
    mode = Mode.OFFBOARD

    def refusal(self) -> CommandResult | None:
        nav = self.nav
        if not nav.offboard.fresh(nav.vehicle.time, nav.params["COM_OF_LOSS_T"]):
            return denied("Offboard denied: no setpoint stream")
        return None

    def step(self, e: Estimate, dt: float) -> ReferenceSample:
        nav = self.nav
        sp = nav.offboard.setpoint
        s = nav.shaper
        if sp is None:
            return nav.shaped(e, dt)
        if sp.yaw is not None:
            nav.yaw_target = sp.yaw
            yaw = nav.step_yaw(dt)
        elif sp.yaw_rate is not None:
            yaw = nav.yaw_ref = nav.yaw_target = wrap(nav.yaw_ref + sp.yaw_rate * dt)
        else:
            yaw = nav.step_yaw(dt)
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
