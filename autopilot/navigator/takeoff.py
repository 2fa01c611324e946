"""Takeoff (PX4 AUTO_TAKEOFF): climb vertically to MIS_TAKEOFF_ALT above home (or the
altitude the command gave), then Hold."""

from __future__ import annotations

from autopilot.control.controller import ReferenceSample
from autopilot.estimation.estimator import Estimate
from autopilot.system.events import INFO
from autopilot.system.modes import Mode
from autopilot.navigator.base import NavigatorMode


class TakeoffMode(NavigatorMode):
    mode = Mode.TAKEOFF

    def activate(self, e: Estimate) -> None:
        nav = self.nav
        v = nav.vehicle
        alt = nav.takeoff_altitude_amsl
        base = v.home[2] if v.home is not None else e.position[2]
        z = min(e.position[2], base - nav.params["MIS_TAKEOFF_ALT"])  # MIS_TAKEOFF_ALT above home
        if alt is not None and v.origin is not None:
            z = -(alt - v.origin[2])
        nav.shaper.target = (e.position[0], e.position[1], z)
        nav.speed = nav.params["MPC_TKO_SPEED"]
        nav.takeoff_altitude_amsl = None
        nav.say(INFO, f"Takeoff to {-z:.1f} m above the origin")

    def step(self, e: Estimate, dt: float) -> ReferenceSample:
        ref = self.nav.shaped(e, dt)
        if self.nav.shaper.arrived:
            self.nav.say(INFO, "Takeoff complete")
            self.next_mode = Mode.HOLD
        return ref
