"""The tri-rotor as Gymnasium environments (docs/rl.md); importing this registers them.

Gymnasium 1.x finds environments only in modules that were imported (its plugin entry points are
gone since 1.0): ``import trisitl.rl`` then ``gymnasium.make("trisitl/Hover-v0")``, or in one
call ``gymnasium.make("trisitl.rl:trisitl/Hover-v0")``. ``gymnasium.make_vec(id, num_envs=N)`` makes
the native vector environment (:mod:`trisitl.rl.vector`): N vehicles stepped by compiled kernels.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

ENVIRONMENTS = {  # id: (the single environment, the native vector environment)
    "trisitl/Hover-v0": ("trisitl.rl.envs:HoverEnv", "trisitl.rl.vector:HoverVectorEnv"),
    "trisitl/Waypoint-v0": ("trisitl.rl.envs:WaypointEnv", "trisitl.rl.vector:WaypointVectorEnv"),
    "trisitl/TrackPaperTrajectory-v0": (
        "trisitl.rl.envs:TrackPaperTrajectoryEnv",
        "trisitl.rl.vector:TrackPaperTrajectoryVectorEnv",
    ),
}

for _id, (_entry_point, _vector_entry_point) in ENVIRONMENTS.items():
    if _id not in registry:
        register(id=_id, entry_point=_entry_point, vector_entry_point=_vector_entry_point)

from trisitl.rl.randomisation import write_replay  # noqa: E402  (after the registration, which needs none of it)

__all__ = ["ENVIRONMENTS", "write_replay"]
