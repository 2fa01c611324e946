"""Attitude controller eq (10)-(12) on the rigid body, integrated here with a
separate RK4 on numpy so the check does not lean on the plant's integrator."""

import math

import numpy as np
import pytest

from autopilot.control.attitude_control import attitude_control, attitude_error, attitude_error_function
from autopilot.control.controller import Gains, GeometricController, ReferenceSample, VehicleState
from autopilot.control.position_control import desired_attitude
from trisitl_foundation.rotations import quat_to_rot, rot_to_quat

J = ((0.0095, 0.0, 0.0), (0.0, 0.0095, 0.0), (0.0, 0.0, 0.0186))
K_R, K_W = 12.8, 7.2


def _random_rotation(rng, max_angle):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(0.05, max_angle)
    q = np.r_[math.cos(angle / 2), math.sin(angle / 2) * axis]
    return q, angle


def _rk4_attitude(q0, R_d, T=10.0, h=0.002):
    """Rigid-body attitude under eq (10), fixed R_d, plain RK4 in floats (written out per component)."""
    J0, J1, J2 = J[0][0], J[1][1], J[2][2]  # diagonal inertia
    zero = (0.0, 0.0, 0.0)

    def f(qw, qx, qy, qz, wx, wy, wz):
        n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        R = quat_to_rot((qw / n, qx / n, qy / n, qz / n))
        tau, _, _ = attitude_control(J, K_R, K_W, R, (wx, wy, wz), R_d, zero, zero)
        hx, hy, hz = J0 * wx, J1 * wy, J2 * wz
        return (
            0.5 * (-qx * wx - qy * wy - qz * wz),
            0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy - qx * wz + qz * wx),
            0.5 * (qw * wz + qx * wy - qy * wx),
            (tau[0] - (wy * hz - wz * hy)) / J0,
            (tau[1] - (wz * hx - wx * hz)) / J1,
            (tau[2] - (wx * hy - wy * hx)) / J2,
        )

    def axpy(a, k, x):  # x + a k
        return (
            x[0] + a * k[0],
            x[1] + a * k[1],
            x[2] + a * k[2],
            x[3] + a * k[3],
            x[4] + a * k[4],
            x[5] + a * k[5],
            x[6] + a * k[6],
        )

    x = tuple(float(c) for c in q0) + (0.0, 0.0, 0.0)
    psi, V = [], []
    h2, h6 = h / 2, h / 6
    for _ in range(int(T / h)):
        p = attitude_error_function(quat_to_rot(x[:4]), R_d)
        psi.append(p)
        V.append(0.5 * (x[4] ** 2 + x[5] ** 2 + x[6] ** 2) + K_R * p)  # Lyapunov function per unit inertia
        k1 = f(*x)
        k2 = f(*axpy(h2, k1, x))
        k3 = f(*axpy(h2, k2, x))
        k4 = f(*axpy(h, k3, x))
        x = tuple(xi + h6 * (a + 2 * b + 2 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4))
        qw, qx, qy, qz = x[:4]
        n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        x = (qw / n, qx / n, qy / n, qz / n) + x[4:]
    return np.array(psi), np.array(V)


def test_psi_driven_down_from_40_random_errors_below_180_deg():
    rng = np.random.default_rng(7)
    R_d = quat_to_rot((1.0, 0.0, 0.0, 0.0))
    angles = []
    for _ in range(40):
        q0, angle = _random_rotation(rng, math.radians(179.0))
        angles.append(angle)
        psi, V = _rk4_attitude(q0, R_d, T=6.0, h=0.004)
        assert psi[0] < 2.0
        assert psi[-1] < 1e-6 * max(1.0, psi[0]), f"initial error {math.degrees(angle):.1f} deg"
        # V = |Omega|^2 / 2 + k_R Psi never increases (V_dot = -k_Omega |e_Omega|^2)
        assert np.all(np.diff(V) <= 1e-9)
    assert max(angles) > math.radians(170.0)


def test_quaternion_sign_does_not_change_the_command(airframe):
    rng = np.random.default_rng(3)
    for _ in range(50):
        q, _ = _random_rotation(rng, math.pi)
        qd, _ = _random_rotation(rng, math.pi)
        w = tuple(rng.normal(size=3))
        outs = []
        for sign in (1.0, -1.0):
            R = quat_to_rot(tuple(sign * q))
            R_d = quat_to_rot(tuple(sign * qd))
            outs.append(attitude_control(J, K_R, K_W, R, w, R_d, (0.1, 0.2, 0.3), (0.0, 0.1, 0.0))[0])
        assert np.allclose(outs[0], outs[1], atol=1e-12)
        # and through the whole control step
        cmds = []
        for sign in (1.0, -1.0):
            c = GeometricController(airframe, Gains())
            st = VehicleState((0.1, -0.2, -1.0), (0.0, 0.1, 0.0), quat_to_rot(tuple(sign * q)), w)
            out = c.update(st, ReferenceSample((0.0, 0.0, -1.0), yaw=0.3), 1 / 60)
            cmds.append(out.allocation.rotor_speeds + (out.allocation.servo_angle,))
        assert np.allclose(cmds[0], cmds[1], atol=1e-9)


def test_attitude_error_is_zero_at_target_and_antisymmetric():
    R = quat_to_rot((0.9, 0.1, -0.3, 0.2))
    assert np.allclose(attitude_error(R, R), 0.0, atol=1e-15)
    R_d = quat_to_rot((0.8, -0.2, 0.1, 0.5))
    assert np.allclose(attitude_error(R, R_d), -np.array(attitude_error(R_d, R)), atol=1e-15)


def test_zero_gains_give_no_nan():
    R = quat_to_rot((0.9, 0.1, -0.3, 0.2))
    tau, e_R, e_W = attitude_control(J, 0.0, 0.0, R, (0.0, 0.0, 0.0), R, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert all(math.isfinite(v) for v in tau + e_R + e_W)


def _orthonormal(R):
    M = np.array(R)
    return np.allclose(M.T @ M, np.eye(3), atol=1e-12) and np.linalg.det(M) == pytest.approx(1.0)


def test_desired_attitude_eq_27_29_and_guards():
    eye = quat_to_rot((1.0, 0.0, 0.0, 0.0))
    A = (1.0, -2.0, 11.0)
    R_d = desired_attitude(A, 0.4, eye)
    assert _orthonormal(R_d)
    b3 = np.array(R_d)[:, 2]
    assert np.allclose(b3, np.array(A) / np.linalg.norm(A))  # TV is the third column
    b1 = np.array(R_d)[:, 0]
    # b1d is DDV: the heading PDV projected on the plane normal to b3d, normalised (eq 27)
    pdv = np.array([math.cos(0.4), math.sin(0.4), 0.0])
    ddv = pdv - (pdv @ b3) * b3
    assert np.allclose(b1, ddv / np.linalg.norm(ddv), atol=1e-12)
    assert np.allclose(np.array(R_d)[:, 1], np.cross(b3, b1), atol=1e-12)  # eq (28)
    # zero thrust vector: keep the previous b3 (level at start); no NaN
    R0 = desired_attitude((0.0, 0.0, 0.0), 0.0, eye)
    assert _orthonormal(R0) and np.allclose(np.array(R0)[:, 2], [0, 0, 1])
    R1 = desired_attitude((0.0, 0.0, 0.0), 0.0, eye, previous=R_d)
    assert np.allclose(np.array(R1)[:, 2], b3)
    # thrust parallel to the heading: falls back, stays orthonormal
    R2 = desired_attitude((1.0, 0.0, 0.0), 0.0, eye)
    assert _orthonormal(R2) and np.allclose(np.array(R2)[:, 2], [1, 0, 0])
    R3 = desired_attitude((float("nan"), 0.0, 1.0), float("nan"), eye, previous=R_d)
    assert _orthonormal(R3)


def test_rotation_helpers_round_trip():
    rng = np.random.default_rng(5)
    for _ in range(100):
        q, _ = _random_rotation(rng, math.pi)
        q = q if q[0] >= 0 else -q
        assert np.allclose(rot_to_quat(quat_to_rot(tuple(q))), q, atol=1e-12)
