"""Pre-arm checks, pure: what must hold before the vehicle may arm."""

from __future__ import annotations

from autopilot.commander.battery import CRITICAL

FORCE_ARM_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: arm or disarm whatever the checks say (PX4)


TERMINATED = "flight terminated, restart the autopilot"  # latched (MAVLink: "until it has been power-cycled")


def preflight_problems(commander) -> list[str]:
    """Every reason the vehicle may not arm now, most basic first (empty: ready)."""
    problems = []
    if commander.terminated:  # latched until the autopilot restarts
        problems.append(TERMINATED)
    if commander.sensor_link_problem:  # the simulator is silent (the HIL link's report)
        problems.append(commander.sensor_link_problem)
    if not commander.estimate_valid():
        problems.append("no valid state estimate")
    if commander.home is None:
        problems.append("home position not set")
    if commander.battery.warning >= CRITICAL:  # PX4 refuses to arm below BAT_CRIT_THR; low only warns
        problems.append(f"battery critically low ({commander.battery.remaining:.0%})")
    if commander.battery.disconnected(commander.time):
        problems.append("battery disconnected (no report)")
    gc = commander.params.gain_check()
    if not gc.ok:
        problems.append(f"gains fail the gain check: {gc.reason}")
    outside = commander.geofence.arming_problem(commander.monitor_context)
    if outside is not None:
        problems.append(outside)
    return problems
