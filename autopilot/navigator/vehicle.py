"""What the navigator's modes read of the vehicle, and nothing else (read-only): the time, armed and
landed state, home, the geodetic origin, the estimate, the rally points and the fence in force.

The commander hands the navigator its ``VehicleView`` (``autopilot/commander/vehicle_status.py``),
which answers this; the navigator never holds the commander.
"""

from __future__ import annotations

from typing import Protocol

from trisitl_foundation.rotations import Vec3

from autopilot.estimation.estimator import Estimate
from autopilot.missions.geofence import Fence
from autopilot.missions.mission import MissionStore
from autopilot.system.modes import LandedState


class Vehicle(Protocol):
    @property
    def time(self) -> float:
        """Plant time (s) of the last sample."""
        ...

    @property
    def armed(self) -> bool: ...

    @property
    def landed(self) -> LandedState: ...

    @property
    def home(self) -> Vec3 | None:
        """Home in local NED; None until the first estimate."""
        ...

    @property
    def origin(self) -> tuple[float, float, float] | None:
        """Latitude, longitude and altitude of local NED (0, 0, 0); None before the first fix."""
        ...

    @property
    def estimate(self) -> Estimate | None: ...

    @property
    def rally(self) -> MissionStore:
        """The rally points (Return's safe points)."""
        ...

    def current_fence(self) -> Fence:
        """The geofence in force."""
        ...
