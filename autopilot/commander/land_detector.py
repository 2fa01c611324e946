"""PX4-like land detector, pure: ground contact is low thrust and no motion for 1 s."""

from __future__ import annotations

from autopilot.system.modes import LandedState

CONTACT_TIME = 1.0  # s of low thrust and no motion before the vehicle counts as landed
LOW_THRUST = 0.6  # of the weight
STILL_SPEED_SQ = 0.0625  # (m/s)^2: below 0.25 m/s
LIFTOFF_HEIGHT = 0.3  # m above the lift-off point: in the air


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

    def update(self, t: float, e, ref, nav, thrust: float | None) -> bool:
        """Advance on one control step; True when the vehicle has just touched down after a flight.

        ``e``: the estimate (position, velocity); ``ref``: the reference flown; ``nav`` answers
        ``climb_requested(e, ref)`` (a takeoff, goto or setpoint above), ``landing`` and
        ``descent_requested(e, ref)``: only while landing, or asked to descend, can low thrust and
        no motion mean ground contact (a vehicle in the air whose thrust dips is not dropped).
        Each is asked only when the state needs it (this runs on every control step).
        ``thrust``: the last commanded thrust (None: no control yet, taken as the weight)."""
        position = e.position
        if self.state is LandedState.ON_GROUND:
            if nav.climb_requested(e, ref):
                self.state = LandedState.TAKEOFF
                self._liftoff_z = position[2]
                self._contact_since = None
            return False
        if self.state is LandedState.TAKEOFF and position[2] < self._liftoff_z - LIFTOFF_HEIGHT:
            self.state = LandedState.IN_AIR
            self.took_off = True
        if thrust is None:
            thrust = self.weight
        vx, vy, vz = e.velocity
        landing = None
        if thrust < LOW_THRUST * self.weight and vx * vx + vy * vy + vz * vz < STILL_SPEED_SQ:
            landing = nav.landing or nav.descent_requested(e, ref)
        if landing:
            if self._contact_since is None:
                self._contact_since = t
            elif t - self._contact_since >= CONTACT_TIME:
                self.state = LandedState.ON_GROUND
                self._contact_since = None
                self.landed_since = t
                return self.took_off
        else:
            self._contact_since = None
        if self.state is LandedState.IN_AIR or self.state is LandedState.LANDING:
            if landing is None:
                landing = nav.landing
            self.state = LandedState.LANDING if landing else LandedState.IN_AIR
        return False
