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
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

from trisitl_foundation.airframe import Airframe
from trisitl_foundation.rotations import Mat3, Quat, Vec3, quat_to_rot

from sitl_plant.actuators import ActuatorCommand, Actuators
from sitl_plant.battery import Battery, BatteryConfig
from sitl_plant.wind import TurbulenceConfig, WindField, check_wind_acts

SETTLE_TAU = 0.05  # s: how fast a vehicle at rest settles level on its legs


def rotor_wrench(af: Airframe, f1: float, f2: float, f3: float, alpha: float) -> tuple[Vec3, Vec3]:
    """Body force ``F_ab`` (eq 8) and exact body torque (docs/flight-model.md) of the rotors.

    ``f_i`` are rotor thrusts in N, ``alpha`` the tail tilt about body x.
    ``tau = sum r_i x (f_i n_i) + Q_i`` with reaction torques of arm
    ``k = c_Q/c_T``:

        tau_x = -l3 (f2 - f3)
        tau_y = l1 f1 cos a - l2 (f2 + f3) + k f1 sin a
        tau_z = l1 f1 sin a - k f1 cos a + k (f2 - f3)
    """
    k = af.c_Q / af.c_T
    sa, ca = math.sin(alpha), math.cos(alpha)
    u, w = f1 * sa, f1 * ca
    force = (0.0, u, -(f2 + f3 + w))
    torque = (
        -af.l3 * (f2 - f3),
        af.l1 * w - af.l2 * (f2 + f3) + k * u,
        af.l1 * u - k * w + k * (f2 - f3),
    )
    return force, torque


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


class Plant:
    """The tri-rotor plant. ``step(cmd)`` advances one fixed step ``config.dt``."""

    def __init__(self, airframe: Airframe, config: PlantConfig | None = None, state: RigidBodyState | None = None):
        self.af = airframe
        self.cfg = config or PlantConfig()
        if self.cfg.dt <= 0.0 or not math.isfinite(self.cfg.dt):
            raise ValueError(f"plant step must be positive, got {self.cfg.dt}")
        cfg = self.cfg
        check_wind_acts(airframe.drag_coefficient, airframe.source, cfg.wind, cfg.turbulence, cfg.gusts)
        turbulent = cfg.turbulence is not None and cfg.turbulence.w20 > 0.0
        # the wind of the current step (NED, m/s), the drag term's; a WindField moves it each step
        self._wind = cast(Vec3, tuple(cfg.wind))
        self._wind_field = (
            WindField(cfg.wind, cfg.turbulence, tuple(cfg.gusts), cfg.dt) if turbulent or cfg.gusts else None
        )
        self.actuators = Actuators(airframe.actuators, self.cfg.dt, self.cfg.ideal_actuators)
        self.battery = Battery(cfg.battery, airframe.c_Q, cfg.dt) if cfg.battery is not None else None
        J = airframe.J
        self._J = J
        self._Jinv = _inverse3(J)
        # mass, g, J and J^-1 as flat scalars for _deriv (the airframe does not change in flight)
        self._consts = (
            (airframe.mass, airframe.g)
            + tuple(J[0])
            + tuple(J[1])
            + tuple(J[2])
            + tuple(self._Jinv[0])
            + tuple(self._Jinv[1])
            + tuple(self._Jinv[2])
        )
        self._held: tuple[float, ...] = (0.0,) * 9
        self.time = 0.0
        self.reset(state or RigidBodyState())

    # ------------------------------------------------------------------ state
    def reset(self, state: RigidBodyState, time: float = 0.0) -> None:
        self.time = time
        (self.px, self.py, self.pz) = (float(x) for x in state.position)
        (self.vx, self.vy, self.vz) = (float(x) for x in state.velocity)
        q = state.quaternion
        n = math.sqrt(sum(c * c for c in q))
        (self.qw, self.qx, self.qy, self.qz) = (c / n for c in q)
        (self.wx, self.wy, self.wz) = (float(x) for x in state.angular_velocity)
        self._accel: Vec3 | None = (0.0, 0.0, 0.0)
        self.on_ground = False
        if self.cfg.ground and self.pz >= self.cfg.ground_z:
            self.pz = self.cfg.ground_z
            self._rest(settle=False)  # it settles from the first step on

    @property
    def state(self) -> RigidBodyState:
        return RigidBodyState(
            (self.px, self.py, self.pz),
            (self.vx, self.vy, self.vz),
            (self.qw, self.qx, self.qy, self.qz),
            (self.wx, self.wy, self.wz),
        )

    @property
    def wind(self) -> Vec3:
        """The wind of the current step (NED, m/s): the mean, plus turbulence and gusts when configured."""
        return self._wind

    @property
    def R(self) -> Mat3:
        return quat_to_rot((self.qw, self.qx, self.qy, self.qz))

    def outputs(self) -> PlantOutputs:
        R = self.R
        if self._accel is None:  # after an integrated step: its derivative at the new state
            e = self._deriv(self.vx, self.vy, self.vz, self.qw, self.qx, self.qy, self.qz, self.wx, self.wy, self.wz)
            self._accel = (e[0], e[1], e[2])
        ax, ay, az = self._accel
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
            self.state,
            R,
            self._accel,
            sf,
            self.on_ground,
            self.actuators.rotor_speeds,
            self.actuators.alpha,
        )

    # ---------------------------------------------------------------- physics
    def step(self, cmd: ActuatorCommand) -> None:
        af = self.af
        act = self.actuators
        act.step(cmd)
        battery = self.battery
        if battery is not None:  # the rotors' power over this step; the voltage limits the next command
            act.speed_scale = battery.step(act.w1, act.w2, act.w3)
        cT = af.c_T
        (Fb, tau) = rotor_wrench(af, cT * act.w1 * act.w1, cT * act.w2 * act.w2, cT * act.w3 * act.w3, act.alpha)
        dtq = self.cfg.disturbance_torque
        c = self.cfg.cg_offset
        if c[0] or c[1] or c[2]:  # the rotors' arms from the true centre of gravity: tau - c x F_ab
            tau = (
                tau[0] - (c[1] * Fb[2] - c[2] * Fb[1]),
                tau[1] - (c[2] * Fb[0] - c[0] * Fb[2]),
                tau[2] - (c[0] * Fb[1] - c[1] * Fb[0]),
            )
        self._tau = (tau[0] + dtq[0], tau[1] + dtq[1], tau[2] + dtq[2])
        self._Fb = Fb
        # what _deriv needs that is constant over the step, in one tuple (one unpack per evaluation)
        self._held = Fb + tuple(self.cfg.disturbance_force) + self._tau
        dt = self.cfg.dt
        field = self._wind_field
        if field is not None:  # this step's wind, at the altitude and speed through the mean air mass
            mean = field.mean
            ux, uy, uz = self.vx - mean[0], self.vy - mean[1], self.vz - mean[2]
            self._wind = field.wind(self.time, self.cfg.ground_z - self.pz, math.sqrt(ux * ux + uy * uy + uz * uz))

        if self.on_ground and self._net_down_force() >= 0.0:
            self._rest()
        else:
            self.on_ground = False
            v0 = (self.vx, self.vy, self.vz)
            self._rk4(dt)
            gz = self.cfg.ground_z
            if self.cfg.ground and self.pz >= gz:
                self.pz = gz
                if self.vz > 0.0:
                    self.vz = 0.0
                self.on_ground = True
                if self._net_down_force() >= 0.0:
                    self._rest()
                # the touchdown stops the vehicle within this step: the accelerometer feels it
                self._accel = ((self.vx - v0[0]) / dt, (self.vy - v0[1]) / dt, (self.vz - v0[2]) / dt)
        self.time += dt

    def _net_down_force(self) -> float:
        """NED-z component of the non-gravity forces plus weight (N); >= 0 pushes into the ground."""
        qw, qx, qy, qz = self.qw, self.qx, self.qy, self.qz
        # third row of R
        r20 = 2.0 * (qx * qz - qw * qy)
        r21 = 2.0 * (qy * qz + qw * qx)
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        Fb = self._Fb
        return self.af.mass * self.af.g + r20 * Fb[0] + r21 * Fb[1] + r22 * Fb[2] + self.cfg.disturbance_force[2]

    def _rest(self, settle: bool = True) -> None:
        """Sit on the landing gear: at rest, settling level on the legs (yaw kept) with a time
        constant of SETTLE_TAU. The settling is a rotation like any other: the angular velocity
        (and so the gyro) shows it, so an estimator is not thrown off by a jump no gyro saw."""
        self.on_ground = True
        self.vx = self.vy = self.vz = 0.0
        self._accel = (0.0, 0.0, 0.0)
        if not settle:
            self.wx = self.wy = self.wz = 0.0
            return
        qw, qx, qy, qz = self.qw, self.qx, self.qy, self.qz
        n = math.hypot(qw, qz)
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
        dt = self.cfg.dt
        if s < 1e-12:
            self.wx = self.wy = self.wz = 0.0
            return
        angle = 2.0 * math.atan2(s, ew)
        frac = min(1.0, dt / SETTLE_TAU)
        step = angle * frac
        ux, uy, uz = ex / s, ey / s, ez / s
        self.wx, self.wy, self.wz = ux * step / dt, uy * step / dt, uz * step / dt
        h = 0.5 * step
        c, sn = math.cos(h), math.sin(h)
        rw, rx, ry, rz = c, ux * sn, uy * sn, uz * sn
        nw = qw * rw - qx * rx - qy * ry - qz * rz
        nx = qw * rx + qx * rw + qy * rz - qz * ry
        ny = qw * ry - qx * rz + qy * rw + qz * rx
        nz = qw * rz + qx * ry - qy * rx + qz * rw
        m = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        self.qw, self.qx, self.qy, self.qz = nw * m, nx * m, ny * m, nz * m

    def _deriv(self, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz):
        """Time derivatives of (v, q, Omega) at the given state; p_dot = v."""
        af = self.af
        m, g, j00, j01, j02, j10, j11, j12, j20, j21, j22, i00, i01, i02, i10, i11, i12, i20, i21, i22 = self._consts
        Fb0, Fb1, Fb2, dF0, dF1, dF2, t0, t1, t2 = self._held  # rotor force, disturbance force, torque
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
        cd = af.drag_coefficient
        if cd:
            wind = self._wind
            ux, uy, uz = vx - wind[0], vy - wind[1], vz - wind[2]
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

    def _rk4(self, h: float) -> None:
        px, py, pz = self.px, self.py, self.pz
        vx, vy, vz = self.vx, self.vy, self.vz
        qw, qx, qy, qz = self.qw, self.qx, self.qy, self.qz
        wx, wy, wz = self.wx, self.wy, self.wz
        d = self._deriv
        h2 = 0.5 * h
        # stage k: velocity derivative a_k, quaternion derivative q_k, angular acceleration w_k;
        # the stage's velocity (the position's derivative) is its first three arguments
        a1x, a1y, a1z, q1w, q1x, q1y, q1z, w1x, w1y, w1z = d(vx, vy, vz, qw, qx, qy, qz, wx, wy, wz)
        v2x, v2y, v2z = vx + h2 * a1x, vy + h2 * a1y, vz + h2 * a1z
        a2x, a2y, a2z, q2w, q2x, q2y, q2z, w2x, w2y, w2z = d(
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
        a3x, a3y, a3z, q3w, q3x, q3y, q3z, w3x, w3y, w3z = d(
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
        a4x, a4y, a4z, q4w, q4x, q4y, q4z, w4x, w4y, w4z = d(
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
        self.px = px + h6 * (vx + 2.0 * (v2x + v3x) + v4x)
        self.py = py + h6 * (vy + 2.0 * (v2y + v3y) + v4y)
        self.pz = pz + h6 * (vz + 2.0 * (v2z + v3z) + v4z)
        self.vx = vx = vx + h6 * (a1x + 2.0 * (a2x + a3x) + a4x)
        self.vy = vy = vy + h6 * (a1y + 2.0 * (a2y + a3y) + a4y)
        self.vz = vz = vz + h6 * (a1z + 2.0 * (a2z + a3z) + a4z)
        qw = qw + h6 * (q1w + 2.0 * (q2w + q3w) + q4w)
        qx = qx + h6 * (q1x + 2.0 * (q2x + q3x) + q4x)
        qy = qy + h6 * (q1y + 2.0 * (q2y + q3y) + q4y)
        qz = qz + h6 * (q1z + 2.0 * (q2z + q3z) + q4z)
        n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        self.qw, self.qx, self.qy, self.qz = qw, qx, qy, qz = qw * n, qx * n, qy * n, qz * n
        self.wx = wx = wx + h6 * (w1x + 2.0 * (w2x + w3x) + w4x)
        self.wy = wy = wy + h6 * (w1y + 2.0 * (w2y + w3y) + w4y)
        self.wz = wz = wz + h6 * (w1z + 2.0 * (w2z + w3z) + w4z)
        # the acceleration at the end of the step (the accelerometer's) is evaluated when outputs() asks
        # for it (with this step's held wrench and wind): a flight on ground truth never does
        self._accel = None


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
