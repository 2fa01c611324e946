"""Home, pure (PX4's HomePosition): where the vehicle returns to, in local NED, and its yaw there.

Set at the first estimate and again at each arming (PX4 moves home to where the vehicle arms);
gone when the simulator restarts. Each change puts HOME_CHANGED on the event queue (the shell
sends HOME_POSITION).
"""

from __future__ import annotations

from trisitl_foundation.rotations import Vec3, euler_from_rot

from autopilot.estimation.estimator import Estimate
from autopilot.system.events import HOME_CHANGED, INFO, EventQueue


class HomePosition:
    """``position`` (local NED, None until the first estimate) and ``yaw`` (rad) of home."""

    def __init__(self, events: EventQueue):
        self.events = events
        self.position: Vec3 | None = None
        self.yaw = 0.0

    def set(self, e: Estimate) -> None:
        """Home where the vehicle is now."""
        self.position = e.position
        self.yaw = euler_from_rot(e.R)[2]
        self.events.put(HOME_CHANGED)

    def observe(self, e: Estimate | None) -> bool:
        """Home at the first estimate, said; True when it was set just now."""
        if e is None or self.position is not None:
            return False
        self.set(e)
        self.events.say(INFO, "Home position set")
        return True

    def clear(self) -> None:
        self.position = None
