"""The geofence in force, pure: the fence of the stored fence items and the GF_* parameters, built
again when one of them changed (``autopilot/missions/geofence.py``).

As PX4's ``Geofence::_updateFence``, a zone home is not inside (an exclusion zone: home inside) is
left out, and in the air with a GF_ACTION a zone the vehicle is not inside; each is said. The
geofence monitor (``monitors.py``), the pre-arm check, goto's path check, Return's path round the
fence and the mission's feasibility all read this one fence.
"""

from __future__ import annotations

from autopilot.commander.home import HomePosition
from autopilot.commander.land_detector import LandDetector
from autopilot.commander.vehicle_status import VehicleStatus
from autopilot.missions.geofence import Fence, fence_from_items
from autopilot.missions.mission import MissionStore
from autopilot.system.events import CRITICAL, EventQueue
from autopilot.system.modes import LandedState
from autopilot.system.params import ParamStore


class FenceInForce:
    """:meth:`current` is the fence in force; ``fence`` the one built last."""

    def __init__(
        self,
        params: ParamStore,
        items: MissionStore,
        status: VehicleStatus,
        home: HomePosition,
        land_detector: LandDetector,
        events: EventQueue,
    ):
        self.params = params
        self.items = items  # the fence items (MISSION_TYPE_FENCE)
        self.status = status
        self.home = home
        self.land_detector = land_detector
        self.events = events
        self.fence = Fence()  # the last one built
        self._key: tuple | None = None

    def current(self) -> Fence:
        """The fence in force now (the one built last while nothing it is made of changed)."""
        p, origin, home = self.params, self.status.origin, self.home.position
        key = (self.items.items, origin, home, p["GF_MAX_HOR_DIST"], p["GF_MAX_VER_DIST"])
        if self._key is None or key[0] is not self._key[0] or key[1:] != self._key[1:]:
            self._key = key
            items = self.items.items if origin is not None else []
            fence = fence_from_items(items, origin, home, key[3], key[4])
            e = self.status.estimate
            flying = p.get_int("GF_ACTION") and self.land_detector.state is not LandedState.ON_GROUND
            kept = []
            for z in fence.zones:
                if home is not None and not z.admits(home):
                    self.events.say(CRITICAL, f"Geofence invalid, doesn't contain Home position: {z.name} ignored")
                elif flying and e is not None and not z.admits(e.position):
                    self.events.say(
                        CRITICAL, f"Geofence invalid, doesn't contain current vehicle position: {z.name} ignored"
                    )
                else:
                    kept.append(z)
            self.fence = Fence(tuple(kept), home, key[3], key[4]) if len(kept) < len(fence.zones) else fence
        return self.fence
