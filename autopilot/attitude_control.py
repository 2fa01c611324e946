"""Attitude tracking controller on SO(3), paper section 3.1 (eqs 10-12).

Gains are per unit inertia (``tau = ... + J(-k_R e_R - k_Omega e_Omega ...)``).
Everything works on rotation matrices, so ``q`` and ``-q`` give the same
command by construction.
"""

from __future__ import annotations

from trisitl.foundation.rotations import (
    Mat3,
    Vec3,
    cross,
    mat_t_mul,
    mat_t_vec,
    mat_vec,
    trace,
    vee_skew_part,
)


def attitude_error(R: Mat3, R_d: Mat3) -> Vec3:
    """eq (11): ``e_R = 1/2 sk^-1(R_d^T R - R^T R_d)``."""
    # R_d^T R - (R_d^T R)^T has vee = 2 * vee_skew_part(R_d^T R)
    return vee_skew_part(mat_t_mul(R_d, R))


def desired_rate_in_body(R: Mat3, R_d: Mat3, omega_d: Vec3) -> Vec3:
    """``R^T R_d Omega_d``: the desired angular velocity in the body frame (eqs 10 and 12 both use it)."""
    return mat_t_vec(R, mat_vec(R_d, omega_d))


def angular_velocity_error(omega: Vec3, omega_d_body: Vec3) -> Vec3:
    """eq (12): ``e_Omega = Omega - R^T R_d Omega_d``, given ``R^T R_d Omega_d`` (desired_rate_in_body)."""
    return (omega[0] - omega_d_body[0], omega[1] - omega_d_body[1], omega[2] - omega_d_body[2])


def attitude_error_function(R: Mat3, R_d: Mat3) -> float:
    """``Psi = 1/2 trace(I - R_d^T R)``, in [0, 2]; Psi < 2 is an error below 180 deg."""
    return 0.5 * (3.0 - trace(mat_t_mul(R_d, R)))


def attitude_control(J: Mat3, k_R: float, k_Omega: float, R: Mat3, omega: Vec3,
                     R_d: Mat3, omega_d: Vec3, omega_d_dot: Vec3) -> tuple[Vec3, Vec3, Vec3]:
    """eq (10): body torque command. Returns ``(tau, e_R, e_Omega)``.

    ``tau = Omega x J Omega + J(-k_R e_R - k_Omega e_Omega
                                - sk(Omega) R^T R_d Omega_d + R^T R_d Omega_d_dot)``
    """
    e_R = attitude_error(R, R_d)
    RtRd_wd = desired_rate_in_body(R, R_d, omega_d)
    e_W = angular_velocity_error(omega, RtRd_wd)
    RtRd_wdd = desired_rate_in_body(R, R_d, omega_d_dot)
    c = cross(omega, RtRd_wd)
    a = (
        -k_R * e_R[0] - k_Omega * e_W[0] - c[0] + RtRd_wdd[0],
        -k_R * e_R[1] - k_Omega * e_W[1] - c[1] + RtRd_wdd[1],
        -k_R * e_R[2] - k_Omega * e_W[2] - c[2] + RtRd_wdd[2],
    )
    gyro = cross(omega, mat_vec(J, omega))
    Ja = mat_vec(J, a)
    tau = (gyro[0] + Ja[0], gyro[1] + Ja[1], gyro[2] + Ja[2])
    return tau, e_R, e_W
