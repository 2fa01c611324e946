"""PX4-like land detector, pure: ground contact is low thrust and no motion for 1 s."""

from __future__ import annotations

from trisitl.foundation.rotations import Vec3

from autopilot.modes import LandedState

CONTACT_TIME = 1.0  # s of low thrust and no motion before the vehicle counts as landed
LOW_THRUST = 0.6  # of the weight
STILL_SPEED_SQ = 0.0625  # (m/s)^2: below 0.25 m/s
LIFTOFF_HEIGHT = 0.3  # m above the lift-off point: in the air
CLIMB_MARGIN = 0.05  # m: a target this far above the vehicle asks it to take off


class LandDetector:
    """``state`` is a MAV_LANDED_STATE; ``took_off`` whether this flight left the ground."""

    def __init__(self, weight: float):
        self.weight = weight
        self.state = LandedState.ON_GROUND
        self.took_off = False
        self.landed_since: float | None = None
        self._liftoff_z = 0.0
        self._contact_since: float | None = None

    def disarmed(self) -> None:
        self.state = LandedState.ON_GROUND

    def armed(self, t: float) -> None:
        self.took_off = False
        self.landed_since = t

    def update(self, t: float, position: Vec3, velocity: Vec3, climb_requested: bool, thrust: float | None,
               landing: bool) -> bool:
        """Advance on one control step; True when the vehicle has just touched down after a flight.

        ``climb_requested``: the reference asks to go up (a takeoff, goto or setpoint above);
        ``thrust``: the last commanded thrust (None: no control yet, taken as the weight);
        ``landing``: the navigator is descending to land, or the reference asks to go down:
        only then can low thrust and no motion mean ground contact (a vehicle in the air whose
        thrust dips is not dropped)."""
        if self.state is LandedState.ON_GROUND:
            if climb_requested:
                self.state = LandedState.TAKEOFF
                self._liftoff_z = position[2]
                self._contact_since = None
            return False
        if self.state is LandedState.TAKEOFF and position[2] < self._liftoff_z - LIFTOFF_HEIGHT:
            self.state = LandedState.IN_AIR
            self.took_off = True
        if thrust is None:
            thrust = self.weight
        vx, vy, vz = velocity
        if landing and thrust < LOW_THRUST * self.weight and vx * vx + vy * vy + vz * vz < STILL_SPEED_SQ:
            if self._contact_since is None:
                self._contact_since = t
            elif t - self._contact_since >= CONTACT_TIME:
                self.state = LandedState.ON_GROUND
                self._contact_since = None
                self.landed_since = t
                return self.took_off
        else:
            self._contact_since = None
        if self.state in (LandedState.IN_AIR, LandedState.LANDING):
            self.state = LandedState.LANDING if landing else LandedState.IN_AIR
        return False
