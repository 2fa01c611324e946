"""Land (PX4 AUTO_LAND): descend where the vehicle is at MPC_LAND_SPEED until the land
detector says it is down. Needs attitude and height only: landing is what a lost position
calls for."""

from __future__ import annotations

from autopilot.control.controller import ReferenceSample
from autopilot.estimation.estimator import Estimate
from autopilot.system.events import INFO
from autopilot.system.modes import LandedState, Mode
from autopilot.navigator.base import NavigatorMode


class LandMode(NavigatorMode):
    mode = Mode.LAND
    needs_position = False

    @property
    def landing(self) -> bool:
        return True

    def activate(self, e: Estimate) -> None:
        nav = self.nav
        nav.shaper.target = (e.position[0], e.position[1], e.position[2] + 1e4)
        nav.speed = nav.params["MPC_LAND_SPEED"]
        if nav.vehicle.landed is not LandedState.ON_GROUND:
            nav.say(INFO, "Landing")

    def step(self, e: Estimate, dt: float) -> ReferenceSample:
        return self.nav.shaped(e, dt)
