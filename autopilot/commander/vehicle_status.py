"""The vehicle's status, pure: what the commander knows and decided now (PX4's vehicle_status), and
the read-only :class:`VehicleView` of it that the navigator and the commander's pieces read.

The :class:`~autopilot.commander.commander.Commander` alone writes a :class:`VehicleStatus`; its
pieces (``navigator_commands.py``, ``plans.py``) and the navigator's modes read the vehicle through a
``VehicleView``, which has no setters and no way back to the commander.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable, Generic, TypeVar, overload

from trisitl_foundation.rotations import Vec3

from autopilot.estimation.estimator import Estimate
from autopilot.system.modes import LandedState, Mode

if TYPE_CHECKING:
    from autopilot.commander.home import HomePosition
    from autopilot.commander.land_detector import LandDetector
    from autopilot.missions.geofence import Fence
    from autopilot.missions.mission import MissionStore

T = TypeVar("T")


class VehicleStatus:
    """The commander's state in one record, written by the commander only."""

    __slots__ = (
        "time",
        "estimate",
        "origin",
        "armed",
        "armed_time",
        "mode",
        "failsafe",
        "terminated",
        "sensor_link_problem",
    )

    def __init__(self) -> None:
        self.time = 0.0  # s, plant time of the last sample
        self.estimate: Estimate | None = None
        self.origin: tuple[float, float, float] | None = None  # lat, lon, alt of local NED (0, 0, 0)
        self.armed = False
        self.armed_time = 0.0  # s, plant time of the last arming
        self.mode = Mode.HOLD
        self.failsafe: str | None = None  # the failsafe in effect, by name
        # the flight was terminated (DO_FLIGHTTERMINATION or a failsafe's): irreversible until the autopilot
        # restarts (MAVLink's "until it has been power-cycled"); arming, forced or not, is refused
        self.terminated = False
        self.sensor_link_problem: str | None = None  # why no sensor data arrives (the plant link's word)


class StatusField(Generic[T]):
    """An attribute of the commander that is its :class:`VehicleStatus`'s field of the same name."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, obj: None, owner: type | None = None) -> StatusField[T]: ...

    @overload
    def __get__(self, obj: object, owner: type | None = None) -> T: ...

    def __get__(self, obj, owner=None):
        return self if obj is None else getattr(obj.status, self.name)

    def __set__(self, obj, value: T) -> None:
        setattr(obj.status, self.name, value)


class VehicleView:
    """The vehicle, read-only: the time, armed and landed state, the mode, home, the geodetic origin,
    the estimate, the rally points and the fence in force (the navigator's ``Vehicle``)."""

    __slots__ = ("_status", "_home", "_land_detector", "_rally", "_fence")

    def __init__(
        self,
        status: VehicleStatus,
        home: "HomePosition",
        land_detector: "LandDetector",
        rally: "MissionStore",
        fence: Callable[[], "Fence"],
    ):
        self._status = status
        self._home = home
        self._land_detector = land_detector
        self._rally = rally
        self._fence = fence

    @property
    def time(self) -> float:
        return self._status.time

    @property
    def armed(self) -> bool:
        return self._status.armed

    @property
    def mode(self) -> Mode:
        return self._status.mode

    @property
    def landed(self) -> LandedState:
        return self._land_detector.state

    @property
    def rally(self) -> "MissionStore":
        return self._rally

    def current_fence(self) -> "Fence":
        """The geofence in force (the zones PX4 leaves out left out)."""
        return self._fence()

    @property
    def home(self) -> Vec3 | None:
        return self._home.position

    @property
    def origin(self) -> tuple[float, float, float] | None:
        return self._status.origin

    @property
    def estimate(self) -> Estimate | None:
        return self._status.estimate

    def estimate_valid(self) -> bool:
        """An estimate with a horizontal position."""
        e = self._status.estimate
        return e is not None and e.horizontal_valid
