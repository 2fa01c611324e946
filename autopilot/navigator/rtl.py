"""Return to launch (PX4 AUTO_RTL): climb to RTL_RETURN_ALT above home, return to home or the
closest rally point (RTL_TYPE 0), land.

:class:`ReturnPhases` is the climb / return / land sequence itself; the
mission's RETURN_TO_LAUNCH and LAND items fly the same sequence.
"""

from __future__ import annotations

from trisitl.foundation.rotations import Vec3

from autopilot.controller import ReferenceSample
from autopilot.estimator import Estimate
from autopilot.events import INFO
from autopilot.fence_rally import return_destination
from autopilot.modes import Mode
from autopilot.navigator.base import NavigatorMode

CLIMB, RETURN, LAND = "climb", "return", "land"


class ReturnPhases:
    """Climb over ``here``, fly to ``destination`` at that height, land there."""

    def __init__(self, nav):
        self.nav = nav
        self.phase = ""
        self.destination: Vec3 = (0.0, 0.0, 0.0)
        self.landing_text = ""

    def climb(self, here: Vec3, destination: Vec3, landing_text: str = "") -> None:
        nav = self.nav
        self.phase, self.destination, self.landing_text = CLIMB, destination, landing_text
        nav.speed = None
        z_rtl = nav.vehicle.home[2] - nav.params["RTL_RETURN_ALT"]
        nav.shaper.target = (here[0], here[1], min(here[2], z_rtl))

    def go_back(self, here: Vec3) -> None:
        """RTL (RTL_TYPE 0, PX4's home/rally point return): climb, then to home or the closest rally
        point, whichever is closer, and land there."""
        v = self.nav.vehicle
        home = v.home if v.home is not None else here
        destination, index = return_destination(v.rally.items, v.origin, home, here)
        self.climb(here, destination, "Landing at home" if index is None else f"Landing at rally point {index}")
        return index

    def fly_to(self, here: Vec3, destination: Vec3) -> None:
        """Straight to ``destination`` at the current height, then land."""
        self.phase, self.destination, self.landing_text = RETURN, destination, ""
        self.nav.shaper.target = (destination[0], destination[1], here[2])
        self.nav.speed = self.nav.cruise()

    def land_here(self, landing_text: str | None = None) -> None:
        nav = self.nav
        self.phase = LAND
        if landing_text is not None:
            self.landing_text = landing_text
        p = nav.shaper.p
        nav.shaper.target = (p[0], p[1], p[2] + 1e4)
        nav.speed = nav.params["MPC_LAND_SPEED"]
        if self.landing_text:
            nav.say(INFO, self.landing_text)

    def progress(self) -> None:
        """Move to the next phase once the shaped reference has arrived."""
        nav = self.nav
        if not nav.shaper.arrived:
            return
        if self.phase == CLIMB:
            self.phase = RETURN
            d = self.destination
            nav.shaper.target = (d[0], d[1], nav.shaper.p[2])
            nav.speed = nav.cruise()
        elif self.phase == RETURN:
            self.land_here()

    @property
    def landing(self) -> bool:
        return self.phase == LAND

    def cruise_changed(self) -> str:
        """The return leg flies at the new speed at once; the climb and the landing keep theirs."""
        if self.phase == RETURN:
            self.nav.speed = self.nav.cruise()
        return ""


class RtlMode(NavigatorMode):
    mode = Mode.RTL
    needs_home = True

    def __init__(self, nav):
        super().__init__(nav)
        self.phases = ReturnPhases(nav)

    @property
    def landing(self) -> bool:
        return self.phases.landing

    def cruise_changed(self) -> str:
        return self.phases.cruise_changed()

    def activate(self, e: Estimate) -> None:
        index = self.phases.go_back(e.position)
        self.nav.say(INFO, "Returning to launch" if index is None else f"Returning to rally point {index}")

    def step(self, e: Estimate, dt: float) -> ReferenceSample:
        self.phases.progress()
        return self.nav.shaped(e, dt)
