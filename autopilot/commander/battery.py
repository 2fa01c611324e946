"""The battery as the commander sees it, pure: the estimate, its warning level and the failsafe monitor.

The estimate comes from the plant's BATTERY_STATUS (a smart battery: voltage, current and the
remaining charge); a report without the remaining charge is estimated from the voltage as PX4's
voltage-based estimate does, linear from BAT1_V_EMPTY to BAT1_V_CHARGED per cell. The warning level is
PX4's (battery_status WARNING_*): below BAT_LOW_THR low, below BAT_CRIT_THR critical, below
BAT_EMERGEN_THR emergency; in the air it only rises (a sag that recovers does not clear it).

Actions (PX4's COM_LOW_BAT_ACT, commander/failsafe/failsafe.cpp): low warns; critical warns (0),
lands (2) or returns (3); emergency warns (0) or lands (2, 3). The user may leave the mode a battery
failsafe chose (PX4 clears these on a mode change). Arming is refused at critical and below (PX4's
battery check).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from autopilot.commander.failsafe import Action, Condition
from autopilot.system.events import CRITICAL as SEVERITY_CRITICAL, EMERGENCY as SEVERITY_EMERGENCY, WARNING

if TYPE_CHECKING:
    from autopilot.commander.monitors import MonitorContext

NONE, LOW, CRITICAL, EMERGENCY = range(4)  # PX4's battery_status WARNING_*; MAV_BATTERY_CHARGE_STATE is this + 1

_LOW = Condition("battery low", Action.WARN, "Low battery level, return advised", WARNING)
_CONDITIONS = {  # (level, COM_LOW_BAT_ACT) -> what the commander acts on
    (CRITICAL, 0): Condition(
        "battery critical", Action.WARN, "Critical battery level, landing advised", SEVERITY_CRITICAL
    ),
    (CRITICAL, 2): Condition("battery critical", Action.LAND, "Failsafe: battery critical, landing", SEVERITY_CRITICAL),
    (CRITICAL, 3): Condition(
        "battery critical", Action.RTL, "Failsafe: battery critical, returning", SEVERITY_CRITICAL
    ),
    (EMERGENCY, 0): Condition(
        "battery emergency", Action.WARN, "Emergency battery level, land now", SEVERITY_EMERGENCY
    ),
    (EMERGENCY, 2): Condition(
        "battery emergency", Action.LAND, "Failsafe: battery emergency, landing", SEVERITY_EMERGENCY
    ),
}
_CONDITIONS[(EMERGENCY, 3)] = _CONDITIONS[(EMERGENCY, 2)]
REPORT_TIMEOUT = 2.0  # s (plant clock) without a report from a pack that reported: disconnected (PX4's
# battery module flags a pack whose reports stop as not connected)
_DISCONNECTED = Condition(
    "battery disconnected", Action.WARN, "Battery disconnected: no report for 2 s", SEVERITY_CRITICAL
)
_RETURN_WITHOUT_HOME = Condition(
    "battery critical", Action.LAND, "Failsafe: battery critical, landing (no home)", SEVERITY_CRITICAL
)


class BatteryEstimate:
    """The last report: ``voltage`` (V), ``current`` (A, NaN unknown), ``remaining`` (0..1), ``consumed``
    (Ah drawn, None unknown), ``warning`` (NONE..EMERGENCY); ``known`` once a report came, ``last`` its
    time (plant clock)."""

    def __init__(self):
        self.known = False
        self.last = -math.inf
        self.voltage = self.current = math.nan
        self.remaining = 1.0
        self.consumed = None
        self.warning = NONE

    def update(
        self,
        voltage: float,
        current: float,
        remaining: float | None,
        params,
        armed: bool,
        consumed: float | None = None,
        t: float | None = None,
    ) -> None:
        if t is not None:
            self.last = t
        if remaining is None:  # from the voltage, per cell, linear between empty and charged (PX4's)
            empty, full = params["BAT1_V_EMPTY"], params["BAT1_V_CHARGED"]
            remaining = min(max((voltage / params.get_int("BAT1_N_CELLS") - empty) / (full - empty), 0.0), 1.0)
        self.known = True
        self.voltage, self.current, self.remaining, self.consumed = voltage, current, remaining, consumed
        if remaining < params["BAT_EMERGEN_THR"]:
            level = EMERGENCY
        elif remaining < params["BAT_CRIT_THR"]:
            level = CRITICAL
        elif remaining < params["BAT_LOW_THR"]:
            level = LOW
        else:
            level = NONE
        self.warning = max(self.warning, level) if armed else level

    def disconnected(self, t: float) -> bool:
        """A pack that reported has been silent for REPORT_TIMEOUT (a failure, or the plant lost)."""
        return self.known and t - self.last > REPORT_TIMEOUT


class BatteryMonitor:
    """The battery's warning level while armed: COM_LOW_BAT_ACT. Looked at every step once a level is
    reached (``deadline`` -inf), never before."""

    def __init__(self):
        self.estimate = BatteryEstimate()

    @property
    def deadline(self) -> float:
        b = self.estimate
        return -math.inf if b.warning != NONE else b.last + REPORT_TIMEOUT if b.known else math.inf

    def check(self, c: "MonitorContext", e, t: float) -> Condition | None:
        b = self.estimate
        if not c.armed:
            return None
        if b.disconnected(t):
            return _DISCONNECTED
        level = b.warning
        if level == NONE:
            return None
        if level == LOW:
            return _LOW
        condition = _CONDITIONS[(level, c.params.get_int("COM_LOW_BAT_ACT"))]
        return _RETURN_WITHOUT_HOME if condition.action is Action.RTL and c.home is None else condition
