"""Thrust-vector envelope: PX4's mc_pos_control limits around eq (15).

The position controller's thrust vector ``A`` (eq 15, NED; ``A_z > 0`` is
upward thrust, since ``A = m g e3 + ...``) is limited before eq (16) and the
desired attitude (27)-(29) are made from it, as PX4's PositionControl does
with ``MPC_TILTMAX_AIR``, ``MPC_THR_MIN`` and ``MPC_THR_MAX``:

1. the vertical component is clamped to ``[thrust_min, thrust_max]``: never
   negative (the vehicle never asks to be pushed down);
2. the horizontal component ``h = |(A_x, A_y)|`` is scaled down (direction
   kept) to ``min(A_z tan(tilt), sqrt(thrust_max^2 - A_z^2))``: the tilt of
   ``A`` from the vertical is at most ``tilt`` and ``|A| <= thrust_max``,
   the vertical component having priority;
3. (in the controller) the desired-rate feedforward ``Omega_d`` is bounded
   in norm by ``rate_max``;
4. a non-finite ``A`` is replaced by the previous limited one (or level
   hover at ``weight``) and reported as limited.

Inside the envelope ``A`` is returned unchanged (the same tuple), so the
paper's equations stay exact there. See docs/safety.md ("Envelope").

:func:`limit_thrust_vector` and :func:`limit_tilt` are compiled into the controller's kernels
(trisitl_foundation/compiled.py); :meth:`Envelope.limit` is the Python entry point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

from trisitl_foundation.airframe import Airframe
from trisitl_foundation.compiled import hypot, jitable, pmax, pmin, py_pow
from trisitl_foundation.rotations import Mat3, Vec3

from autopilot.control.allocation import AllocationModel, hover_trim


@dataclass(frozen=True)
class Envelope:
    """Limits of the thrust vector ``A`` (eq 15). Angles in rad, thrusts in N.

    ``tilt_max`` (MPC_TILTMAX_AIR) holds in flight, ``tilt_max_land``
    (MPC_TILTMAX_LND) when :meth:`limit` is called with ``landing=True``
    (near the ground: takeoff, landing, landed).
    """

    thrust_min: float  # N, lower bound of A_z (MPC_THR_MIN x maximum collective thrust)
    thrust_max: float  # N, bound of |A| (MPC_THR_MAX x maximum collective thrust)
    tilt_max: float = math.radians(45.0)  # rad, MPC_TILTMAX_AIR
    tilt_max_land: float = math.radians(12.0)  # rad, MPC_TILTMAX_LND
    # rad/s, TRI_OMEGA_D_MAX: bound of the desired-rate feedforward Omega_d (DesiredRates: its roll-pitch norm and
    # its yaw), so that a corner of A at the envelope's edge does not kick the attitude past tilt_max (PX4's 220 deg/s)
    rate_max: float = math.radians(220.0)

    def __post_init__(self):
        for name in ("tilt_max", "tilt_max_land"):
            v = getattr(self, name)
            if not (0.0 < v < 0.5 * math.pi):
                raise ValueError(f"Envelope.{name} must be in (0, pi/2) rad, got {v!r}")
        if not (self.rate_max > 0.0):
            raise ValueError(f"Envelope.rate_max must be positive, got {self.rate_max!r}")
        if not (0.0 <= self.thrust_min < self.thrust_max < math.inf):
            raise ValueError(
                f"Envelope needs 0 <= thrust_min < thrust_max, got {self.thrust_min!r}, {self.thrust_max!r}"
            )
        # worked out once, not at every control step (limit runs at 250 Hz)
        object.__setattr__(self, "_tan", (math.tan(self.tilt_max), math.tan(self.tilt_max_land)))

    def limit(self, A: Vec3, landing: bool = False, fallback: Vec3 | None = None) -> tuple[Vec3, bool]:
        """``(A limited, whether any limit acted)``.

        ``fallback`` replaces a non-finite ``A`` (the caller passes its previous
        limited ``A``; None gives ``(0, 0, thrust_min)`` clamped as any other)."""
        fb = fallback if fallback is not None else (0.0, 0.0, self.thrust_min)
        tan = self._tan[1] if landing else self._tan[0]  # type: ignore[attr-defined]  # set in __post_init__, not a field
        out, limited = limit_thrust_vector(
            (float(A[0]), float(A[1]), float(A[2])),
            self.thrust_min,
            self.thrust_max,
            tan,
            (float(fb[0]), float(fb[1]), float(fb[2])),
        )
        return (out, True) if limited else (A, False)


@jitable
def limit_thrust_vector(A, tmin, tmax, tan, fallback):
    """:meth:`Envelope.limit` on the bounds ``tmin``, ``tmax`` (N) and ``tan`` of the tilt limit:
    ``(A limited, whether any limit acted)``; a non-finite ``A`` is replaced by ``fallback`` (or, if
    that is not finite either, by ``(0, 0, tmin)``), limited, and reported as limited."""
    ax, ay, az = A
    forced = False
    if not math.isfinite(ax + ay + az):  # a NaN or inf anywhere makes the sum non-finite
        ax, ay, az = fallback
        if not math.isfinite(ax + ay + az):
            ax, ay, az = 0.0, 0.0, tmin
        forced = True
    h2 = ax * ax + ay * ay
    if tmin <= az <= tmax and h2 <= py_pow(az * tan, 2.0) and h2 <= tmax * tmax - az * az:
        return (ax, ay, az), forced  # inside the envelope: the usual case, nothing to change
    limited = forced
    if az < tmin:
        az, limited = tmin, True
    elif az > tmax:
        az, limited = tmax, True
    h_max = pmin(az * tan, math.sqrt(pmax(0.0, tmax * tmax - az * az)))
    h = math.sqrt(h2)
    if h > h_max:
        s = h_max / h
        ax, ay, limited = ax * s, ay * s, True
    return (ax, ay, az), limited


def limit_tilt(R_d: Mat3, tilt_max: float) -> tuple[Mat3, bool]:
    """An attitude setpoint ``R_d`` with its body z axis at most ``tilt_max`` (rad) from the
    vertical: ``(R_d, False)`` when it already is, else the rotation about the horizontal axis
    normal to its tilt that brings it back to ``tilt_max`` (heading and tilt direction kept),
    and True. Upside down exactly (no tilt direction), it rolls back about its own x axis.

    The offboard attitude and rate setpoints pass through this (docs/safety.md): the thrust
    vector's limit (:meth:`Envelope.limit`) for a setpoint that gives the attitude itself."""
    R = cast(Mat3, tuple(tuple(float(c) for c in row) for row in R_d))
    out, limited = tilt_limited(R, float(tilt_max))
    return (out, True) if limited else (R_d, False)


@jitable
def tilt_limited(R_d, tilt_max):
    """:func:`limit_tilt` on a float matrix."""
    bx, by, bz = R_d[0][2], R_d[1][2], R_d[2][2]  # body z in NED; upright is (0, 0, 1) (thrust up)
    c_max = math.cos(tilt_max)
    if bz >= c_max:
        return R_d, False
    h = hypot(bx, by)
    delta = math.atan2(h, bz) - tilt_max  # > 0: how far beyond the limit
    if h < 1e-9:  # exactly upside down: no tilt direction; roll back about the x axis (heading kept)
        bx, by = R_d[1][0], -R_d[0][0]
        h = hypot(bx, by)
        if h == 0.0:
            h = 1.0
    ux, uy = bx / h, by / h  # horizontal direction of the tilt
    # rotate by -delta about k = (-uy, ux, 0), the horizontal axis normal to the tilt (k x b3 points
    # away from the vertical): Rodrigues for a unit axis with k_z = 0
    c, s = math.cos(delta), -math.sin(delta)
    kx, ky = -uy, ux
    v = 1.0 - c
    Q = ((c + kx * kx * v, kx * ky * v, ky * s), (kx * ky * v, c + ky * ky * v, -kx * s), (-ky * s, kx * s, c))
    # Q R_d, each entry summed from 0.0 as Python's sum() does
    return (
        (
            0.0 + Q[0][0] * R_d[0][0] + Q[0][1] * R_d[1][0] + Q[0][2] * R_d[2][0],
            0.0 + Q[0][0] * R_d[0][1] + Q[0][1] * R_d[1][1] + Q[0][2] * R_d[2][1],
            0.0 + Q[0][0] * R_d[0][2] + Q[0][1] * R_d[1][2] + Q[0][2] * R_d[2][2],
        ),
        (
            0.0 + Q[1][0] * R_d[0][0] + Q[1][1] * R_d[1][0] + Q[1][2] * R_d[2][0],
            0.0 + Q[1][0] * R_d[0][1] + Q[1][1] * R_d[1][1] + Q[1][2] * R_d[2][1],
            0.0 + Q[1][0] * R_d[0][2] + Q[1][1] * R_d[1][2] + Q[1][2] * R_d[2][2],
        ),
        (
            0.0 + Q[2][0] * R_d[0][0] + Q[2][1] * R_d[1][0] + Q[2][2] * R_d[2][0],
            0.0 + Q[2][0] * R_d[0][1] + Q[2][1] * R_d[1][1] + Q[2][2] * R_d[2][1],
            0.0 + Q[2][0] * R_d[0][2] + Q[2][1] * R_d[1][2] + Q[2][2] * R_d[2][2],
        ),
    ), True


def max_collective_thrust(airframe: Airframe, exact: bool = True) -> float:
    """Largest thrust with zero torque that the rotor speed limits allow (N).

    With zero torque the resolver's solution scales with the thrust (the hover
    trim shape), so the maximum is reached when the most loaded rotor reaches
    ``c_T w_max^2``. For Table 1 rotor 1 carries about half the thrust:
    24.09 N, not ``3 c_T w_max^2 = 36.1 N``."""
    trim = hover_trim(AllocationModel.from_airframe(airframe, exact=exact), airframe.weight)
    return airframe.weight * airframe.thrust_max / max(trim[0], trim[1], trim[2])


def envelope_from_params(params, airframe: Airframe) -> Envelope:
    """The envelope of MPC_TILTMAX_AIR, MPC_TILTMAX_LND (deg), MPC_THR_MIN and
    MPC_THR_MAX (fractions of :func:`max_collective_thrust`), TRI_OMEGA_D_MAX (deg/s).

    ``params`` is anything indexable by name (a ``ParamStore`` or a dict).
    Wire-in: build it when the parameters change and pass it as
    ``GeometricController(airframe, ..., envelope=envelope_from_params(store, airframe))``;
    call ``controller.update(state, ref, dt, landing=True)`` near the ground
    (takeoff, landing) to apply MPC_TILTMAX_LND. Raises ValueError when
    MPC_THR_MIN >= MPC_THR_MAX."""
    t_max = max_collective_thrust(airframe)
    return Envelope(
        thrust_min=float(params["MPC_THR_MIN"]) * t_max,
        thrust_max=float(params["MPC_THR_MAX"]) * t_max,
        tilt_max=math.radians(float(params["MPC_TILTMAX_AIR"])),
        tilt_max_land=math.radians(float(params["MPC_TILTMAX_LND"])),
        rate_max=math.radians(float(params["TRI_OMEGA_D_MAX"])),
    )
