"""What the agent observes (docs/rl.md, "Observations"): one implementation, for the environment and
for a policy flown outside it.

:class:`~trisitl.rl.envs.TriRotorEnv` builds every observation with :func:`observation_vector`; a
policy flown on a real autopilot (``examples/rl/fly_policy_mavsdk.py``, over MAVSDK) builds the same
vector from telemetry with :func:`observation_from_telemetry`: the local NED position and velocity,
the attitude quaternion (body FRD to NED, ``w, x, y, z``, as MAVLink's ATTITUDE_QUATERNION) and the
body angular velocity.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from trisitl_foundation.compiled import jitable
from trisitl_foundation.rotations import Mat3, Quat, quat_to_rot

# the observation, in order: (name, size, bound, units); each entry is clipped to +-bound
OBSERVATION = (
    ("position error (NED, from the reference)", 3, 20.0, "m"),
    ("velocity error (NED)", 3, 20.0, "m/s"),
    ("attitude R, body FRD to NED, row by row", 9, 1.0, "1"),
    ("angular velocity (body FRD)", 3, 20.0, "rad/s"),
    ("reference velocity (NED)", 3, 20.0, "m/s"),
)
OBSERVATION_SIZE = sum(n for _, n, _, _ in OBSERVATION)  # and then the previous action


def observation_bounds(action_size: int) -> np.ndarray:
    """Each entry's bound (float32): the table's, then 1 for each entry of the previous action."""
    return np.concatenate([np.full(n, b) for _, n, b, _ in OBSERVATION] + [np.ones(action_size)]).astype(np.float32)


@jitable
def observation_row(o, position, velocity, R, angular_velocity, reference_position, reference_velocity, last_action):
    """The observation's entries, before their clipping, into the float64 row ``o`` (the vector
    environments' kernel writes a batch's rows with it)."""
    for j in range(3):
        o[j] = position[j] - reference_position[j]
        o[3 + j] = velocity[j] - reference_velocity[j]
        for i in range(3):
            o[6 + 3 * j + i] = R[j][i]
        o[15 + j] = angular_velocity[j]
        o[18 + j] = reference_velocity[j]
    for j in range(len(last_action)):
        o[OBSERVATION_SIZE + j] = last_action[j]


def observation_vector(
    position: Sequence[float],
    velocity: Sequence[float],
    R: Mat3 | Sequence[Sequence[float]],
    angular_velocity: Sequence[float],
    reference_position: Sequence[float],
    reference_velocity: Sequence[float],
    last_action: Sequence[float] | np.ndarray,
    bounds: np.ndarray | None = None,
) -> np.ndarray:
    """The observation (float32, each entry clipped to ``bounds``, by default
    :func:`observation_bounds` of the action's size): the position and velocity errors from the
    reference (NED), ``R`` (body FRD to NED) row by row, the body angular velocity, the reference's
    velocity and the previous action. A non-finite entry (a state gone non-finite) is 0."""
    x = np.zeros(OBSERVATION_SIZE + len(last_action))
    observation_row(x, position, velocity, R, angular_velocity, reference_position, reference_velocity, last_action)
    return clipped(x, bounds if bounds is not None else observation_bounds(len(x) - OBSERVATION_SIZE))


def clipped(x: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Observations (float64, a vector or rows) as the agent gets them: a non-finite entry 0, each
    entry within ``+-high``, float32."""
    if not np.all(np.isfinite(x)):
        x = np.nan_to_num(x, nan=0.0)
    return np.clip(x, -high, high).astype(np.float32)


def observation_from_telemetry(
    position_ned: Sequence[float],
    velocity_ned: Sequence[float],
    quaternion: Quat | Sequence[float],
    angular_velocity_body: Sequence[float],
    reference_position: Sequence[float],
    reference_velocity: Sequence[float],
    last_action: Sequence[float] | np.ndarray,
) -> np.ndarray:
    """:func:`observation_vector` from an autopilot's telemetry: the local NED position (m) and
    velocity (m/s), the attitude quaternion ``(w, x, y, z)`` of body FRD to NED and the body angular
    velocity (rad/s, FRD); the reference (NED) in the same local frame."""
    w, x, y, z = (float(c) for c in quaternion)
    return observation_vector(
        position_ned,
        velocity_ned,
        quat_to_rot((w, x, y, z)),
        angular_velocity_body,
        reference_position,
        reference_velocity,
        last_action,
    )
