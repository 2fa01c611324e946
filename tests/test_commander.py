"""The commander alone (autopilot/commander/commander.py): arming, mode rules and their
refusals, commands, on synthetic estimates; no plant, no controller, milliseconds."""

import ast
import dataclasses
import math
import re
from pathlib import Path

import pytest

from trisitl_foundation.rotations import IDENTITY

from autopilot.system.command_result import Result
from autopilot.commander import Commander
from autopilot.commander.monitors import MonitorContext
from autopilot.commander.vehicle_status import VehicleView
from autopilot.estimation.estimator import Estimate
from autopilot.system.events import HomeChanged, StatusText
from autopilot.missions.mission import FRAME_LOCAL_NED, NAV_LAND, NAV_TAKEOFF, NAV_WAYPOINT, MissionItem, MissionStore
from autopilot.system.modes import LandedState, Mode
from autopilot.navigator.offboard import SetpointFrame
from autopilot.system.params import ParamStore

ORIGIN = (47.397742, 8.545594, 488.0)


def estimate(t, position=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0), horizontal_valid=True):
    return Estimate(
        t,
        position,
        velocity,
        IDENTITY,
        (1.0, 0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0),
        *ORIGIN,
        horizontal_valid=horizontal_valid,
    )


@pytest.fixture
def commander():
    return Commander(1.12 * 9.81, ParamStore(1.12))


def test_home_is_set_at_the_first_estimate_and_said(commander):
    c = commander
    c.observe(0.0, None, None)
    assert c.home is None and c.preflight_problems()[0] == "no valid state estimate"
    c.observe(0.01, estimate(0.01, (1.0, 2.0, -0.1)), ORIGIN)
    assert c.home == (1.0, 2.0, -0.1) and c.preflight_problems() == []
    events = c.events.drain()
    assert any(isinstance(ev, HomeChanged) for ev in events)
    assert StatusText(6, "Home position set") in events


def test_arming_refusals_and_force(commander):
    c = commander
    r = c.arm()
    assert r.result is Result.DENIED and r.reason == "Arming denied: no valid state estimate"
    assert c.arm(force=True).ok and c.armed
    assert c.disarm().ok and not c.armed


def test_mode_rules_give_the_reasons_users_see(commander):
    c = commander
    c.observe(0.0, None, None)
    assert c.set_mode(Mode.HOLD).ok  # the mode it is in: nothing to do
    r = c.set_mode(Mode.POSCTL)
    assert r.result is Result.TEMPORARILY_REJECTED and r.reason == "POSCTL denied: no position estimate"
    assert c.set_mode(Mode.MISSION).reason == "Mission denied: no mission loaded"
    assert c.set_mode(Mode.OFFBOARD).reason == "Offboard denied: no setpoint stream"
    assert c.set_mode(Mode.RTL).reason == "AUTO_RTL denied: no position estimate"
    assert c.nav_commands.land().result is Result.TEMPORARILY_REJECTED
    c.observe(0.1, estimate(0.1, horizontal_valid=False), ORIGIN)  # attitude and height, no position
    assert c.nav_commands.land().ok and c.mode is Mode.LAND  # landing needs no position
    assert c.set_mode(Mode.HOLD).result is Result.TEMPORARILY_REJECTED
    assert c.mode is Mode.LAND  # a refusal changes nothing
    c.observe(0.2, estimate(0.2), ORIGIN)
    assert c.set_mode(Mode.HOLD).ok


@pytest.mark.parametrize(
    "req, has, refused",
    [
        (0, (), None),
        (1, (), "no takeoff item"),
        (1, (NAV_TAKEOFF,), None),
        (2, (NAV_TAKEOFF,), "no landing item"),
        (2, (NAV_LAND,), None),
        (3, (NAV_TAKEOFF,), "no landing item"),
        (3, (NAV_LAND,), "no takeoff item"),
        (3, (NAV_TAKEOFF, NAV_LAND), None),
        (4, (), None),
        (4, (NAV_TAKEOFF, NAV_LAND), None),
        (4, (NAV_LAND,), "or neither"),
        (5, (), None),
        (5, (NAV_TAKEOFF, NAV_LAND), None),
        (5, (NAV_LAND,), "or neither"),  # on the ground: as 4
    ],
)
def test_mis_tko_land_req_has_px4s_meaning(req, has, refused):
    rows = [MissionItem(0, FRAME_LOCAL_NED, NAV_WAYPOINT, 1, 1, 0, 0, 0, math.nan, 3.0, 0.0, -3.0)]
    rows += [
        MissionItem(k + 1, FRAME_LOCAL_NED, cmd, 0, 1, 0, 0, 0, math.nan, 0.0, 0.0, -3.0) for k, cmd in enumerate(has)
    ]
    store = MissionStore()
    store.replace(rows)
    c = Commander(1.12 * 9.81, ParamStore(1.12, overrides={"MIS_TKO_LAND_REQ": req}), store)
    c.observe(0.0, estimate(0.0), ORIGIN)
    assert c.arm().ok and c.landed is LandedState.ON_GROUND
    r = c.set_mode(Mode.MISSION)  # on the ground, the first item a waypoint: PX4 flies it when nothing is required
    if refused is None:
        assert r.ok, r.reason
    else:
        assert r.result is Result.DENIED and refused in r.reason and "MIS_TKO_LAND_REQ" in r.reason


def test_offboard_needs_a_fresh_stream_of_valid_setpoints(commander):
    c = commander
    c.observe(0.0, estimate(0.0), ORIGIN)
    assert (
        c.nav_commands.offboard_setpoint(SetpointFrame.LOCAL_NED, (math.nan, 0, 0), None, None, None, None).result
        is Result.DENIED
    )
    assert c.set_mode(Mode.OFFBOARD).result is Result.DENIED  # the refused one does not count
    assert c.nav_commands.offboard_setpoint(SetpointFrame.LOCAL_NED, (1.0, 0.0, -2.0), None, None, None, None).ok
    assert c.set_mode(Mode.OFFBOARD).ok
    c.observe(5.0, estimate(5.0), ORIGIN)  # stale after COM_OF_LOSS_T = 1 s
    assert c.set_mode(Mode.HOLD).ok
    assert c.set_mode(Mode.OFFBOARD).reason == "Offboard denied: no setpoint stream"


def test_each_mode_change_is_said_once(commander):
    c = commander
    c.observe(0.0, estimate(0.0), ORIGIN)
    c.events.drain()
    assert c.set_mode(Mode.POSCTL).ok and c.set_mode(Mode.POSCTL).ok
    texts = [ev.text for ev in c.events.drain() if isinstance(ev, StatusText)]
    assert texts == ["Mode POSCTL"]


def _attribute_chains(tree):
    """Every ``a.b.c`` of the module, as the tuple of its names (``("self", "nav", "active")``)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            chain, n = [node.attr], node.value
            while isinstance(n, ast.Attribute):
                chain.append(n.attr)
                n = n.value
            if isinstance(n, ast.Name):
                chain.append(n.id)
            yield tuple(reversed(chain))


def _reaches(held, commander) -> bool:
    """``held`` is the commander, one of its bound methods, or a function whose closure holds it."""
    cells = [cell.cell_contents for cell in getattr(held, "__closure__", None) or ()]
    return any(x is commander or getattr(x, "__self__", None) is commander for x in [held, *cells])


def test_commander_and_navigator_meet_only_through_their_doors():
    """The navigator reads the vehicle through a read-only VehicleView and holds nothing of the commander
    (no module of it imports the commander's package or names it); the commander asks the Navigator, never
    one of its modes (no ``navigator.modes[...]``, ``navigator.active``), and only the navigator package
    indexes the navigator's modes."""
    c = Commander(1.12 * 9.81, ParamStore(1.12))
    view = c.navigator.vehicle
    assert isinstance(view, VehicleView)
    assert not hasattr(view, "set_mode") and not hasattr(view, "arm") and not hasattr(view, "params")
    with pytest.raises(AttributeError):
        view.home = (0.0, 0.0, 0.0)
    assert view.time == c.time and view.armed is c.armed and view.landed is c.landed
    held = [getattr(view, name) for name in VehicleView.__slots__] + list(vars(c.navigator).values())
    held += [v for mode in c.navigator.modes.values() for v in vars(mode).values()]
    assert not [h for h in held if _reaches(h, c)]

    root = Path(__file__).resolve().parents[1]
    for path in sorted((root / "autopilot" / "navigator").glob("*.py")):
        tree = ast.parse(path.read_text())
        imported = [
            name
            for node in ast.walk(tree)
            if isinstance(node, (ast.Import, ast.ImportFrom))
            for name in ([node.module or ""] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names])
        ]
        assert not [m for m in imported if m.startswith("autopilot.commander")], path.name
        names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
        assert not {"Commander", "commander"} & names, path.name
        assert not [ch for ch in _attribute_chains(tree) if "commander" in ch or "_c" in ch], path.name
    for path in sorted((root / "autopilot" / "commander").glob("*.py")):
        reach = [
            ch
            for ch in _attribute_chains(ast.parse(path.read_text()))
            for i, name in enumerate(ch[:-1])
            if name in ("navigator", "nav") and ch[i + 1] in ("modes", "active")
        ]
        assert reach == [], path.name
    outside = [
        str(p.relative_to(root))
        for pkg in ("autopilot", "trisitl", "gcs_scripts", "sitl_plant")
        for p in (root / pkg).rglob("*.py")
        if "navigator" not in p.parts and re.search(r"\.modes\[", p.read_text())
    ]
    assert outside == []


def test_monitors_are_asked_with_their_typed_context_not_the_commander(commander):
    """Every failsafe monitor is called with the frozen MonitorContext (what monitors read), never with
    the commander; the context holds none of the commander either."""
    c = commander
    seen = []
    for m in c.monitors:
        m.check = (lambda check: lambda ctx, e, t: (seen.append(ctx), check(ctx, e, t))[1])(m.check)
    c.observe(0.0, estimate(0.0), ORIGIN)
    assert c.arm().ok
    c.step(estimate(0.004), 0.004, None)  # the first step asks every monitor (no deadline yet)
    assert len(seen) == len(c.monitors) and all(type(ctx) is MonitorContext for ctx in seen)
    assert dataclasses.is_dataclass(MonitorContext)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.monitor_context.status = None
    fields = [getattr(c.monitor_context, f.name) for f in dataclasses.fields(MonitorContext)]
    assert not [v for v in fields if _reaches(v, c)]
    assert c.monitor_context.armed and c.monitor_context.home == c.home and c.monitor_context.mode is c.mode
