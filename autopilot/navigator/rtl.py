"""Return (PX4 AUTO_RTL): the destination and path of RTL_TYPE (``autopilot/navigator/return_types.py``),
flown as PX4's RTL_DIRECT and mission returns fly them.

:class:`ReturnPhases` is the sequence itself: for a direct return, climb to the return altitude (RTL_RETURN_ALT
above the destination, the RTL_CONE_ANG cone within RTL_MIN_DIST of it), round the geofence
(``autopilot/missions/geofence_avoidance.py``) when the straight line crosses it, fly to the destination, descend to
RTL_DESCEND_ALT above it, wait RTL_LAND_DELAY (-1: loiter there), land; for a mission return, the mission's
position items at their own altitudes, then the landing. The mission's RETURN_TO_LAUNCH items fly the same
return (PX4 switches to Return at one); its LAND items fly :meth:`ReturnPhases.fly_to` and
:meth:`ReturnPhases.land_here`.
"""

from __future__ import annotations

from trisitl_foundation.rotations import Vec3

from autopilot.control.controller import ReferenceSample
from autopilot.estimation.estimator import Estimate
from autopilot.system.events import CRITICAL, INFO
from autopilot.missions.fence_rally import rally_ned
from autopilot.missions.geofence_avoidance import avoidance_path, node_count
from autopilot.missions.mission import (
    GLOBAL_FRAMES,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    RELATIVE_FRAMES,
)
from autopilot.system.modes import Mode
from autopilot.navigator.base import NavigatorMode
from autopilot.navigator.return_types import DIRECT, RETURN_TYPES, ReturnContext, ReturnPlan, return_altitude

CLIMB, PATH, RETURN, DESCEND, HOLD, LAND = "climb", "path", "return", "descend", "hold", "land"
PATH_ITEMS = (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM, NAV_TAKEOFF)
HERE = None  # a leg's height: the reference's as the leg starts


def mission_points(nav, here: Vec3) -> tuple[tuple | None, tuple]:
    """The mission's landing, (seq, NED at the landing item's altitude) or None, and its position items
    (seq, NED) in order, the landing excluded; a takeoff item without a position is at home."""
    v, m = nav.vehicle, nav.mission
    if v.origin is None or v.home is None:
        return None, ()
    landing, items = None, []
    for it in m.store.items:
        no_position = it.frame in GLOBAL_FRAMES and it.x == 0 and it.y == 0
        if it.command == NAV_LAND and not no_position:
            n, e, _ = m.target_ned(it, v.origin, v.home, here)
            d = (
                (v.home[2] - it.z if it.frame in RELATIVE_FRAMES else v.origin[2] - it.z)
                if it.frame in GLOBAL_FRAMES
                else it.z
            )
            landing = (it.seq, (n, e, d))
        elif it.command in PATH_ITEMS:
            at = v.home if no_position else here
            items.append((it.seq, m.target_ned(it, v.origin, v.home, at)))
    return landing, tuple(items)


def plan_return(nav, here: Vec3, in_mission: bool) -> ReturnPlan:
    """The return RTL_TYPE asks for from ``here``."""
    v = nav.vehicle
    home = v.home if v.home is not None else here
    rally = tuple(rally_ned(it, v.origin, home) for it in v.rally.items) if v.origin is not None else ()
    landing, items = mission_points(nav, here)
    ctx = ReturnContext(here, home, rally, landing, items, nav.mission.store.current, in_mission)
    return RETURN_TYPES[nav.params.get_int("RTL_TYPE")](ctx)


def fence_detour(nav, start: Vec3, destination: Vec3) -> list:
    """The corners Return flies through to keep inside the geofence ([] for the straight line), or [] and
    said so when the fence has no path (PX4 then flies straight)."""
    v = nav.vehicle
    if v.origin is None:
        return []
    zones = v.current_fence().zones
    cap = nav.params.get_int("GF_AVOID_NODES")
    if not zones or cap == 0 or node_count(zones) > cap:
        return []
    path = avoidance_path(zones, start[:2], destination[:2], 2.0 * nav.params["NAV_ACC_RAD"])
    if path is None:
        nav.say(CRITICAL, "Return: no geofence avoidance path; flying directly")
        return []
    if path:
        nav.say(INFO, "Return: avoiding geofence")
    return path


class ReturnPhases:
    """A return's legs, flown one after the other on the shared shaped reference, then the landing."""

    def __init__(self, nav):
        self.nav = nav
        self.phase = ""
        self.legs: list[tuple[str, tuple]] = []  # (phase, target) still to fly; a target's height may be HERE
        self.destination: Vec3 = (0.0, 0.0, 0.0)
        self.landing_text = ""
        self.hold_until = 0.0

    def go_back(self, here: Vec3, in_mission: bool = True) -> ReturnPlan:
        """Return by RTL_TYPE from ``here``: plan it and start its first leg. ``in_mission``: entered from
        the mission (its RETURN_TO_LAUNCH items, the default), whose current item a mission return starts at."""
        nav = self.nav
        plan = plan_return(nav, here, in_mission)
        nav.speed = None
        self.destination, self.landing_text = plan.destination, f"Landing at {plan.name}"
        dest = plan.destination
        if plan.kind == DIRECT:
            z = return_altitude(here, dest, nav.params)
            legs: list[tuple[str, tuple]] = [(CLIMB, (here[0], here[1], z))] if z < here[2] else []
            legs += [(PATH, (n, e, z)) for n, e in fence_detour(nav, here, dest)]
            legs.append((RETURN, (dest[0], dest[1], z)))
            if not plan.mission_landing:  # the landing item is flown as the mission flies it: no descent, no wait
                loiter = max(z, dest[2] - nav.params["RTL_DESCEND_ALT"])
                if loiter > z:
                    legs.append((DESCEND, (dest[0], dest[1], loiter)))
                if nav.params["RTL_LAND_DELAY"] != 0.0:
                    legs.append((HOLD, (dest[0], dest[1], HERE)))
        else:
            legs = [(PATH, p) for p in plan.path] + [(RETURN, (dest[0], dest[1], HERE))]
        self.legs = legs
        self._next()
        return plan

    def fly_to(self, here: Vec3, destination: Vec3) -> None:
        """Straight to ``destination`` at the current height, then land."""
        self.destination, self.landing_text = destination, ""
        self.legs = [(RETURN, (destination[0], destination[1], here[2]))]
        self._next()

    def land_here(self, landing_text: str | None = None) -> None:
        nav = self.nav
        self.phase, self.legs = LAND, []
        if landing_text is not None:
            self.landing_text = landing_text
        p = nav.shaper.p
        nav.shaper.target = (p[0], p[1], p[2] + 1e4)
        nav.speed = nav.params["MPC_LAND_SPEED"]
        if self.landing_text:
            nav.say(INFO, self.landing_text)

    def _next(self) -> None:
        """Start the next leg, or land when none is left."""
        nav = self.nav
        if not self.legs:
            self.land_here()
            return
        self.phase, target = self.legs.pop(0)
        z = nav.shaper.p[2] if target[2] is HERE else target[2]
        nav.shaper.target = (target[0], target[1], z)
        nav.speed = nav.cruise() if self.phase in (PATH, RETURN) else None
        if self.phase == HOLD:
            delay = nav.params["RTL_LAND_DELAY"]
            self.hold_until = nav.vehicle.time + delay if delay > 0.0 else float("inf")
            if delay < 0.0:
                nav.say(INFO, "Return: completed, loitering")

    def progress(self) -> None:
        """Move to the next leg once the shaped reference has arrived (a hold: once its time is up)."""
        if self.phase in ("", LAND):
            return
        if self.phase == HOLD:
            if self.nav.vehicle.time >= self.hold_until:
                self._next()
        elif self.nav.shaper.arrived:
            self._next()

    @property
    def landing(self) -> bool:
        return self.phase == LAND

    def cruise_changed(self) -> str:
        """The legs at cruise fly at the new speed at once; the climb, descent and landing keep theirs."""
        if self.phase in (PATH, RETURN):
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
        plan = self.phases.go_back(e.position, in_mission=self.nav.previous_mode is Mode.MISSION)
        self.nav.say(INFO, announcement(plan))

    def step(self, e: Estimate, dt: float) -> ReferenceSample:
        self.phases.progress()
        return self.nav.shaped(e, dt)


def announcement(plan: ReturnPlan) -> str:
    if plan.kind != DIRECT:
        return f"Returning along the mission{' in reverse' if plan.name == 'home' else ''} to {plan.name}"
    return "Returning to launch" if plan.name == "home" else f"Returning to {plan.name}"
