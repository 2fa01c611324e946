"""What the in-process flight tests share (no sockets): a vehicle armed, taken off and holding."""

from __future__ import annotations

from autopilot.system.modes import LandedState, Mode


def take_off(v, settle: float = 0.2, climb: float = 6.0):
    """``v`` (a SimulatedVehicle) after ``settle`` s on the ground, armed, taken off (MIS_TAKEOFF_ALT) and
    ``climb`` s later holding in the air; returned for chaining."""
    v.run(settle)
    assert v.commander.arm().ok and v.commander.nav_commands.takeoff().ok
    v.run(climb)
    assert v.commander.mode is Mode.HOLD and v.commander.landed is LandedState.IN_AIR
    return v
