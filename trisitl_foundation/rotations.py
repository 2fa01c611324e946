"""Scalar 3-vector, 3x3-matrix and quaternion helpers shared by the plant and
the autopilot.

Plain tuples of floats instead of tiny numpy arrays: the control and physics
loops call these thousands of times a second, and a numpy call on a 3-vector
costs about a microsecond of overhead alone.

Conventions (PX4's; docs/flight-model.md):
- Vectors are 3-tuples; matrices are row-major 3-tuples of 3-tuples.
- ``R`` maps body (FRD) vectors to the inertial (NED) frame.
- Quaternions are Hamilton ``(w, x, y, z)`` with the same meaning as ``R``
  (MAVLink's ATTITUDE_QUATERNION / HIL_STATE_QUATERNION order).

The helpers marked ``@jitable`` (trisitl_foundation/compiled.py) are also compiled into the
kernels that call them; Python callers get the plain functions.
"""

from __future__ import annotations

import math

from trisitl_foundation.compiled import jitable, pmax, pmin, py_pow

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]
Quat = tuple[float, float, float, float]

IDENTITY: Mat3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
E3: Vec3 = (0.0, 0.0, 1.0)


@jitable
def add(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@jitable
def sub(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@jitable
def scale(s: float, a: Vec3) -> Vec3:
    return (s * a[0], s * a[1], s * a[2])


@jitable
def dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@jitable
def cross(a: Vec3, b: Vec3) -> Vec3:
    """``a x b`` = ``sk(a) b`` (paper eq 4)."""
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


@jitable
def norm(a: Vec3) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def is_finite(a) -> bool:
    """True when every element of a (nested) tuple of numbers is finite."""
    for x in a:
        if isinstance(x, tuple):
            if not is_finite(x):
                return False
        elif not math.isfinite(x):
            return False
    return True


@jitable
def mat_vec(M: Mat3, v: Vec3) -> Vec3:
    r0, r1, r2 = M
    return (
        r0[0] * v[0] + r0[1] * v[1] + r0[2] * v[2],
        r1[0] * v[0] + r1[1] * v[1] + r1[2] * v[2],
        r2[0] * v[0] + r2[1] * v[1] + r2[2] * v[2],
    )


@jitable
def mat_t_vec(M: Mat3, v: Vec3) -> Vec3:
    """``M^T v``."""
    r0, r1, r2 = M
    return (
        r0[0] * v[0] + r1[0] * v[1] + r2[0] * v[2],
        r0[1] * v[0] + r1[1] * v[1] + r2[1] * v[2],
        r0[2] * v[0] + r1[2] * v[1] + r2[2] * v[2],
    )


@jitable
def mat_t_mul(A: Mat3, B: Mat3) -> Mat3:
    """``A^T B``."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = A
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = B
    return (
        (a00 * b00 + a10 * b10 + a20 * b20, a00 * b01 + a10 * b11 + a20 * b21, a00 * b02 + a10 * b12 + a20 * b22),
        (a01 * b00 + a11 * b10 + a21 * b20, a01 * b01 + a11 * b11 + a21 * b21, a01 * b02 + a11 * b12 + a21 * b22),
        (a02 * b00 + a12 * b10 + a22 * b20, a02 * b01 + a12 * b11 + a22 * b21, a02 * b02 + a12 * b12 + a22 * b22),
    )


@jitable
def columns(b1: Vec3, b2: Vec3, b3: Vec3) -> Mat3:
    """The matrix whose columns are ``b1, b2, b3``."""
    return ((b1[0], b2[0], b3[0]), (b1[1], b2[1], b3[1]), (b1[2], b2[2], b3[2]))


@jitable
def column(M: Mat3, i: int) -> Vec3:
    return (M[0][i], M[1][i], M[2][i])


@jitable
def vee_skew_part(M: Mat3) -> Vec3:
    """``sk^-1((M - M^T) / 2)``: the vector of M's skew-symmetric part."""
    return (
        0.5 * (M[2][1] - M[1][2]),
        0.5 * (M[0][2] - M[2][0]),
        0.5 * (M[1][0] - M[0][1]),
    )


@jitable
def trace(M: Mat3) -> float:
    return M[0][0] + M[1][1] + M[2][2]


@jitable
def rotation_angle(M: Mat3) -> float:
    """Geodesic angle of a rotation matrix, in [0, pi]."""
    c = 0.5 * (trace(M) - 1.0)
    s = norm(vee_skew_part(M))
    return math.atan2(s, c)


@jitable
def log_so3(M: Mat3) -> Vec3:
    """Rotation vector ``theta * axis`` of a rotation matrix (inverse of exp)."""
    v = vee_skew_part(M)
    s = norm(v)
    c = 0.5 * (trace(M) - 1.0)
    theta = math.atan2(s, c)
    if s < 1e-9:
        if c > 0.0:  # near identity: theta / sin(theta) -> 1
            return v
        # near pi: axis from the symmetric part (rare; used only by filters)
        d = (M[0][0], M[1][1], M[2][2])
        i = 0  # the largest diagonal entry (the first of equals)
        for j in (1, 2):
            if d[j] > d[i]:
                i = j
        axis = [0.0, 0.0, 0.0]
        axis[i] = math.sqrt(pmax(0.0, (d[i] + 1.0) / 2.0))
        for j in range(3):
            if j != i:
                axis[j] = 0.5 * (M[i][j] + M[j][i]) / (2.0 * axis[i])
        return scale(theta, (axis[0], axis[1], axis[2]))
    return scale(theta / s, v)


@jitable
def quat_to_rot(q: Quat) -> Mat3:
    w, x, y, z = q
    n = w * w + x * x + y * y + z * z
    s = 2.0 / n if n > 0.0 else 0.0
    xx, yy, zz = x * x * s, y * y * s, z * z * s
    xy, xz, yz = x * y * s, x * z * s, y * z * s
    wx, wy, wz = w * x * s, w * y * s, w * z * s
    return (
        (1.0 - yy - zz, xy - wz, xz + wy),
        (xy + wz, 1.0 - xx - zz, yz - wx),
        (xz - wy, yz + wx, 1.0 - xx - yy),
    )


def rot_to_quat(R: Mat3) -> Quat:
    """Shepperd's method; returns the quaternion with ``w >= 0``."""
    t = trace(R)
    if t > 0.0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = (0.25 * s, (R[2][1] - R[1][2]) / s, (R[0][2] - R[2][0]) / s, (R[1][0] - R[0][1]) / s)
    elif R[0][0] > R[1][1] and R[0][0] > R[2][2]:
        s = 2.0 * math.sqrt(1.0 + R[0][0] - R[1][1] - R[2][2])
        q = ((R[2][1] - R[1][2]) / s, 0.25 * s, (R[0][1] + R[1][0]) / s, (R[0][2] + R[2][0]) / s)
    elif R[1][1] > R[2][2]:
        s = 2.0 * math.sqrt(1.0 + R[1][1] - R[0][0] - R[2][2])
        q = ((R[0][2] - R[2][0]) / s, (R[0][1] + R[1][0]) / s, 0.25 * s, (R[1][2] + R[2][1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + R[2][2] - R[0][0] - R[1][1])
        q = ((R[1][0] - R[0][1]) / s, (R[0][2] + R[2][0]) / s, (R[1][2] + R[2][1]) / s, 0.25 * s)
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


@jitable
def euler_from_rot(R: Mat3) -> Vec3:
    """(roll, pitch, yaw) of the aerospace ZYX sequence, rad."""
    roll = math.atan2(R[2][1], R[2][2])
    pitch = math.asin(pmax(-1.0, pmin(1.0, -R[2][0])))
    yaw = math.atan2(R[1][0], R[0][0])
    return (roll, pitch, yaw)


@jitable
def rot_from_euler(roll: float, pitch: float, yaw: float) -> Mat3:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        (cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy),
        (cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy),
        (-sp, sr * cp, cr * cp),
    )


@jitable
def attitude_record(R: Mat3, R_d: Mat3, e_R: Vec3) -> tuple[Vec3, float, float]:
    """What a flight log keeps of a control step's attitude: the Euler angles of ``R``, the norm of
    the attitude error ``e_R`` (eq 11) and the angle from ``R_d`` to ``R`` (rad)."""
    return euler_from_rot(R), norm(e_R), rotation_angle(mat_t_mul(R_d, R))


@jitable
def orthonormality_error(R: Mat3) -> float:
    """Frobenius norm of ``R^T R - I`` (the squares summed in row order, as CPython's ``sum`` would)."""
    P = mat_t_mul(R, R)
    s = 0.0
    for i in range(3):
        for j in range(3):
            s += py_pow(P[i][j] - IDENTITY[i][j], 2.0)
    return math.sqrt(s)
