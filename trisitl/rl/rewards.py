"""The reward of the tri-rotor environments: named terms, each with its weight and its units.

Every step's reward is the sum of the terms below, worked out on the plant's truth (whatever the
agent observes). The rates are per second of flight, multiplied by the control period ``dt``, so
an episode's return does not depend on the control rate; the events count once.

| term | value in one step | weight's units |
| --- | --- | --- |
| ``alive`` | ``+alive dt`` | per s flown |
| ``position`` | ``-position |e_x| dt``, ``e_x`` the position error from the task's reference (m) | per m, per s |
| ``velocity`` | ``-velocity |e_v| dt``, ``e_v`` the velocity error (m/s) | per m/s, per s |
| ``tilt`` | ``-tilt theta dt``, ``theta`` the body z axis' angle from the vertical (rad) | per rad, per s |
| ``angular_velocity`` | ``-angular_velocity |Omega| dt`` (rad/s, body) | per rad/s, per s |
| ``action_rate`` | ``-action_rate |a_k - a_(k-1)|``, the normalised action's change | per unit of change |
| ``lost`` | ``-lost`` in the step control is lost (the episode then ends) | once |
| ``waypoint`` | ``+waypoint`` for each waypoint reached (Waypoint-v0) | once each |
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from trisitl_foundation.compiled import jitable, pmax, pmin


@dataclass(frozen=True)
class RewardWeights:
    alive: float = 1.0
    position: float = 1.0
    velocity: float = 0.1
    tilt: float = 0.0
    angular_velocity: float = 0.05
    action_rate: float = 0.01
    lost: float = 100.0
    waypoint: float = 10.0

    def __post_init__(self):
        for name in TERMS:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)):
                raise ValueError(f"reward weight {name} must be a finite number, got {v!r}")

    @classmethod
    def of(cls, weights) -> "RewardWeights":
        """``weights``: None (the defaults), a RewardWeights, or a dict of some of the terms."""
        if weights is None:
            return cls()
        if isinstance(weights, cls):
            return weights
        if not isinstance(weights, dict):
            raise ValueError(f"reward must be a dict of weights or a RewardWeights, got {type(weights).__name__}")
        unknown = sorted(set(weights) - set(TERMS))
        if unknown:
            raise ValueError(f"unknown reward term {unknown[0]!r} (one of {', '.join(TERMS)})")
        return dataclasses.replace(cls(), **weights)


TERMS = tuple(f.name for f in dataclasses.fields(RewardWeights))  # the reward's terms, in their order


# why control is lost (step_outcome's code): in control, a non-finite state, the tilt, the position error
IN_CONTROL, NON_FINITE, TILTED, STRAYED = 0, 1, 2, 3


@jitable
def dist3(a0, a1, a2, b0, b1, b2):
    """The distance between two points (or the norm of a vector, with ``b`` zero)."""
    d0, d1, d2 = a0 - b0, a1 - b1, a2 - b2
    return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@jitable
def step_outcome(x, v, R, w, ref_x, ref_v, lost_tilt, lost_error):
    """What a step's reward and end are worked out on, from the truth ``x``, ``v``, ``R``, ``w``
    and the reference: (position error, velocity error, tilt, angular speed, why control is lost:
    IN_CONTROL, NON_FINITE, TILTED beyond ``lost_tilt`` rad or STRAYED beyond ``lost_error`` m)."""
    e_x = dist3(x[0], x[1], x[2], ref_x[0], ref_x[1], ref_x[2])
    e_v = dist3(v[0], v[1], v[2], ref_v[0], ref_v[1], ref_v[2])
    tilt = math.acos(pmax(-1.0, pmin(1.0, R[2][2])))
    wn = dist3(w[0], w[1], w[2], 0.0, 0.0, 0.0)
    code = IN_CONTROL
    finite = True
    for c in (x[0], x[1], x[2], v[0], v[1], v[2], w[0], w[1], w[2]):
        if not math.isfinite(c):
            finite = False
    if not finite:
        code = NON_FINITE
    elif tilt > lost_tilt:
        code = TILTED
    elif e_x > lost_error:
        code = STRAYED
    return e_x, e_v, tilt, wn, code


@jitable
def action_change(a, last):
    """``|a - last|_1`` of two actions, summed in order (the action_rate term's change)."""
    s = 0.0
    for i in range(len(a)):
        s += abs(a[i] - last[i])
    return s


def lost_message(code: int, t: float, tilt: float, position_error: float, lost_tilt: float, lost_error: float) -> str:
    """``info["lost"]`` of a step: empty in control, else why control is lost."""
    if code == NON_FINITE:
        return f"non-finite state at t={t:.3f} s"
    if code == TILTED:
        return f"tilt {math.degrees(tilt):.1f} deg > {math.degrees(lost_tilt):g}"
    if code == STRAYED:
        return f"position error {position_error:.2f} m > {lost_error:g}"
    return ""


@jitable
def terms_of(w, dt, position_error, velocity_error, tilt, angular_speed, action_change, lost, waypoints_reached):
    """Each term's share of one step's reward, in :data:`TERMS`' order, the weights ``w`` in that
    order too. A lost step counts its position error as ``lost_error`` and no angular speed (the
    caller's values)."""
    return (
        w[0] * dt,
        -w[1] * position_error * dt,
        -w[2] * velocity_error * dt,
        -w[3] * tilt * dt,
        -w[4] * angular_speed * dt,
        -w[5] * action_change,
        -w[6] if lost else 0.0,
        w[7] * waypoints_reached,
    )


def weight_tuple(w: RewardWeights) -> tuple[float, ...]:
    """The weights in :data:`TERMS`' order, as floats (what :func:`terms_of` takes)."""
    return tuple(float(getattr(w, name)) for name in TERMS)


@jitable
def step_terms(w, dt, e_x, e_v, tilt, angular_speed, code, action_change, waypoints_reached, lost_error):
    """:func:`terms_of` of a step's :func:`step_outcome` (``code``): a lost step counts ``lost_error``
    as its position error and no angular speed, a non-finite velocity error as none. The single
    environment and the vector environments' kernel both take a step's reward from here."""
    lost = code != IN_CONTROL
    return terms_of(
        w,
        dt,
        lost_error if lost else e_x,
        e_v if math.isfinite(e_v) else 0.0,
        tilt,
        0.0 if lost else angular_speed,
        action_change,
        lost,
        waypoints_reached,
    )
