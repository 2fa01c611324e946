"""Offboard attitude and body-rate setpoints (SET_ATTITUDE_TARGET), as PX4 reads them.

:func:`attitude_setpoint` checks one setpoint (already split by type_mask) and
makes an :class:`AttitudeSetpoint`; :class:`OffboardAttitude` turns the latest
into the :class:`AttitudeReference` the geometric controller flies directly
(``R_d``, ``Omega_d`` and the thrust, no position controller):

- an attitude (quaternion): ``R_d`` is it, ``Omega_d`` the yaw-rate
  feedforward when one is given (PX4's ``yaw_sp_move_rate``: about the world
  vertical, in the desired body frame);
- body rates (attitude ignored): ``Omega_d`` is them, and ``R_d`` their
  integral from the attitude the vehicle had when they began
  (:func:`autopilot.motion_planning.body_rates.integrate_body_rates`: within
  LEASH of the vehicle's attitude and approaching MPC_TILTMAX_AIR smoothly);
- the thrust, normalised 0..1 of the maximum collective thrust as PX4's
  multicopter thrust; ignored (type_mask bit 6): the last one given, the
  hover thrust before any (PX4 would fly zero thrust).

The controller clamps the tilt of every ``R_d`` to MPC_TILTMAX_AIR and the
thrust to MPC_THR_MIN..MPC_THR_MAX (docs/safety.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from trisitl_foundation.rotations import Mat3, Vec3, euler_from_rot, quat_to_rot

from autopilot.system.command_result import CommandResult, denied
from autopilot.control.controller import AttitudeReference
from autopilot.estimation.estimator import Estimate
from autopilot.motion_planning.body_rates import integrate_body_rates

MAX_BODY_RATE = math.radians(360.0)  # rad/s, per axis: faster setpoints are refused
# of the hover thrust: below it the setpoint lets the vehicle down (a landing, for the land detector)
LANDING_THRUST = 0.5
CLIMB_TARGET = 1.0  # m: the target above the vehicle of an attitude setpoint that climbs (a lift-off request)
ZERO = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class AttitudeSetpoint:
    """One SET_ATTITUDE_TARGET: ``attitude`` (body to NED) or, without it, ``body_rates`` (rad/s,
    FRD); ``yaw_rate`` the feedforward with an attitude; ``thrust`` 0..1; None = not given."""

    attitude: Mat3 | None = None
    body_rates: Vec3 | None = None
    yaw_rate: float | None = None
    thrust: float | None = None


def attitude_setpoint(
    q, body_rates: Vec3 | None, yaw_rate: float | None, thrust: float | None
) -> AttitudeSetpoint | CommandResult:
    """The setpoint, or why it is refused. ``q`` (w, x, y, z) or None; ``body_rates`` (roll,
    pitch, yaw rate) or None; with an attitude, the rates are not flown (PX4: the attitude wins)
    and only ``yaw_rate`` is kept, as the feedforward."""
    if q is None and body_rates is None:
        return denied("Attitude setpoint ignored: no attitude nor body rates")
    values = [c for v in (q, body_rates) if v is not None for c in v]
    values += [v for v in (yaw_rate, thrust) if v is not None]
    if not all(math.isfinite(c) for c in values):
        return denied("Attitude setpoint ignored: not finite")
    if thrust is not None and not 0.0 <= thrust <= 1.0:
        return denied("Attitude setpoint ignored: thrust not in 0..1")
    rates = [c for c in body_rates or ()] + ([yaw_rate] if yaw_rate is not None else [])
    if any(abs(c) > MAX_BODY_RATE for c in rates):
        return denied("Attitude setpoint ignored: rate out of range")
    if q is not None:
        n = math.sqrt(sum(c * c for c in q))
        if not 0.5 < n < 1.5:
            return denied("Attitude setpoint ignored: quaternion not unit")
        return AttitudeSetpoint(quat_to_rot(tuple(c / n for c in q)), None, yaw_rate, thrust)
    return AttitudeSetpoint(None, tuple(body_rates), None, thrust)  # type: ignore[arg-type]  # q None: body_rates given (checked above), 3 rates


class OffboardAttitude:
    """The reference of an attitude or body-rate setpoint stream (one per offboard mode)."""

    def __init__(self, nav):
        self.nav = nav
        self.R_d: Mat3 | None = None  # the integrated attitude of body rates
        self.thrust = nav.hover_thrust
        self.reference: AttitudeReference | None = None

    def reset(self, e: Estimate) -> None:
        """Taking over: from the vehicle's attitude, at the hover thrust."""
        self.R_d = e.R
        self.thrust = self.nav.hover_thrust

    @property
    def climbing(self) -> bool:
        return self.thrust > self.nav.hover_thrust

    @property
    def landing(self) -> bool:
        """The thrust lets the vehicle down: ground contact may then be detected (and auto-disarm)."""
        return self.thrust < LANDING_THRUST * self.nav.hover_thrust

    def target(self, e: Estimate) -> Vec3:
        """Where the setpoint takes the vehicle, as far as the land detector asks: above it when
        its thrust is above the hover thrust (a lift-off), at it otherwise."""
        p = e.position
        return (p[0], p[1], p[2] - CLIMB_TARGET) if self.climbing else p

    def step(self, e: Estimate, dt: float, sp: AttitudeSetpoint) -> AttitudeReference:
        if sp.thrust is not None:
            self.thrust = sp.thrust
        if sp.attitude is not None:
            R_d = self.R_d = sp.attitude
            w = sp.yaw_rate or 0.0  # about the world's vertical, in the desired body frame
            omega_d = (w * R_d[2][0], w * R_d[2][1], w * R_d[2][2]) if w else ZERO
        else:
            omega_d = sp.body_rates  # type: ignore[assignment]  # an AttitudeSetpoint has one or the other
            R_prev = self.R_d if self.R_d is not None else e.R
            tilt_max = math.radians(self.nav.params["MPC_TILTMAX_AIR"])
            R_d, omega_d = integrate_body_rates(R_prev, e.R, omega_d, dt, tilt_max)
            self.R_d = R_d
        self.reference = attitude_reference(self.nav, e, R_d, omega_d, self.thrust)
        return self.reference


def attitude_reference(nav, e: Estimate, R_d: Mat3, omega_d: Vec3, thrust: float) -> AttitudeReference:
    """The reference of an attitude flown as it is, with the vehicle's position and velocity and the
    acceleration it commands (thrust in units of the hover thrust, which makes g: telemetry, and
    where the next mode's reference starts)."""
    g = nav.g
    k = g * thrust / nav.hover_thrust
    acc = (-k * R_d[0][2], -k * R_d[1][2], g - k * R_d[2][2])
    return AttitudeReference(e.position, e.velocity, acc, euler_from_rot(R_d)[2], R_d, omega_d, thrust)
