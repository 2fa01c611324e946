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


def reward_terms(
    w: RewardWeights,
    dt: float,
    position_error: float,
    velocity_error: float,
    tilt: float,
    angular_speed: float,
    action_change: float,
    lost: bool,
    waypoints_reached: int,
) -> dict[str, float]:
    """Each term's share of one step's reward (their sum is the reward)."""
    return {
        "alive": w.alive * dt,
        "position": -w.position * position_error * dt,
        "velocity": -w.velocity * velocity_error * dt,
        "tilt": -w.tilt * tilt * dt,
        "angular_velocity": -w.angular_velocity * angular_speed * dt,
        "action_rate": -w.action_rate * action_change,
        "lost": -w.lost if lost else 0.0,
        "waypoint": w.waypoint * waypoints_reached,
    }
