"""The parameters of the flight log: when to log, and which topic sets (PX4's SDLOG_*).

Declared here, beside ``log_topics.py`` (whose ``PROFILES`` are SDLOG_PROFILE's bits); the shell's
``autopilot/mavlink/ulogger.py`` reads both at its start. ``autopilot/parameters.py`` puts the group
in the PARAM_VALUE order.
"""

from __future__ import annotations

from autopilot.system.params import INT32, ParamDef

# --- the flight log (autopilot/mavlink/ulogger.py, docs/logs.md); PX4's SDLOG_*
LOGGING: tuple[ParamDef, ...] = (
    ParamDef(
        "SDLOG_MODE",
        0,
        -1,
        4,
        INT32,
        "when to log: -1 never, 0 from arming to disarming (a file per flight), "
        "1 from boot until the first disarm, 2 from boot until shutdown, 3 while "
        "AUX1 > 30 % (no AUX1 here: never), 4 from the first arming until shutdown",
        reboot=True,
    ),
    ParamDef(
        "SDLOG_PROFILE",
        1,
        0,
        4095,
        INT32,
        "logged topic sets (bits): 0 default, 1 estimator replay, "
        "3 system identification, 4 high rate (others: no topics here)",
        reboot=True,
    ),
)

PARAMS = LOGGING
