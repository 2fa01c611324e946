"""The interface every navigator mode implements (PX4's navigator and flight tasks).

A mode is activated with the vehicle's estimate (the navigator has already
started the shared reference from where the vehicle, or the previous
reference, is), then stepped once per control step to a
:class:`ReferenceSample` for the geometric controller. It may ask for the
next mode (``next_mode``: takeoff done -> Hold). Class attributes declare
what it needs before it may be entered, so the commander's mode rules stay
generic; ``refusal`` adds what is particular to one mode.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from autopilot.system.command_result import CommandResult
from autopilot.control.controller import AttitudeReference, ReferenceSample
from autopilot.estimation.estimator import Estimate
from autopilot.system.modes import Mode

if TYPE_CHECKING:
    from autopilot.navigator.navigator import Navigator


class NavigatorMode:
    mode: Mode
    needs_position = True  # refused without a horizontal position estimate
    needs_home = False

    def __init__(self, nav: "Navigator"):
        self.nav = nav
        self.next_mode: Mode | None = None

    @property
    def target(self):
        """Where the mode's reference is going (local NED): a target above a vehicle on the
        ground asks it to take off."""
        return self.nav.shaper.target

    @property
    def landing(self) -> bool:
        """Descending to land now (the land detector's LANDING, the landing reference limit)."""
        return False

    def refusal(self) -> CommandResult | None:
        """Why this mode cannot be entered now (beyond the declared needs), or None."""
        return None

    def activate(self, e: Estimate) -> None:
        """Take over: the shared reference already starts where the vehicle is."""

    def cruise_changed(self) -> str:
        """DO_CHANGE_SPEED set ``nav.cruise_speed``: fly the leg flown now at it if it is a cruise leg;
        returns a note for the ground station ("" when none)."""
        return ""

    def step(self, e: Estimate, dt: float) -> ReferenceSample | AttitudeReference:
        raise NotImplementedError

    def on_ground(self) -> None:
        """Called on each control step spent on the ground after this flight took off."""

    def rest(self, e: Estimate) -> None:
        """At arming: the reference still, where the vehicle stands."""
        self.nav.shaper.target = self.nav.stop_target()

    def hold_on_ground(self, e: Estimate) -> None:
        """Each control step on the ground: keep the reference at the vehicle, with its target,
        so that a climb asked for still lifts it off."""
        if self.nav.active.mode is not Mode.TAKEOFF:
            shaper = self.nav.shaper
            keep_target = shaper.target
            shaper.reset(e.position)
            shaper.target = keep_target
