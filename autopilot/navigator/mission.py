"""Mission (PX4 AUTO_MISSION): fly the stored items from the current one.

The mode owns its legs (the leg flown now, its clock, the hold at its end);
:class:`autopilot.missions.mission.MissionProgress` owns which item is current. Two
references along the legs (``TRI_MIS_REF``): the paper's linear legs
(:class:`LinearLeg`, straight on into the next leg without stopping) and the
default, flown as PX4 flies them: a waypoint with no hold time followed by
another waypoint or loiter item is flown through (:class:`TrackedLeg` with the
next waypoint: PX4's speed through the corner, ``autopilot/motion_planning/auto_trajectory.py``);
a leg that ends in a stop (hold time, the last item, a loiter item, before a
landing or a COMPONENT_ARM_DISARM item) is a jerk-limited rest-to-rest
:class:`SmoothLeg` from rest, or a :class:`TrackedLeg` braking to the point
when it starts moving. Takeoff items climb on the shaped reference; LAND and
RETURN_TO_LAUNCH items fly the return phases of RTL.
"""

from __future__ import annotations

import math
from typing import Any, cast

from trisitl_foundation.rotations import Vec3

from autopilot.motion_planning.auto_trajectory import VelocitySmoother, WaypointLimits, WaypointVelocity
from autopilot.control.command_limits import MAX_JUMPS_PER_SECOND, MIN_HEIGHT, MIN_TAKEOFF_HEIGHT, target_refusal
from autopilot.system.command_result import CommandResult, denied
from autopilot.control.controller import ReferenceSample
from autopilot.estimation.estimator import Estimate
from autopilot.system.events import INFO, WARNING
from autopilot.missions.mission import (
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    LinearLeg,
    MissionItem,
    SmoothLeg,
)
from autopilot.system.modes import LandedState, Mode
from autopilot.navigator.base import NavigatorMode
from autopilot.navigator.navigator import wrap
from autopilot.navigator.rtl import ReturnPhases

TAKEOFF_LEG, RETURN_LEG, LAND_LEG = "takeoff", "rtl", "land"
CHAINED = (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM)  # items a linear leg runs straight on into, and
# a smooth leg flies through a waypoint toward
FLOWN_THROUGH = (NAV_WAYPOINT, NAV_LOITER_TIME)  # with no hold time (param1 0) and autocontinue
REST_SPEED = 0.05  # m/s: a reference slower than this starts a stopping leg from rest (a SmoothLeg)
POSITIONED = (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM, NAV_TAKEOFF)  # LAND's height is the ground's


class TrackedLeg:
    """A leg from the reference as it is (``start``: position, velocity, acceleration), flown as PX4
    flies toward a waypoint: velocity setpoints of ``planner`` (:class:`WaypointVelocity`) along the leg
    from ``prev``, through the jerk-limited :class:`VelocitySmoother` (MPC_ACC_HOR / _VERT,
    MPC_JERK_AUTO, the speed limits): no step in the reference.

    Without ``nxt`` it brakes to a stop at ``end`` (the rest of a smooth leg after DO_CHANGE_SPEED in
    flight, or a stop reached at speed): ``duration`` is known once it is ARRIVED_M from the end and
    slower than ARRIVED_SPEED (the last approach is exponential; the next leg starts from rest). With
    ``nxt`` (the waypoint after ``end``) it flies through ``end`` at PX4's corner speed: ``duration``
    0, the item done as soon as the vehicle is inside ``radius`` of ``end``."""

    ARRIVED_M, ARRIVED_SPEED = 0.01, 0.02

    def __init__(
        self,
        nav,
        start,
        end,
        speed: float,
        prev=None,
        nxt=None,
        radius: float | None = None,
        planner: WaypointVelocity | None = None,
    ):
        params = nav.params
        self.smoother = VelocitySmoother(start)
        nav.configure(self.smoother)
        self.smoother.jerk = params["MPC_JERK_AUTO"]
        radius = params["NAV_ACC_RAD"] if radius is None else radius
        self.end = tuple(end)
        self.prev = tuple(prev) if prev is not None else tuple(start[0])
        self.nxt = tuple(nxt) if nxt is not None else None
        self.planner = planner if planner is not None else WaypointVelocity()
        self._limits = WaypointLimits(
            speed,
            params["MPC_ACC_HOR"],
            params["MPC_ACC_VERT"],
            params["MPC_JERK_AUTO"],
            params["MPC_Z_VEL_MAX_UP"],
            params["MPC_Z_VEL_MAX_DN"],
            radius,
            params["MPC_XY_TRAJ_P"],
        )
        self.speed = speed
        self.duration = 0.0 if self.nxt is not None else math.inf
        self._t = 0.0

    def set_speed(self, speed: float) -> None:
        """DO_CHANGE_SPEED in flight: the rest of the leg at ``speed``."""
        self.speed = speed
        lim = self._limits
        self._limits = WaypointLimits(
            speed, lim.acc_xy, lim.acc_z, lim.jerk, lim.v_up, lim.v_down, lim.radius, lim.traj_p
        )

    def sample_full(self, t: float):
        dt, self._t = t - self._t, t
        sm = self.smoother
        p, v, a = sm.follow(dt, self.planner.velocity(sm.p, sm.v, self.prev, self.end, self.nxt, self._limits))
        if self.nxt is None and math.dist(p, self.end) < self.ARRIVED_M and math.hypot(*v) < self.ARRIVED_SPEED:
            self.duration = min(self.duration, t)
        return p, v, a


class MissionMode(NavigatorMode):
    mode = Mode.MISSION

    def __init__(self, nav):
        super().__init__(nav)
        self.phases = ReturnPhases(nav)
        self._jump_window_t, self._jumps_at_window = -math.inf, 0
        self._restart_path(((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        self._reset_leg()

    def _restart_path(self, start) -> None:
        """The flight through waypoints starts afresh from the reference ``start`` (p, v, a): no previous
        waypoint, the speed before a turn the reference's own."""
        self._ref_state = start
        self._last_target: Vec3 | None = None  # the waypoint reached last: the start of the leg flown through now
        self._planner = WaypointVelocity(math.hypot(start[1][0], start[1][1]))

    def _reset_leg(self) -> None:
        self.leg: Any = None  # None, TAKEOFF_LEG, RETURN_LEG, LAND_LEG or a LinearLeg / SmoothLeg
        self.leg_t = 0.0
        self.hold_until: float | None = None
        self.item_target = (0.0, 0.0, 0.0)
        self._climb_first = False  # the takeoff leg is the climb before a waypoint started on the ground
        self._v_prev = (0.0, 0.0, 0.0)

    @property
    def landing(self) -> bool:
        return self.leg in (LAND_LEG, RETURN_LEG) and self.phases.landing

    def refusal(self) -> CommandResult | None:
        nav = self.nav
        m = nav.mission
        if not m.store.items:
            return denied("Mission denied: no mission loaded")
        return self._required_items_refusal() or self._bounds_refusal()

    def _required_items_refusal(self) -> CommandResult | None:
        """MIS_TKO_LAND_REQ, with PX4's meaning: which takeoff and landing items a mission needs. 5: on
        the ground as 4, in the air a landing (PX4's "unless a VTOL approach": this vehicle has none)."""
        req = self.nav.params.get_int("MIS_TKO_LAND_REQ")
        if req == 0:
            return None
        items = self.nav.mission.store.items
        takeoff = any(i.command == NAV_TAKEOFF for i in items)
        landing = any(i.command in (NAV_LAND, NAV_RETURN_TO_LAUNCH) for i in items)
        rule = req if req != 5 else (4 if self.nav.vehicle.landed is LandedState.ON_GROUND else 2)
        if rule in (1, 3) and not takeoff:
            return denied(f"Mission denied: no takeoff item (MIS_TKO_LAND_REQ {req})")
        if rule in (2, 3) and not landing:
            where = ", needed in the air" if req == 5 else ""
            return denied(f"Mission denied: no landing item{where} (MIS_TKO_LAND_REQ {req})")
        if rule == 4 and takeoff != landing:
            return denied(f"Mission denied: a takeoff and a landing item, or neither (MIS_TKO_LAND_REQ {req})")
        return None

    def _bounds_refusal(self) -> CommandResult | None:
        """Every item with a position within the command limits of home (docs/safety.md)."""
        v = self.nav.vehicle
        if v.home is None or v.origin is None:
            return None  # no position yet: the position check refuses the mode first
        m = self.nav.mission
        for item in m.store.items:
            if item.command in POSITIONED:
                target = m.target_ned(item, v.origin, v.home, v.home)
                min_h = MIN_TAKEOFF_HEIGHT if item.command == NAV_TAKEOFF else MIN_HEIGHT
                bad = target_refusal(f"Mission denied: item {item.seq} {item.name}", target, v.home, min_h)
                if bad is not None:
                    return denied(bad)
        return None

    def activate(self, e: Estimate) -> None:
        m = self.nav.mission
        if m.finished:  # a finished mission restarts from its first item
            m.restart()
            m.goto(0)
        else:
            m.goto(m.store.current)
        self._reset_leg()
        self._restart_path(self.nav.start)
        self._v_prev = self.nav.shaper.v
        self.nav.say(INFO, f"Mission: item {m.store.current} {m.item.name if m.item else ''}")

    def jump_to(self, seq: int, e: Estimate) -> None:
        """MISSION_SET_CURRENT while flying the mission: fly to ``seq`` from here."""
        self.nav.mission.goto(seq)
        self._reset_leg()
        self.nav.start_from_vehicle(e)
        self._restart_path(self.nav.start)
        self._v_prev = self.nav.shaper.v

    def replaced(self) -> None:
        self._reset_leg()

    def cruise_changed(self) -> str:
        """DO_CHANGE_SPEED while flying the mission: as a DO_CHANGE_SPEED item from now on, and the
        leg flown now at the new speed from where its reference is."""
        nav = self.nav
        nav.mission.speed = nav.cruise_speed
        if self.leg in (LAND_LEG, RETURN_LEG):  # as RTL: its return leg at the new speed
            return self.phases.cruise_changed()
        leg, ref = self.leg, nav.reference
        if ref is None or not isinstance(leg, (LinearLeg, SmoothLeg, TrackedLeg)):
            return ""
        speed = min(
            nav.mission.speed or nav.params["MPC_XY_CRUISE"], _line_speed_limit(ref.position, leg.end, nav.params)
        )
        if isinstance(leg, TrackedLeg):  # flying through, or braking to its end: the rest at the new speed
            leg.set_speed(speed)
            return ""
        if self.leg_t >= leg.duration:
            return ""
        if isinstance(leg, LinearLeg):  # the paper's reference: constant speed, a step at the change as at a corner
            self.leg = LinearLeg(cast(Vec3, tuple(ref.position)), leg.end, speed)
        else:
            self.leg = TrackedLeg(nav, (ref.position, ref.velocity, ref.acceleration), leg.end, speed)
        self.leg_t = 0.0
        return ""

    def on_ground(self) -> None:
        m = self.nav.mission
        if self.leg in (LAND_LEG, RETURN_LEG) and not m.finished:
            m.advance()  # the landing item is done once on the ground
            self.nav.say(INFO, "Mission finished: landed")

    # ------------------------------------------------------------------ step
    def _spinning(self) -> bool:
        """More than MAX_JUMPS_PER_SECOND DO_JUMPs within a second of flight: a loop that flies
        nothing (upload refuses the plain ones; this catches the rest)."""
        m, t = self.nav.mission, self.nav.vehicle.time
        if t - self._jump_window_t >= 1.0:
            self._jump_window_t, self._jumps_at_window = t, m.jumps_done
            return False
        return m.jumps_done - self._jumps_at_window > MAX_JUMPS_PER_SECOND

    def step(self, e: Estimate, dt: float) -> ReferenceSample:
        nav = self.nav
        m = nav.mission
        s = nav.shaper
        if not m.finished and self._spinning():
            m.stop()
            nav.say(WARNING, "Mission stopped: DO_JUMP loop flies nothing, holding")
        item = m.item
        if m.finished or item is None:
            p, v, a = s.step(dt)
            if nav.vehicle.landed is not LandedState.ON_GROUND and m.finished:
                nav.say(INFO, "Mission finished, holding")
                self.next_mode = Mode.HOLD
            return ReferenceSample(p, v, a, nav.step_yaw(dt))
        if self.leg is None:
            self._setup(item, e, s.p)
        if self.leg in (LAND_LEG, RETURN_LEG):
            self.phases.progress()
            ref = nav.shaped(e, dt)
        else:
            yaw = nav.step_yaw(dt)
            if self.leg == TAKEOFF_LEG:
                p, v, a = s.step(dt, nav.speed)
                if s.arrived and abs(e.position[2] - s.target[2]) < nav.params["NAV_ACC_RAD"]:
                    if not self._climb_first:  # a takeoff item is done; a climb before a waypoint is not an item
                        m.advance()
                    self._reset_leg_keep_velocity()
                ref = ReferenceSample(p, v, a, yaw)
            else:
                ref = self._fly_leg(item, e, dt, yaw)
        self._ref_state = (ref.position, ref.velocity, ref.acceleration)
        return ref

    def _fly_leg(self, item: MissionItem, e: Estimate, dt: float, yaw: float) -> ReferenceSample:
        """A leg to a waypoint or loiter point."""
        self.leg_t += dt
        leg = self.leg
        vp = self._v_prev
        if isinstance(leg, LinearLeg):
            p, v = leg.sample(self.leg_t)
            excess = self.leg_t - leg.duration
            if excess >= 0.0 and self._item_done(e, item):
                m = self.nav.mission
                nxt = m.item
                if not m.finished and nxt is not None and nxt.command in CHAINED:
                    # straight on into the next leg: the paper's reference never stops. Only an item done
                    # in the step its leg ended carries the overshoot; after a hold or a wait the next
                    # leg starts from its beginning
                    self._setup(nxt, e, leg.end)
                    self.leg_t = excess if excess < dt + 1e-9 else 0.0
                    p, v = self.leg.sample(self.leg_t)
            lim = self.nav.params["TRI_MIS_ACC"]
            a = ((v[0] - vp[0]) / dt, (v[1] - vp[1]) / dt, (v[2] - vp[2]) / dt) if dt > 0 else (0.0, 0.0, 0.0)
            n = math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2)
            if n > lim:
                a = (a[0] * lim / n, a[1] * lim / n, a[2] * lim / n)
            self.nav.shaper.reset(p, v)
        else:
            p, v, a = leg.sample_full(self.leg_t)
            if self.leg_t >= leg.duration:
                self._item_done(e, item)
            self.nav.shaper.reset(p, v, a)  # what follows a stop (Hold at the end, a landing) starts without a step
        self._v_prev = v
        return ReferenceSample(p, v, a, yaw)

    def _setup(self, item: MissionItem, e: Estimate, here) -> None:
        """Start flying ``item`` from the reference point ``here``."""
        nav = self.nav
        m, s, params = nav.mission, nav.shaper, nav.params
        home = nav.vehicle.home if nav.vehicle.home is not None else e.position
        target = m.target_ned(item, nav.vehicle.origin, home, here)
        self.item_target = target
        self.hold_until = None
        if item.command in POSITIONED and item.command != NAV_TAKEOFF and nav.vehicle.landed is LandedState.ON_GROUND:
            # started on the ground at a waypoint (PX4, MIS_TKO_LAND_REQ 0): climb straight up to its
            # altitude, at least MIS_TAKEOFF_ALT above home, then fly the item from there
            self.leg, self._climb_first = TAKEOFF_LEG, True
            s.target = (here[0], here[1], min(target[2], home[2] - params["MIS_TAKEOFF_ALT"], here[2]))
            nav.speed = params["MPC_TKO_SPEED"]
            nav.say(INFO, f"Mission: climbing to {home[2] - s.target[2]:.1f} m above home before item {item.seq}")
        elif item.command == NAV_TAKEOFF:
            self.leg = TAKEOFF_LEG
            s.target = (here[0], here[1], min(target[2], here[2]))
            nav.speed = params["MPC_TKO_SPEED"]
        elif item.command == NAV_RETURN_TO_LAUNCH:
            self.leg = RETURN_LEG
            self.phases.go_back(here)  # as Return: RTL_TYPE's destination and path
        elif item.command == NAV_LAND:
            self.leg = LAND_LEG
            if math.hypot(target[0] - here[0], target[1] - here[1]) > params["NAV_ACC_RAD"]:
                self.phases.fly_to(here, target)
            else:
                self.phases.land_here(landing_text="")
        else:
            speed = min(m.speed or params["MPC_XY_CRUISE"], _line_speed_limit(here, target, params))
            if params.get_int("TRI_MIS_REF") == 1:
                self.leg = LinearLeg(tuple(here), target, speed)
            else:
                self.leg = self._smooth_leg(item, here, target, speed)
            self.leg_t = 0.0
            if math.isfinite(item.param4) and item.command == NAV_WAYPOINT:
                nav.yaw_target = wrap(math.radians(item.param4))

    def _smooth_leg(self, item: MissionItem, here, target, speed: float):
        """The default leg to a waypoint or loiter point: flown through toward the next one when PX4
        would (:meth:`_next_flown_toward`), else to a stop; from rest a stop is a SmoothLeg."""
        nav = self.nav
        nxt = self._next_flown_toward(item, target)
        p0, v0, a0 = self._ref_state
        if nxt is None and math.sqrt(v0[0] * v0[0] + v0[1] * v0[1] + v0[2] * v0[2]) < REST_SPEED:
            return SmoothLeg(tuple(here), target, speed, nav.params["MPC_ACC_HOR"], nav.params["MPC_JERK_AUTO"])
        speed = min(nav.mission.speed or nav.params["MPC_XY_CRUISE"], _line_speed_limit(p0, target, nav.params))
        prev = self._last_target if self._last_target is not None else p0
        return TrackedLeg(nav, self._ref_state, target, speed, prev, nxt, self._acceptance_radius(item), self._planner)

    def _next_flown_toward(self, item: MissionItem, target):
        """Where the vehicle flies on through ``item`` to (local NED), or None where it stops: PX4's next
        setpoint of the triplet, valid for an item that autocontinues with no hold time (param1 0)
        when the next position item is a waypoint or loiter item."""
        if item.command not in FLOWN_THROUGH or item.param1 > 0.0 or not item.autocontinue:
            return None
        m, v = self.nav.mission, self.nav.vehicle
        nxt = m.next_position_item()
        if nxt is None or nxt.command not in CHAINED:
            return None
        home = v.home if v.home is not None else target
        return m.target_ned(nxt, v.origin, home, target)

    def _acceptance_radius(self, item: MissionItem) -> float:
        """A waypoint's param2 when it gives one, else NAV_ACC_RAD."""
        return item.param2 if item.command == NAV_WAYPOINT and item.param2 > 0 else self.nav.params["NAV_ACC_RAD"]

    def _item_done(self, e: Estimate, item: MissionItem) -> bool:
        """At the end of a leg: once inside the acceptance radius, hold param1 s, then advance."""
        if item.command == NAV_LOITER_UNLIM:
            return False
        radius = self._acceptance_radius(item)
        t = self.nav.vehicle.time
        if self.hold_until is None:
            if math.dist(e.position, self.item_target) > radius:
                return False
            self.hold_until = t + max(0.0, item.param1)
        if t + 1e-9 >= self.hold_until:
            self._last_target = self.item_target
            self.nav.mission.advance()
            self._reset_leg_keep_velocity()
            return True
        return False

    def _reset_leg_keep_velocity(self) -> None:
        v_prev = self._v_prev
        self._reset_leg()
        self._v_prev = v_prev


def _line_speed_limit(start, end, params) -> float:
    """The fastest a straight leg may be flown: MPC_XY_VEL_MAX along its horizontal part,
    MPC_Z_VEL_MAX_UP / _DN along its vertical part."""
    d = (end[0] - start[0], end[1] - start[1], end[2] - start[2])
    length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    if length < 1e-9:
        return math.inf
    limit = math.inf
    h = math.hypot(d[0], d[1]) / length
    if h > 1e-9:
        limit = params["MPC_XY_VEL_MAX"] / h
    z = d[2] / length
    if abs(z) > 1e-9:
        limit = min(limit, (params["MPC_Z_VEL_MAX_DN"] if z > 0 else params["MPC_Z_VEL_MAX_UP"]) / abs(z))
    return limit
