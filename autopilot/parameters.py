"""The vehicle's parameters: every package's declarations, in the order of the PARAM_VALUE index.

A package declares the parameters its code reads in its own ``params.py`` (as PX4's module.yaml sits in
its module's folder), in groups of related ones. :data:`DECLARING` lists those modules; :data:`GROUPS`
lists their groups in the order of the PARAM_VALUE index, which ground stations and MAVLink clients key
their copies by (a new group goes at the end). :func:`declarations` is what a
:class:`autopilot.system.params.ParamStore` holds: every declared parameter, each once.
"""

from __future__ import annotations

import functools

from autopilot.commander import params as commander
from autopilot.control import params as control
from autopilot.estimation import params as estimation
from autopilot.logger import params as logger
from autopilot.navigator import params as navigator
from autopilot.system import params as system
from autopilot.system.params import ParamDef

DECLARING = (control, estimation, navigator, commander, logger, system)

GROUPS: tuple[tuple[ParamDef, ...], ...] = (
    control.CONTROLLER,
    estimation.ESTIMATOR,
    navigator.NAVIGATION,
    commander.MISSION_CHECK,
    navigator.MODES,
    commander.FAILSAFES,
    commander.GEOFENCE,
    commander.AUTO_DISARM,
    commander.BATTERY,
    system.SYSTEM,
    logger.LOGGING,
    commander.FAILURE_DETECTION,
    control.ENVELOPE,
    navigator.FOLLOW,
    estimation.EKF,
    estimation.BARO,
    control.OUTPUTS,
    estimation.NOISE,  # after the rest: the indices ground stations cached before it came stay theirs
)


@functools.cache
def declarations() -> tuple[ParamDef, ...]:
    """Every parameter in PARAM_VALUE order; raises when GROUPS and the modules' PARAMS disagree (a group
    left out or listed twice, a name declared twice)."""
    defs = tuple(d for group in GROUPS for d in group)
    listed = sorted(d.name for d in defs)
    declared = sorted(d.name for module in DECLARING for d in module.PARAMS)
    if listed != declared or len(set(listed)) != len(listed):
        raise RuntimeError(
            "autopilot/parameters.py: GROUPS and the declaring modules' PARAMS differ: "
            f"{sorted(set(listed) ^ set(declared))} or a name twice"
        )
    return defs
