"""Altitude (PX4 ALTCTL) from MANUAL_CONTROL sticks: roll and pitch sticks command the tilt, the
throttle the climb rate, the yaw stick the yaw rate; the height is held with the throttle centred,
the horizontal position is not (PX4's Altitude mode).

- tilt: roll = roll stick x MPC_MAN_TILT_MAX, pitch = -pitch stick x MPC_MAN_TILT_MAX (stick
  forward, nose down), at the heading the yaw stick turns (at most MPC_YAWRAUTO_MAX);
- height: a reference height moved by the throttle (MPC_Z_VEL_MAX_UP above centre,
  MPC_Z_VEL_MAX_DN below), kept within HEIGHT_LEASH of the vehicle; the vertical thrust is eq (15)'s
  vertical row on it (TRI_KX, TRI_KV), divided by cos(tilt) so a tilt does not lose height;
- flown as an :class:`AttitudeReference` (no position loop; the integrator frozen), so the tilt and
  thrust limits of attitude setpoints apply (docs/safety.md). Needs a height estimate, not a
  position. Sticks older than COM_RC_LOSS_T count as centred: level, holding its height.
  Throttle up on the ground lifts off; throttle well down (below -0.5) lets the land detector see
  ground contact.
"""

from __future__ import annotations

import math

from trisitl_foundation.rotations import rot_from_euler

from autopilot.control.controller import AttitudeReference
from autopilot.estimation.estimator import Estimate
from autopilot.system.modes import Mode
from autopilot.navigator.base import NavigatorMode
from autopilot.navigator.offboard_attitude import CLIMB_TARGET, attitude_reference

HEIGHT_LEASH = 1.0  # m: how far the reference height may run from the vehicle's
LANDING_STICK = -0.5  # throttle below this: a descent to land


class AltitudeMode(NavigatorMode):
    mode = Mode.ALTCTL
    needs_position = False

    def __init__(self, nav):
        super().__init__(nav)
        self.z_ref = 0.0

    def _sticks(self):
        nav = self.nav
        p = nav.params
        return nav.manual.sticks(nav.vehicle.time, p["COM_RC_LOSS_T"], p["MPC_HOLD_DZ"])

    @property
    def target(self):
        e = self.nav.vehicle.estimate
        if e is None:
            return (0.0, 0.0, self.z_ref)
        p = e.position
        return (p[0], p[1], p[2] - CLIMB_TARGET) if self._sticks()[2] > 0.0 else p

    @property
    def landing(self) -> bool:
        return self._sticks()[2] < LANDING_STICK

    def activate(self, e: Estimate) -> None:
        self.z_ref = e.position[2]

    def rest(self, e: Estimate) -> None:
        self.z_ref = e.position[2]

    def hold_on_ground(self, e: Estimate) -> None:
        self.z_ref = e.position[2]

    def step(self, e: Estimate, dt: float) -> AttitudeReference:
        nav = self.nav
        p = nav.params
        pitch_s, roll_s, throttle, yaw_s = self._sticks()
        tilt = math.radians(p["MPC_MAN_TILT_MAX"])
        yaw = nav.step_yaw_rate(yaw_s * math.radians(p["MPC_MAN_Y_MAX"]), dt) if yaw_s else nav.step_yaw(dt)
        R_d = rot_from_euler(roll_s * tilt, -pitch_s * tilt, yaw)
        vz_sp = -throttle * (p["MPC_Z_VEL_MAX_UP"] if throttle > 0.0 else p["MPC_Z_VEL_MAX_DN"])
        z = e.position[2]
        self.z_ref = min(max(self.z_ref + vz_sp * dt, z - HEIGHT_LEASH), z + HEIGHT_LEASH)
        # upward acceleration (eq 15's vertical row per unit mass, NED z down)
        a_up = p["TRI_KX"] * (z - self.z_ref) + p["TRI_KV"] * (e.velocity[2] - vz_sp)
        cos_tilt = max(R_d[2][2], math.cos(math.radians(p["MPC_TILTMAX_AIR"])))
        thrust = nav.hover_thrust * max(0.0, 1.0 + a_up / nav.g) / cos_tilt
        return attitude_reference(nav, e, R_d, (0.0, 0.0, 0.0), min(thrust, 1.0))
