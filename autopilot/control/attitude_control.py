"""Attitude tracking controller on SO(3), paper section 3.1 (eqs 10-12).

Gains are per unit inertia (``tau = ... + J(-k_R e_R - k_Omega e_Omega ...)``).
Everything works on rotation matrices, so ``q`` and ``-q`` give the same
command by construction.

The functions are compiled into the controller's kernels (trisitl_foundation/compiled.py) and
plain Python for Python callers.
"""

from __future__ import annotations

from trisitl_foundation.compiled import jitable
from trisitl_foundation.rotations import (
    Mat3,
    Vec3,
    mat_t_mul,
    mat_t_vec,
    mat_vec,
    trace,
    vee_skew_part,
)


@jitable
def attitude_error(R: Mat3, R_d: Mat3) -> Vec3:
    """eq (11): ``e_R = 1/2 sk^-1(R_d^T R - R^T R_d)``."""
    # R_d^T R - (R_d^T R)^T has vee = 2 * vee_skew_part(R_d^T R)
    return vee_skew_part(mat_t_mul(R_d, R))


@jitable
def desired_rate_in_body(R: Mat3, R_d: Mat3, omega_d: Vec3) -> Vec3:
    """``R^T R_d Omega_d``: the desired angular velocity in the body frame (eqs 10 and 12 both use it)."""
    return mat_t_vec(R, mat_vec(R_d, omega_d))


@jitable
def angular_velocity_error(omega: Vec3, omega_d_body: Vec3) -> Vec3:
    """eq (12): ``e_Omega = Omega - R^T R_d Omega_d``, given ``R^T R_d Omega_d`` (desired_rate_in_body)."""
    return (omega[0] - omega_d_body[0], omega[1] - omega_d_body[1], omega[2] - omega_d_body[2])


@jitable
def attitude_error_function(R: Mat3, R_d: Mat3) -> float:
    """``Psi = 1/2 trace(I - R_d^T R)``, in [0, 2]; Psi < 2 is an error below 180 deg."""
    return 0.5 * (3.0 - trace(mat_t_mul(R_d, R)))


@jitable
def attitude_control(
    J: Mat3, k_R: float, k_Omega: float, R: Mat3, omega: Vec3, R_d: Mat3, omega_d: Vec3, omega_d_dot: Vec3
) -> tuple[Vec3, Vec3, Vec3]:
    """eq (10): body torque command. Returns ``(tau, e_R, e_Omega)``.

    ``tau = Omega x J Omega + J(-k_R e_R - k_Omega e_Omega
                                - sk(Omega) R^T R_d Omega_d + R^T R_d Omega_d_dot)``
    """
    # the helpers above written out with the same operations (a call each cost more than its arithmetic)
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    (d00, d01, d02), (d10, d11, d12), (d20, d21, d22) = R_d
    # e_R = vee_skew_part(R_d^T R): the off-diagonal entries of R_d^T R
    m01 = d00 * r01 + d10 * r11 + d20 * r21
    m02 = d00 * r02 + d10 * r12 + d20 * r22
    m10 = d01 * r00 + d11 * r10 + d21 * r20
    m12 = d01 * r02 + d11 * r12 + d21 * r22
    m20 = d02 * r00 + d12 * r10 + d22 * r20
    m21 = d02 * r01 + d12 * r11 + d22 * r21
    e0, e1, e2 = 0.5 * (m21 - m12), 0.5 * (m02 - m20), 0.5 * (m10 - m01)
    # R^T R_d Omega_d (desired_rate_in_body)
    w0, w1, w2 = omega_d
    u0 = d00 * w0 + d01 * w1 + d02 * w2
    u1 = d10 * w0 + d11 * w1 + d12 * w2
    u2 = d20 * w0 + d21 * w1 + d22 * w2
    b0 = r00 * u0 + r10 * u1 + r20 * u2
    b1 = r01 * u0 + r11 * u1 + r21 * u2
    b2 = r02 * u0 + r12 * u1 + r22 * u2
    bb0, bb1, bb2 = desired_rate_in_body(R, R_d, omega_d_dot)
    o0, o1, o2 = omega
    e_W = (o0 - b0, o1 - b1, o2 - b2)  # eq (12)
    ew0, ew1, ew2 = e_W
    # Omega x (R^T R_d Omega_d)
    c0, c1, c2 = o1 * b2 - o2 * b1, o2 * b0 - o0 * b2, o0 * b1 - o1 * b0
    a0 = -k_R * e0 - k_Omega * ew0 - c0 + bb0
    a1 = -k_R * e1 - k_Omega * ew1 - c1 + bb1
    a2 = -k_R * e2 - k_Omega * ew2 - c2 + bb2
    (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = J
    h0 = j00 * o0 + j01 * o1 + j02 * o2  # J Omega
    h1 = j10 * o0 + j11 * o1 + j12 * o2
    h2 = j20 * o0 + j21 * o1 + j22 * o2
    # Omega x J Omega + J a
    tau = (
        o1 * h2 - o2 * h1 + (j00 * a0 + j01 * a1 + j02 * a2),
        o2 * h0 - o0 * h2 + (j10 * a0 + j11 * a1 + j12 * a2),
        o0 * h1 - o1 * h0 + (j20 * a0 + j21 * a1 + j22 * a2),
    )
    return tau, (e0, e1, e2), e_W
