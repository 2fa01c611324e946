"""6-DoF rigid-body physics of the single tri-rotor (pure, deterministic, no I/O).

Frames: inertial NED, body FRD (``docs/flight-model.md``).
Equations of motion, paper eq (6):

    xi_dot = v
    m v_dot = m g e3 + R F_ab + F_dist + F_drag
    R_dot = R sk(Omega)              (integrated as the unit quaternion q)
    J Omega_dot = -Omega x J Omega + tau + tau_dist

with the exact force and torque of ``docs/flight-model.md`` (:func:`rotor_wrench`),
not the paper's eq (9). The integrator is classical RK4 at a fixed step
with the actuator outputs held over the step; the quaternion is renormalised
after every step, which keeps ``R`` orthonormal to machine precision.

Ground contact: the ground is the plane ``z = ground_z`` (NED, so ``z`` above
it is negative). A vehicle at the ground whose net vertical force does not
lift it rests: position clamped, velocities zero, settling level on its
legs (yaw kept) at a rate the gyro sees; the step that stops it
shows the deceleration to the accelerometer. It can never pass through the
plane.

The equations are compiled kernels (:mod:`trisitl_foundation.compiled`) on the plant's flat
vectors (:mod:`sitl_plant.layout`): :func:`plant_step` is one whole step (motors and servo, wrench,
RK4 or ground contact), the same function for one :class:`Plant` and for a batch
(:mod:`sitl_plant.batch`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

from trisitl_foundation.airframe import Airframe
from trisitl_foundation.compiled import as_floats, hypot, jitable, kernel, pmin, vector
from trisitl_foundation.rotations import Mat3, Quat, Vec3, quat_to_rot

from sitl_plant.actuators import ActuatorCommand, Actuators, actuator_step
from sitl_plant.battery import Battery, BatteryConfig
from sitl_plant.layout import (
    ACCEL,
    ACCEL_VALID,
    ALPHA,
    C_T,
    CG,
    DIST_FORCE,
    DIST_TORQUE,
    DRAG,
    DT,
    FORCE,
    GRAVITY,
    GROUND,
    GROUND_Z,
    J,
    J_INV,
    K,
    L1,
    L2,
    L3,
    MASS,
    OMEGA,
    ON_GROUND,
    PARAM_SIZE,
    POS,
    QUAT,
    ROTOR,
    SPEED_SCALE,
    STATE_SIZE,
    TIME,
    TORQUE,
    VEL,
    WIND,
)
from sitl_plant.wind import TurbulenceConfig, WindField, check_wind_acts

SETTLE_TAU = 0.05  # s: how fast a vehicle at rest settles level on its legs


@jitable
def wrench(k, l1, l2, l3, f1, f2, f3, alpha):
    """Body force ``F_ab`` (eq 8) and exact body torque (docs/flight-model.md) of the rotors: the
    kernel of :func:`rotor_wrench` on the airframe's arms ``l1..l3`` and ``k = c_Q/c_T``."""
    sa, ca = math.sin(alpha), math.cos(alpha)
    u, w = f1 * sa, f1 * ca
    force = (0.0, u, -(f2 + f3 + w))
    torque = (
        -l3 * (f2 - f3),
        l1 * w - l2 * (f2 + f3) + k * u,
        l1 * u - k * w + k * (f2 - f3),
    )
    return force, torque


def rotor_wrench(af: Airframe, f1: float, f2: float, f3: float, alpha: float) -> tuple[Vec3, Vec3]:
    """Body force ``F_ab`` (eq 8) and exact body torque (docs/flight-model.md) of the rotors.

    ``f_i`` are rotor thrusts in N, ``alpha`` the tail tilt about body x.
    ``tau = sum r_i x (f_i n_i) + Q_i`` with reaction torques of arm
    ``k = c_Q/c_T``:

        tau_x = -l3 (f2 - f3)
        tau_y = l1 f1 cos a - l2 (f2 + f3) + k f1 sin a
        tau_z = l1 f1 sin a - k f1 cos a + k (f2 - f3)
    """
    return wrench(af.c_Q / af.c_T, af.l1, af.l2, af.l3, float(f1), float(f2), float(f3), float(alpha))


@jitable
def deriv(P, held, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz):
    """Time derivatives of (v, q, Omega) at the given state; p_dot = v (eq 6).

    ``held``: the rotor force ``F_ab`` (body), the disturbance force (NED) and the torque (body),
    constant over the step."""
    m, g = P[MASS], P[GRAVITY]
    j00, j01, j02, j10, j11, j12, j20, j21, j22 = (
        P[J], P[J + 1], P[J + 2], P[J + 3], P[J + 4], P[J + 5], P[J + 6], P[J + 7], P[J + 8]
    )  # fmt: skip
    i00, i01, i02, i10, i11, i12, i20, i21, i22 = (
        P[J_INV], P[J_INV + 1], P[J_INV + 2], P[J_INV + 3], P[J_INV + 4], P[J_INV + 5], P[J_INV + 6],
        P[J_INV + 7], P[J_INV + 8],
    )  # fmt: skip
    Fb0, Fb1, Fb2, dF0, dF1, dF2, t0, t1, t2 = held  # rotor force, disturbance force, torque
    # R from q (unit up to integration error; RK4 stages are not renormalised)
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    Fx = r00 * Fb0 + r01 * Fb1 + r02 * Fb2 + dF0
    Fy = r10 * Fb0 + r11 * Fb1 + r12 * Fb2 + dF1
    Fz = r20 * Fb0 + r21 * Fb1 + r22 * Fb2 + dF2
    cd = P[DRAG]
    if cd:
        ux, uy, uz = vx - P[WIND], vy - P[WIND + 1], vz - P[WIND + 2]
        s = -cd * math.sqrt(ux * ux + uy * uy + uz * uz)
        Fx += s * ux
        Fy += s * uy
        Fz += s * uz
    # J Omega_dot = tau - Omega x J Omega   (eq 5)
    hx = j00 * wx + j01 * wy + j02 * wz
    hy = j10 * wx + j11 * wy + j12 * wz
    hz = j20 * wx + j21 * wy + j22 * wz
    mx = t0 - (wy * hz - wz * hy)
    my = t1 - (wz * hx - wx * hz)
    mz = t2 - (wx * hy - wy * hx)
    return (
        Fx / m,
        Fy / m,
        Fz / m + g,  # q_dot = 1/2 q (x) (0, Omega), then Omega_dot
        0.5 * (-qx * wx - qy * wy - qz * wz),
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy - qx * wz + qz * wx),
        0.5 * (qw * wz + qx * wy - qy * wx),
        i00 * mx + i01 * my + i02 * mz,
        i10 * mx + i11 * my + i12 * mz,
        i20 * mx + i21 * my + i22 * mz,
    )


@jitable
def rk4(S, P, held, h):
    """One classical RK4 step of ``h`` of (p, v, q, Omega) in ``S``, the wrench ``held``; the
    quaternion renormalised after the step."""
    px, py, pz = S[POS], S[POS + 1], S[POS + 2]
    vx, vy, vz = S[VEL], S[VEL + 1], S[VEL + 2]
    qw, qx, qy, qz = S[QUAT], S[QUAT + 1], S[QUAT + 2], S[QUAT + 3]
    wx, wy, wz = S[OMEGA], S[OMEGA + 1], S[OMEGA + 2]
    h2 = 0.5 * h
    # stage k: velocity derivative a_k, quaternion derivative q_k, angular acceleration w_k;
    # the stage's velocity (the position's derivative) is its first three arguments
    a1x, a1y, a1z, q1w, q1x, q1y, q1z, w1x, w1y, w1z = deriv(P, held, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz)
    v2x, v2y, v2z = vx + h2 * a1x, vy + h2 * a1y, vz + h2 * a1z
    a2x, a2y, a2z, q2w, q2x, q2y, q2z, w2x, w2y, w2z = deriv(
        P,
        held,
        v2x,
        v2y,
        v2z,
        qw + h2 * q1w,
        qx + h2 * q1x,
        qy + h2 * q1y,
        qz + h2 * q1z,
        wx + h2 * w1x,
        wy + h2 * w1y,
        wz + h2 * w1z,
    )
    v3x, v3y, v3z = vx + h2 * a2x, vy + h2 * a2y, vz + h2 * a2z
    a3x, a3y, a3z, q3w, q3x, q3y, q3z, w3x, w3y, w3z = deriv(
        P,
        held,
        v3x,
        v3y,
        v3z,
        qw + h2 * q2w,
        qx + h2 * q2x,
        qy + h2 * q2y,
        qz + h2 * q2z,
        wx + h2 * w2x,
        wy + h2 * w2y,
        wz + h2 * w2z,
    )
    v4x, v4y, v4z = vx + h * a3x, vy + h * a3y, vz + h * a3z
    a4x, a4y, a4z, q4w, q4x, q4y, q4z, w4x, w4y, w4z = deriv(
        P,
        held,
        v4x,
        v4y,
        v4z,
        qw + h * q3w,
        qx + h * q3x,
        qy + h * q3y,
        qz + h * q3z,
        wx + h * w3x,
        wy + h * w3y,
        wz + h * w3z,
    )
    h6 = h / 6.0
    S[POS] = px + h6 * (vx + 2.0 * (v2x + v3x) + v4x)
    S[POS + 1] = py + h6 * (vy + 2.0 * (v2y + v3y) + v4y)
    S[POS + 2] = pz + h6 * (vz + 2.0 * (v2z + v3z) + v4z)
    S[VEL] = vx + h6 * (a1x + 2.0 * (a2x + a3x) + a4x)
    S[VEL + 1] = vy + h6 * (a1y + 2.0 * (a2y + a3y) + a4y)
    S[VEL + 2] = vz + h6 * (a1z + 2.0 * (a2z + a3z) + a4z)
    qw = qw + h6 * (q1w + 2.0 * (q2w + q3w) + q4w)
    qx = qx + h6 * (q1x + 2.0 * (q2x + q3x) + q4x)
    qy = qy + h6 * (q1y + 2.0 * (q2y + q3y) + q4y)
    qz = qz + h6 * (q1z + 2.0 * (q2z + q3z) + q4z)
    n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    S[QUAT], S[QUAT + 1], S[QUAT + 2], S[QUAT + 3] = qw * n, qx * n, qy * n, qz * n
    S[OMEGA] = wx + h6 * (w1x + 2.0 * (w2x + w3x) + w4x)
    S[OMEGA + 1] = wy + h6 * (w1y + 2.0 * (w2y + w3y) + w4y)
    S[OMEGA + 2] = wz + h6 * (w1z + 2.0 * (w2z + w3z) + w4z)
    # the acceleration at the end of the step (the accelerometer's) is evaluated when outputs() asks
    # for it (with this step's held wrench and wind): a flight on ground truth never does
    S[ACCEL_VALID] = 0.0


@jitable
def net_down_force(S, P):
    """NED-z component of the non-gravity forces plus weight (N); >= 0 pushes into the ground."""
    qw, qx, qy, qz = S[QUAT], S[QUAT + 1], S[QUAT + 2], S[QUAT + 3]
    # third row of R
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    return P[MASS] * P[GRAVITY] + r20 * S[FORCE] + r21 * S[FORCE + 1] + r22 * S[FORCE + 2] + P[DIST_FORCE + 2]


@jitable
def rest(S, P, settle):
    """Sit on the landing gear: at rest, settling level on the legs (yaw kept) with a time
    constant of SETTLE_TAU. The settling is a rotation like any other: the angular velocity
    (and so the gyro) shows it, so an estimator is not thrown off by a jump no gyro saw."""
    S[ON_GROUND] = 1.0
    S[VEL] = S[VEL + 1] = S[VEL + 2] = 0.0
    S[ACCEL] = S[ACCEL + 1] = S[ACCEL + 2] = 0.0
    S[ACCEL_VALID] = 1.0
    if not settle:
        S[OMEGA] = S[OMEGA + 1] = S[OMEGA + 2] = 0.0
        return
    qw, qx, qy, qz = S[QUAT], S[QUAT + 1], S[QUAT + 2], S[QUAT + 3]
    n = hypot(qw, qz)
    if n < 1e-9:  # upside down with no yaw information: level toward the heading of x
        yaw = math.atan2(2.0 * (qx * qy), 1.0 - 2.0 * (qy * qy))
        lw, lz = math.cos(yaw / 2), math.sin(yaw / 2)
    else:
        lw, lz = qw / n, qz / n
    # body-frame rotation from here to level: q_err = conj(q) (x) q_level, q_level = (lw, 0, 0, lz)
    ew = qw * lw + qz * lz
    ex = -qx * lw - qy * lz
    ey = qx * lz - qy * lw
    ez = qw * lz - qz * lw
    if ew < 0.0:
        ew, ex, ey, ez = -ew, -ex, -ey, -ez
    s = math.sqrt(ex * ex + ey * ey + ez * ez)
    dt = P[DT]
    if s < 1e-12:
        S[OMEGA] = S[OMEGA + 1] = S[OMEGA + 2] = 0.0
        return
    angle = 2.0 * math.atan2(s, ew)
    frac = pmin(1.0, dt / SETTLE_TAU)
    step = angle * frac
    ux, uy, uz = ex / s, ey / s, ez / s
    S[OMEGA], S[OMEGA + 1], S[OMEGA + 2] = ux * step / dt, uy * step / dt, uz * step / dt
    h = 0.5 * step
    c, sn = math.cos(h), math.sin(h)
    rw, rx, ry, rz = c, ux * sn, uy * sn, uz * sn
    nw = qw * rw - qx * rx - qy * ry - qz * rz
    nx = qw * rx + qx * rw + qy * rz - qz * ry
    ny = qw * ry - qx * rz + qy * rw + qz * rx
    nz = qw * rz + qx * ry - qy * rx + qz * rw
    m = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    S[QUAT], S[QUAT + 1], S[QUAT + 2], S[QUAT + 3] = nw * m, nx * m, ny * m, nz * m


@jitable
def held_wrench(S, P):
    """The wrench held over the step: rotor force (body), disturbance force (NED), torque (body)."""
    return (
        S[FORCE],
        S[FORCE + 1],
        S[FORCE + 2],
        P[DIST_FORCE],
        P[DIST_FORCE + 1],
        P[DIST_FORCE + 2],
        S[TORQUE],
        S[TORQUE + 1],
        S[TORQUE + 2],
    )


@kernel
def plant_step(S, P, c1, c2, c3, a):
    """One plant step of ``P[DT]`` toward the command (rotor speeds ``c1..c3`` rpm, tail angle
    ``a`` rad): the motors and the servo, the rotors' wrench (eqs 8, 9 corrected), then RK4 of
    eq (6) in the air, or the ground contact. The battery's speed scale and a wind field's wind
    are the caller's to write into ``P`` before the step."""
    actuator_step(S, P, c1, c2, c3, a)
    cT = P[C_T]
    w1, w2, w3 = S[ROTOR], S[ROTOR + 1], S[ROTOR + 2]
    Fb, tau = wrench(P[K], P[L1], P[L2], P[L3], cT * w1 * w1, cT * w2 * w2, cT * w3 * w3, S[ALPHA])
    c0, cy, cz = P[CG], P[CG + 1], P[CG + 2]
    if c0 or cy or cz:  # the rotors' arms from the true centre of gravity: tau - c x F_ab
        tau = (
            tau[0] - (cy * Fb[2] - cz * Fb[1]),
            tau[1] - (cz * Fb[0] - c0 * Fb[2]),
            tau[2] - (c0 * Fb[1] - cy * Fb[0]),
        )
    S[FORCE], S[FORCE + 1], S[FORCE + 2] = Fb
    S[TORQUE] = tau[0] + P[DIST_TORQUE]
    S[TORQUE + 1] = tau[1] + P[DIST_TORQUE + 1]
    S[TORQUE + 2] = tau[2] + P[DIST_TORQUE + 2]
    dt = P[DT]
    if S[ON_GROUND] != 0.0 and net_down_force(S, P) >= 0.0:
        rest(S, P, True)
    else:
        S[ON_GROUND] = 0.0
        v0x, v0y, v0z = S[VEL], S[VEL + 1], S[VEL + 2]
        rk4(S, P, held_wrench(S, P), dt)
        gz = P[GROUND_Z]
        if P[GROUND] != 0.0 and S[POS + 2] >= gz:
            S[POS + 2] = gz
            if S[VEL + 2] > 0.0:
                S[VEL + 2] = 0.0
            S[ON_GROUND] = 1.0
            if net_down_force(S, P) >= 0.0:
                rest(S, P, True)
            # the touchdown stops the vehicle within this step: the accelerometer feels it
            S[ACCEL] = (S[VEL] - v0x) / dt
            S[ACCEL + 1] = (S[VEL + 1] - v0y) / dt
            S[ACCEL + 2] = (S[VEL + 2] - v0z) / dt
            S[ACCEL_VALID] = 1.0
    S[TIME] += dt


@kernel
def acceleration(S, P):
    """The acceleration (NED) at the present state: after an integrated step, eq (6)'s at the new
    state with the step's wrench and wind, evaluated once and kept in ``S``."""
    if S[ACCEL_VALID] == 0.0:
        e = deriv(
            P,
            held_wrench(S, P),
            S[VEL],
            S[VEL + 1],
            S[VEL + 2],
            S[QUAT],
            S[QUAT + 1],
            S[QUAT + 2],
            S[QUAT + 3],
            S[OMEGA],
            S[OMEGA + 1],
            S[OMEGA + 2],
        )
        S[ACCEL], S[ACCEL + 1], S[ACCEL + 2] = e[0], e[1], e[2]
        S[ACCEL_VALID] = 1.0
    return (S[ACCEL], S[ACCEL + 1], S[ACCEL + 2])


@dataclass
class PlantConfig:
    """Plant options. Disturbances are constant: force in NED (N), torque in
    body FRD (N m). Wind acts through the airframe's quadratic drag: the mean
    ``wind`` (NED, m/s), plus Dryden ``turbulence`` and discrete ``gusts``
    (:mod:`sitl_plant.wind`, docs/wind.md).

    ``cg_offset`` (body FRD, m) puts the true centre of gravity away from the
    point the airframe's arms are measured from: the state is the centre of
    gravity's, ``J`` is about it, and the rotors' force acts at arms ``r_i -
    cg_offset``, so their torque gains ``-cg_offset x F_ab``. Truth only: the
    airframe file (the autopilot's belief) knows nothing of it."""

    dt: float = 0.004
    ideal_actuators: bool = False
    ground: bool = True
    ground_z: float = 0.0
    disturbance_force: Vec3 = (0.0, 0.0, 0.0)
    disturbance_torque: Vec3 = (0.0, 0.0, 0.0)
    wind: Vec3 = (0.0, 0.0, 0.0)
    turbulence: TurbulenceConfig | None = None
    gusts: tuple = ()  # of sitl_plant.wind.Gust
    cg_offset: Vec3 = (0.0, 0.0, 0.0)
    battery: BatteryConfig | None = None  # None: no battery, the motors always reach rotor_speed_max

    def __setattr__(self, name, value):
        # a plant re-reads what it reads at every step (the step, the ground, the disturbances, the
        # centre of gravity) when its options change in flight: _version counts the changes
        object.__setattr__(self, name, value)
        object.__setattr__(self, "_version", self.__dict__.get("_version", 0) + 1)


@dataclass
class RigidBodyState:
    position: Vec3 = (0.0, 0.0, 0.0)  # m, NED
    velocity: Vec3 = (0.0, 0.0, 0.0)  # m/s, NED
    quaternion: Quat = (1.0, 0.0, 0.0, 0.0)  # body FRD -> NED
    angular_velocity: Vec3 = (0.0, 0.0, 0.0)  # rad/s, body


@dataclass
class PlantOutputs:
    """What sensors are built from: the state plus the acceleration."""

    time: float
    state: RigidBodyState
    R: Mat3
    acceleration: Vec3  # m/s^2, NED (kinematic)
    specific_force: Vec3  # m/s^2, body FRD: what an accelerometer measures
    on_ground: bool
    rotor_speeds: tuple[float, float, float]
    servo_angle: float


def step_options(P, cfg: PlantConfig) -> None:
    """Write the options a plant reads at every step into ``P``: the step, the ground, the
    disturbances, the centre-of-gravity offset."""
    P[DT] = cfg.dt
    P[GROUND] = 1.0 if cfg.ground else 0.0
    P[GROUND_Z] = cfg.ground_z
    for i in range(3):
        P[DIST_FORCE + i] = cfg.disturbance_force[i]
        P[DIST_TORQUE + i] = cfg.disturbance_torque[i]
        P[CG + i] = cfg.cg_offset[i]


def plant_parameters(P, airframe: Airframe, cfg: PlantConfig) -> None:
    """Write a plant's parameter vector ``P`` from its airframe and options."""
    af = airframe
    Jm = af.J
    Ji = _inverse3(Jm)
    P[MASS], P[GRAVITY] = af.mass, af.g
    for r in range(3):
        for c in range(3):
            P[J + 3 * r + c] = Jm[r][c]
            P[J_INV + 3 * r + c] = Ji[r][c]
    P[DRAG] = af.drag_coefficient or 0.0
    P[C_T], P[K] = af.c_T, af.c_Q / af.c_T
    P[L1], P[L2], P[L3] = af.l1, af.l2, af.l3
    step_options(P, cfg)
    for i in range(3):
        P[WIND + i] = cfg.wind[i]


class Plant:
    """The tri-rotor plant. ``step(cmd)`` advances one fixed step ``config.dt``.

    Its state and parameters are the vectors ``S`` and ``P`` of :mod:`sitl_plant.layout`, stepped
    by the kernel :func:`plant_step`; the attributes below read and write their slots."""

    def __init__(self, airframe: Airframe, config: PlantConfig | None = None, state: RigidBodyState | None = None):
        self.af = airframe
        self.cfg = config or PlantConfig()
        if self.cfg.dt <= 0.0 or not math.isfinite(self.cfg.dt):
            raise ValueError(f"plant step must be positive, got {self.cfg.dt}")
        cfg = self.cfg
        check_wind_acts(airframe.drag_coefficient, airframe.source, cfg.wind, cfg.turbulence, cfg.gusts)
        turbulent = cfg.turbulence is not None and cfg.turbulence.w20 > 0.0
        self.S = vector(STATE_SIZE)
        self.P = vector(PARAM_SIZE)
        plant_parameters(self.P, airframe, cfg)
        self._options = cfg.__dict__.get("_version", 0)
        # a WindField moves the wind of the current step (P[WIND]) each step
        self._wind_field = (
            WindField(cfg.wind, cfg.turbulence, tuple(cfg.gusts), cfg.dt) if turbulent or cfg.gusts else None
        )
        self.actuators = Actuators(airframe.actuators, self.cfg.dt, self.cfg.ideal_actuators, (self.S, self.P))
        self.battery = Battery(cfg.battery, airframe.c_Q, cfg.dt) if cfg.battery is not None else None
        self._J = airframe.J
        self._Jinv = _inverse3(airframe.J)
        self.reset(state or RigidBodyState())

    def bind(self, S, P) -> None:
        """Move the plant's state and parameters into the vectors ``S``, ``P`` (a row of a batch,
        :mod:`sitl_plant.batch`): their values copied in, the plant a view of them from now on."""
        for i in range(STATE_SIZE):
            S[i] = self.S[i]
        for i in range(PARAM_SIZE):
            P[i] = self.P[i]
        self.S, self.P = S, P
        self.actuators._S, self.actuators._P = S, P

    # ------------------------------------------------------------------ state
    def reset(self, state: RigidBodyState, time: float = 0.0) -> None:
        S = self.S
        S[TIME] = time
        S[POS], S[POS + 1], S[POS + 2] = (float(x) for x in state.position)
        S[VEL], S[VEL + 1], S[VEL + 2] = (float(x) for x in state.velocity)
        q = state.quaternion
        n = math.sqrt(sum(c * c for c in q))
        S[QUAT], S[QUAT + 1], S[QUAT + 2], S[QUAT + 3] = (c / n for c in q)
        S[OMEGA], S[OMEGA + 1], S[OMEGA + 2] = (float(x) for x in state.angular_velocity)
        S[ACCEL] = S[ACCEL + 1] = S[ACCEL + 2] = 0.0
        S[ACCEL_VALID] = 1.0
        S[ON_GROUND] = 0.0
        if self.cfg.ground and S[POS + 2] >= self.cfg.ground_z:
            S[POS + 2] = self.cfg.ground_z
            rest(S, self.P, False)  # it settles from the first step on

    def kinematics(self) -> tuple[Vec3, Vec3, Quat, Vec3]:
        """(position, velocity, quaternion, angular velocity) as plain floats, read in one go."""
        s = as_floats(self.S)
        return (s[0], s[1], s[2]), (s[3], s[4], s[5]), (s[6], s[7], s[8], s[9]), (s[10], s[11], s[12])

    @property
    def state(self) -> RigidBodyState:
        return RigidBodyState(*self.kinematics())

    @property
    def wind(self) -> Vec3:
        """The wind of the current step (NED, m/s): the mean, plus turbulence and gusts when configured."""
        P = self.P
        return (float(P[WIND]), float(P[WIND + 1]), float(P[WIND + 2]))

    @property
    def R(self) -> Mat3:
        S = self.S
        return quat_to_rot((float(S[QUAT]), float(S[QUAT + 1]), float(S[QUAT + 2]), float(S[QUAT + 3])))

    def outputs(self) -> PlantOutputs:
        p, v, q, w = self.kinematics()
        R = quat_to_rot(q)
        accel = cast(Vec3, tuple(as_floats(acceleration(self.S, self.P))))
        ax, ay, az = accel
        g = self.af.g
        # specific force = R^T (a - g e3)
        fx, fy, fz = ax, ay, az - g
        sf = (
            R[0][0] * fx + R[1][0] * fy + R[2][0] * fz,
            R[0][1] * fx + R[1][1] * fy + R[2][1] * fz,
            R[0][2] * fx + R[1][2] * fy + R[2][2] * fz,
        )
        return PlantOutputs(
            self.time,
            RigidBodyState(p, v, q, w),
            R,
            accel,
            sf,
            self.on_ground,
            self.actuators.rotor_speeds,
            self.actuators.alpha,
        )

    # ---------------------------------------------------------------- physics
    def step(self, cmd: ActuatorCommand) -> None:
        if self.cfg.__dict__.get("_version", 0) != self._options:
            self.reread_options()
        if self._wind_field is not None:
            self.move_wind()
        c1, c2, c3 = cmd.rotor_speeds
        plant_step(self.S, self.P, float(c1), float(c2), float(c3), float(cmd.servo_angle))
        if self.battery is not None:
            self.drain_battery()

    def load_kernels(self) -> None:
        """One call of each kernel a step makes, on copies of the vectors (the plant unchanged): what
        loads their machine code, for :func:`trisitl_foundation.compiled.in_background`."""
        S, P = self.S.copy(), self.P.copy()
        acceleration(S, P)
        plant_step(S, P, 0.0, 0.0, 0.0, 0.0)

    def reread_options(self) -> None:
        """The options changed since the last step: read again what a step reads."""
        step_options(self.P, self.cfg)
        self._options = self.cfg.__dict__.get("_version", 0)

    def move_wind(self) -> None:
        """This step's wind from the wind field, at the altitude and speed through the mean air mass."""
        S, P = self.S, self.P
        field = self._wind_field
        assert field is not None
        mean = field.mean
        ux, uy, uz = S[VEL] - mean[0], S[VEL + 1] - mean[1], S[VEL + 2] - mean[2]
        wind = field.wind(float(S[TIME]), self.cfg.ground_z - float(S[POS + 2]), math.sqrt(ux * ux + uy * uy + uz * uz))
        P[WIND], P[WIND + 1], P[WIND + 2] = wind

    def drain_battery(self) -> None:
        """The rotors' power over the step just made; the battery's voltage limits the next command."""
        S = self.S
        assert self.battery is not None
        self.P[SPEED_SCALE] = self.battery.step(float(S[ROTOR]), float(S[ROTOR + 1]), float(S[ROTOR + 2]))

    # ---------------------------------------------------- the state's slots by name
    time = property(lambda self: float(self.S[TIME]), lambda self, v: self.S.__setitem__(TIME, v))
    on_ground = property(lambda self: bool(self.S[ON_GROUND] != 0.0))
    px = property(lambda self: float(self.S[POS]), lambda self, v: self.S.__setitem__(POS, v))
    py = property(lambda self: float(self.S[POS + 1]), lambda self, v: self.S.__setitem__(POS + 1, v))
    pz = property(lambda self: float(self.S[POS + 2]), lambda self, v: self.S.__setitem__(POS + 2, v))
    vx = property(lambda self: float(self.S[VEL]), lambda self, v: self.S.__setitem__(VEL, v))
    vy = property(lambda self: float(self.S[VEL + 1]), lambda self, v: self.S.__setitem__(VEL + 1, v))
    vz = property(lambda self: float(self.S[VEL + 2]), lambda self, v: self.S.__setitem__(VEL + 2, v))
    qw = property(lambda self: float(self.S[QUAT]), lambda self, v: self.S.__setitem__(QUAT, v))
    qx = property(lambda self: float(self.S[QUAT + 1]), lambda self, v: self.S.__setitem__(QUAT + 1, v))
    qy = property(lambda self: float(self.S[QUAT + 2]), lambda self, v: self.S.__setitem__(QUAT + 2, v))
    qz = property(lambda self: float(self.S[QUAT + 3]), lambda self, v: self.S.__setitem__(QUAT + 3, v))
    wx = property(lambda self: float(self.S[OMEGA]), lambda self, v: self.S.__setitem__(OMEGA, v))
    wy = property(lambda self: float(self.S[OMEGA + 1]), lambda self, v: self.S.__setitem__(OMEGA + 1, v))
    wz = property(lambda self: float(self.S[OMEGA + 2]), lambda self, v: self.S.__setitem__(OMEGA + 2, v))


def _inverse3(M: Mat3) -> Mat3:
    (a, b, c), (d, e, f), (g, h, i) = M
    A, B, C = e * i - f * h, -(d * i - f * g), d * h - e * g
    det = a * A + b * B + c * C
    if det == 0.0:
        raise ValueError("inertia matrix is singular")
    inv = (
        (A / det, -(b * i - c * h) / det, (b * f - c * e) / det),
        (B / det, (a * i - c * g) / det, -(a * f - c * d) / det),
        (C / det, -(a * h - b * g) / det, (a * e - b * d) / det),
    )
    return inv
