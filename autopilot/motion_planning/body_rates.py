"""Body-rate setpoints integrated into an attitude reference (pure, jitable).

A body-rate setpoint (SET_ATTITUDE_TARGET with its attitude ignored; the ``rates`` action layer of
:mod:`trisitl.rl.action_layers`) is flown as an attitude: ``R_d <- R_d exp(Omega_d dt)`` from the
attitude the vehicle had when the rates began, kept within ``LEASH`` of the vehicle's attitude (a
rate the vehicle cannot follow does not wind up an attitude error) and within MPC_TILTMAX_AIR: its
tilt grows at most ``TILT_APPROACH`` times the tilt left to the limit per second, so it stops at
the limit without the vehicle overshooting it, and while that acts the roll and pitch rates are not
fed forward. :class:`autopilot.navigator.offboard_attitude.OffboardAttitude` and the vector
environments' kernel call the same function.
"""

from __future__ import annotations

import math

from trisitl_foundation.compiled import jitable, pmax, pmin
from trisitl_foundation.rotations import log_so3, mat_t_mul

from autopilot.control.envelope import tilt_limited

LEASH = math.radians(30.0)  # rad: how far an integrated body-rate attitude may run ahead of the vehicle
# 1/s: the tilt of an integrated body-rate attitude grows at most this x what is left to MPC_TILTMAX_AIR
TILT_APPROACH = 2.0


@jitable
def tilt_of(R):
    """Angle of the body z axis from the vertical (rad)."""
    return math.acos(pmax(-1.0, pmin(1.0, R[2][2])))


@jitable
def mat_mul(A, B):
    """``A B`` of two 3x3 matrices."""
    return (
        (
            A[0][0] * B[0][0] + A[0][1] * B[1][0] + A[0][2] * B[2][0],
            A[0][0] * B[0][1] + A[0][1] * B[1][1] + A[0][2] * B[2][1],
            A[0][0] * B[0][2] + A[0][1] * B[1][2] + A[0][2] * B[2][2],
        ),
        (
            A[1][0] * B[0][0] + A[1][1] * B[1][0] + A[1][2] * B[2][0],
            A[1][0] * B[0][1] + A[1][1] * B[1][1] + A[1][2] * B[2][1],
            A[1][0] * B[0][2] + A[1][1] * B[1][2] + A[1][2] * B[2][2],
        ),
        (
            A[2][0] * B[0][0] + A[2][1] * B[1][0] + A[2][2] * B[2][0],
            A[2][0] * B[0][1] + A[2][1] * B[1][1] + A[2][2] * B[2][1],
            A[2][0] * B[0][2] + A[2][1] * B[1][2] + A[2][2] * B[2][2],
        ),
    )


@jitable
def exp_so3(x, y, z):
    """``exp(sk(v))`` of ``v = (x, y, z)`` (Rodrigues)."""
    t = math.sqrt(x * x + y * y + z * z)
    if t < 1e-12:
        return ((1.0, -z, y), (z, 1.0, -x), (-y, x, 1.0))
    a, b = math.sin(t) / t, (1.0 - math.cos(t)) / (t * t)
    return (
        (1.0 - b * (y * y + z * z), -a * z + b * x * y, a * y + b * x * z),
        (a * z + b * x * y, 1.0 - b * (x * x + z * z), -a * x + b * y * z),
        (-a * y + b * x * z, a * x + b * y * z, 1.0 - b * (x * x + y * y)),
    )


@jitable
def integrate_body_rates(R_prev, R, omega_d, dt, tilt_max):
    """The attitude reference after ``dt`` s of the body rates ``omega_d`` (rad/s, FRD) from
    ``R_prev`` (the last one, or the vehicle's attitude when the rates begin), with the vehicle
    at ``R`` and the tilt limit ``tilt_max`` (rad): ``(R_d, omega_d)``, the rates fed forward
    (roll and pitch zeroed while the tilt limit holds the attitude)."""
    R_d = mat_mul(R_prev, exp_so3(omega_d[0] * dt, omega_d[1] * dt, omega_d[2] * dt))
    err = log_so3(mat_t_mul(R, R_d))  # R_d relative to the vehicle, in its body frame
    n = math.sqrt(err[0] * err[0] + err[1] * err[1] + err[2] * err[2])
    if n > LEASH:
        R_d = mat_mul(R, exp_so3(err[0] * LEASH / n, err[1] * LEASH / n, err[2] * LEASH / n))
    tilt_before = tilt_of(R_prev)
    R_d, tilted = tilt_limited(R_d, tilt_before + pmax(0.0, tilt_max - tilt_before) * TILT_APPROACH * dt)
    if tilted:  # held at the limit: no roll or pitch rate carries it further
        omega_d = (0.0, 0.0, omega_d[2])
    return R_d, omega_d
