"""Which mode may be entered when, and the refusal users see.

Generic rules come from what each navigator mode declares (``needs_position``,
``needs_home``); a mode's own ``refusal`` adds what is particular to it (no
mission loaded, no offboard stream); Mission mode also PX4's mission feasibility.
"""

from __future__ import annotations

from autopilot.system.command_result import CommandResult, denied, rejected
from autopilot.missions.mission_feasibility import refusal
from autopilot.system.modes import Mode


def entry_refusal(commander, mode: Mode) -> CommandResult | None:
    """None when ``mode`` may be entered now, else why not."""
    own, needs_position, needs_home = commander.navigator.entry_requirements(mode)
    if own is not None:
        return own
    if needs_position and not commander.estimate_valid():
        return rejected(f"{'Mission' if mode is Mode.MISSION else mode.value} denied: no position estimate")
    if needs_home and commander.home is None:
        return rejected("Return denied: no home position")
    if mode is Mode.MISSION:  # PX4's feasibility check (autopilot/missions/mission_feasibility.py): a mission not valid
        bad = refusal(commander.plans.findings())
        if bad is not None:
            return denied(bad)
    return None
