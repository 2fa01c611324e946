"""Position (PX4 POSCTL, its FlightTaskManualPosition) from MANUAL_CONTROL sticks.

The sticks (:class:`autopilot.system.manual_input.ManualInput`, past MPC_HOLD_DZ) command velocities
along the heading: pitch forward / back and roll right / left up to MPC_VEL_MANUAL, throttle above
centre climbs up to MPC_Z_VEL_MAX_UP and below it descends up to MPC_Z_VEL_MAX_DN, yaw turns at
up to MPC_MAN_Y_MAX; all through the :class:`SetpointTracker`, so within MPC_XY_VEL_MAX,
MPC_ACC_HOR / _VERT and MPC_JERK_MAX as every setpoint is. Centred sticks (or none for
COM_RC_LOSS_T) brake and hold where the vehicle stops, as Hold does; without any stick input
Position is Hold. Throttle up on the ground takes off.
"""

from __future__ import annotations

import math

from autopilot.control.controller import ReferenceSample
from autopilot.estimation.estimator import Estimate
from autopilot.system.manual_input import CENTRED
from autopilot.system.modes import Mode
from autopilot.navigator.hold import HoldMode


class PositionMode(HoldMode):
    mode = Mode.POSCTL

    def _sticks(self):
        nav = self.nav
        p = nav.params
        return nav.manual.sticks(nav.vehicle.time, p["COM_RC_LOSS_T"], p["MPC_HOLD_DZ"])

    def hold_on_ground(self, e: Estimate) -> None:
        """On the ground: throttle up builds the climb (and lifts off); otherwise Hold's ground."""
        if self._sticks()[2] > 0.0:
            t = self.tracker
            t.reset(e.position, (0.0, 0.0, min(t.v[2], 0.0)), (0.0, 0.0, min(t.a[2], 0.0)))
            self.hold_point = None
        else:
            super().hold_on_ground(e)

    def step(self, e: Estimate, dt: float) -> ReferenceSample:
        sticks = self._sticks()
        if sticks == CENTRED:  # brake, then hold where it stopped
            return super().step(e, dt)
        pitch, roll, throttle, yaw_stick = sticks
        nav = self.nav
        p = nav.params
        speed = p["MPC_VEL_MANUAL"]
        c, s = math.cos(nav.yaw_ref), math.sin(nav.yaw_ref)
        forward, right = pitch * speed, roll * speed
        vz = -throttle * (p["MPC_Z_VEL_MAX_UP"] if throttle > 0.0 else p["MPC_Z_VEL_MAX_DN"])
        self.hold_point = None  # once centred: brake and hold again
        pos, vel, acc = self.tracker.step(dt, None, (c * forward - s * right, s * forward + c * right, vz), None)
        yaw = nav.step_yaw_rate(yaw_stick * math.radians(p["MPC_MAN_Y_MAX"]), dt)
        self._last = None
        return ReferenceSample(pos, vel, acc, yaw)
