"""The commands the navigator flies, pure: takeoff, land, goto, orbit, follow-me, change speed,
offboard setpoints and manual control.

Each is checked here against the vehicle's status (read through the commander's read-only
:class:`~autopilot.commander.vehicle_status.VehicleView`) and handed to the
:class:`~autopilot.navigator.navigator.Navigator` through its own methods, never to one of its modes;
the ones that change the mode ask the commander (``enter``). Each returns a :class:`CommandResult`
that the shell turns into a COMMAND_ACK. A new command of this kind is a new method here.
"""

from __future__ import annotations

import math
from typing import Callable

from trisitl_foundation.rotations import Vec3

from autopilot.commander.failsafe_response import FailsafeResponse
from autopilot.commander.vehicle_status import VehicleView
from autopilot.control.command_limits import MIN_TAKEOFF_HEIGHT, target_refusal
from autopilot.missions.geofence import Fence
from autopilot.navigator.navigator import Navigator
from autopilot.navigator.offboard import OffboardInput, SetpointFrame
from autopilot.navigator.orbit import OrbitRequest
from autopilot.system.command_result import ACCEPTED, CommandResult, Result, denied, rejected
from autopilot.system.events import NOTICE, EventQueue
from autopilot.system.modes import LandedState, Mode
from autopilot.system.params import ParamStore


def path_refusal(fence: Fence, what: str, points: list) -> str | None:
    """Why the straight lines through ``points`` ((label, NED) pairs, from where the vehicle is)
    leave the fence, or None."""
    if not fence.enabled or len(points) < 2:
        return None
    for (_, a), (label, b) in zip(points, points[1:]):
        bad = fence.path_breach(a, b)
        if bad is not None:
            return f"{what}: the leg to {label} crosses the geofence: {bad.what}"
    return None


class NavigatorCommands:
    """Reads the vehicle through its view, hands the navigator and the offboard input what was asked,
    and asks the commander for a mode (``enter``)."""

    def __init__(
        self,
        vehicle: VehicleView,
        navigator: Navigator,
        offboard: OffboardInput,
        failsafes: FailsafeResponse,
        params: ParamStore,
        events: EventQueue,
        enter: Callable[[Mode], None],
    ):
        self.vehicle = vehicle
        self.navigator = navigator
        self.offboard = offboard
        self.failsafes = failsafes  # manual control keeps its link alive
        self.params = params
        self.events = events
        self.enter = enter  # the commander's mode entry

    def takeoff(self, altitude_amsl: float | None = None) -> CommandResult:
        v = self.vehicle
        if not v.armed:
            return denied("Takeoff denied: arm first")
        if not v.estimate_valid():
            return rejected("Takeoff denied: no position estimate")
        if altitude_amsl is not None and not math.isfinite(altitude_amsl):
            altitude_amsl = None  # NaN: the default height, MIS_TAKEOFF_ALT
        home, origin = v.home, v.origin
        if altitude_amsl is not None and origin is not None and home is not None:
            target = (home[0], home[1], -(altitude_amsl - origin[2]))
            height = home[2] - target[2]
            if height < MIN_TAKEOFF_HEIGHT:
                # not above home (a client that sent a relative altitude, 0, ...): PX4 takes off to its
                # minimum takeoff altitude instead; so does this vehicle, and says so
                self.events.say(
                    NOTICE,
                    f"Takeoff: {altitude_amsl:.1f} m AMSL is {-height:.1f} m below home; taking off to MIS_TAKEOFF_ALT",
                )
                altitude_amsl = None
            else:
                bad = target_refusal("Takeoff denied", target, home, MIN_TAKEOFF_HEIGHT)
                if bad is not None:
                    return denied(bad)
        self.navigator.takeoff_altitude_amsl = altitude_amsl
        self.enter(Mode.TAKEOFF)
        return ACCEPTED

    def land(self) -> CommandResult:
        if self.vehicle.estimate is None:  # attitude and height suffice: landing is what a lost position calls for
            return rejected("Land denied: no position estimate")
        self.enter(Mode.LAND)
        return ACCEPTED

    def reposition(self, target: Vec3 | None, yaw: float | None, speed: float | None) -> CommandResult:
        """Goto (DO_REPOSITION): fly to ``target`` (local NED; None keeps position) in Hold."""
        v = self.vehicle
        e = v.estimate
        if e is None:
            return rejected("Reposition denied: no position estimate")
        if target is not None:
            home = v.home
            bad = target_refusal("Reposition denied", target, home if home is not None else (0.0, 0.0, 0.0))
            if bad is not None:
                return denied(bad)
        if not v.armed or v.landed is LandedState.ON_GROUND:
            return rejected("Reposition denied: not flying")
        if target is not None:  # PX4 refuses a goto outside the geofence; here its path too
            bad = path_refusal(v.current_fence(), "Reposition denied", [("here", e.position), ("the target", target)])
            if bad is not None:
                return denied(bad)
        self.enter(Mode.HOLD)
        self.navigator.goto(target, yaw, speed)
        return ACCEPTED

    def orbit(self, request: OrbitRequest) -> CommandResult:
        """DO_ORBIT: enter Orbit, or change the orbit flown (``autopilot/navigator/orbit.py``)."""
        v = self.vehicle
        e = v.estimate
        if e is None or not e.horizontal_valid:
            return rejected("Orbit denied: no position estimate")
        if not v.armed or v.landed is LandedState.ON_GROUND:
            return rejected("Orbit denied: not flying")
        nav = self.navigator
        orbiting = v.mode is Mode.ORBIT
        r = nav.orbit_check(request, e, v.home, orbiting)
        if not r.ok:
            return r
        if orbiting:
            nav.orbit_take(e)
        else:
            self.enter(Mode.ORBIT)
        return r

    def follow_target(self, position: Vec3, velocity: Vec3 | None) -> None:
        """One FOLLOW_TARGET (local NED): the target Follow-me follows (``autopilot/navigator/follow.py``)."""
        self.navigator.follow_target(self.vehicle.time, position, velocity)

    def change_speed(self, speed: float) -> CommandResult:
        """DO_CHANGE_SPEED, as PX4's navigator takes it: the horizontal speed of goto (Hold), return
        (RTL) and mission legs from now on, the leg flown now included, until the mode changes (a
        mission keeps it, as its own DO_CHANGE_SPEED items); -1 or 0 restores MPC_XY_CRUISE. Orbit
        and Follow-me keep their own speed, as PX4's (accepted, with a note)."""
        if not math.isfinite(speed) or speed > 20.0:
            return denied("Change speed: speed invalid")
        note = self.navigator.change_cruise(speed if speed > 0.0 else None)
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
        v = self.vehicle
        return self.offboard.accept(v.time, v.estimate, frame, position, velocity, acceleration, yaw, yaw_rate)

    def offboard_attitude(
        self, q, body_rates: Vec3 | None, yaw_rate: float | None, thrust: float | None
    ) -> CommandResult:
        """Take one attitude or body-rate setpoint (SET_ATTITUDE_TARGET, already split by type_mask).
        Bad ones are refused and change nothing."""
        return self.offboard.accept_attitude(self.vehicle.time, q, body_rates, yaw_rate, thrust)

    def manual_control(self, x: float, y: float, z: float, r: float) -> CommandResult:
        """One MANUAL_CONTROL in PX4's scaling (:class:`autopilot.system.manual_input.ManualInput`)."""
        t = self.vehicle.time
        result = self.navigator.manual.accept(t, x, y, z, r)
        if result.ok:
            self.failsafes.heard(self.failsafes.manual_link, t, self.params)
        return result
