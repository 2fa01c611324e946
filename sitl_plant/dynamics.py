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

from trisitl.foundation.airframe import Airframe
from trisitl.foundation.rotations import Mat3, Quat, Vec3, quat_to_rot

from sitl_plant.actuators import ActuatorCommand, Actuators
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
        self._wind = tuple(cfg.wind)
        self._wind_field = WindField(cfg.wind, cfg.turbulence, tuple(cfg.gusts), cfg.dt) if turbulent or cfg.gusts else None
        self.actuators = Actuators(airframe.actuators, self.cfg.dt, self.cfg.ideal_actuators)
        J = airframe.J
        self._J = J
        self._Jinv = _inverse3(J)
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
        self._accel = (0.0, 0.0, 0.0)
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
            self.time, self.state, R, self._accel, sf, self.on_ground,
            self.actuators.rotor_speeds, self.actuators.alpha,
        )

    # ---------------------------------------------------------------- physics
    def step(self, cmd: ActuatorCommand) -> None:
        af = self.af
        act = self.actuators
        act.step(cmd)
        cT = af.c_T
        (Fb, tau) = rotor_wrench(af, cT * act.w1 * act.w1, cT * act.w2 * act.w2, cT * act.w3 * act.w3, act.alpha)
        dtq = self.cfg.disturbance_torque
        c = self.cfg.cg_offset
        if c[0] or c[1] or c[2]:  # the rotors' arms from the true centre of gravity: tau - c x F_ab
            tau = (tau[0] - (c[1] * Fb[2] - c[2] * Fb[1]), tau[1] - (c[2] * Fb[0] - c[0] * Fb[2]),
                   tau[2] - (c[0] * Fb[1] - c[1] * Fb[0]))
        self._tau = (tau[0] + dtq[0], tau[1] + dtq[1], tau[2] + dtq[2])
        self._Fb = Fb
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
        m = af.mass
        Fb = self._Fb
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
        dF = self.cfg.disturbance_force
        Fx = r00 * Fb[0] + r01 * Fb[1] + r02 * Fb[2] + dF[0]
        Fy = r10 * Fb[0] + r11 * Fb[1] + r12 * Fb[2] + dF[1]
        Fz = r20 * Fb[0] + r21 * Fb[1] + r22 * Fb[2] + dF[2]
        cd = af.drag_coefficient
        if cd:
            wind = self._wind
            ux, uy, uz = vx - wind[0], vy - wind[1], vz - wind[2]
            s = -cd * math.sqrt(ux * ux + uy * uy + uz * uz)
            Fx += s * ux
            Fy += s * uy
            Fz += s * uz
        ax = Fx / m
        ay = Fy / m
        az = Fz / m + af.g
        # q_dot = 1/2 q (x) (0, Omega)
        dqw = 0.5 * (-qx * wx - qy * wy - qz * wz)
        dqx = 0.5 * (qw * wx + qy * wz - qz * wy)
        dqy = 0.5 * (qw * wy - qx * wz + qz * wx)
        dqz = 0.5 * (qw * wz + qx * wy - qy * wx)
        # J Omega_dot = tau - Omega x J Omega   (eq 5)
        J = self._J
        hx = J[0][0] * wx + J[0][1] * wy + J[0][2] * wz
        hy = J[1][0] * wx + J[1][1] * wy + J[1][2] * wz
        hz = J[2][0] * wx + J[2][1] * wy + J[2][2] * wz
        tau = self._tau
        mx = tau[0] - (wy * hz - wz * hy)
        my = tau[1] - (wz * hx - wx * hz)
        mz = tau[2] - (wx * hy - wy * hx)
        Ji = self._Jinv
        dwx = Ji[0][0] * mx + Ji[0][1] * my + Ji[0][2] * mz
        dwy = Ji[1][0] * mx + Ji[1][1] * my + Ji[1][2] * mz
        dwz = Ji[2][0] * mx + Ji[2][1] * my + Ji[2][2] * mz
        return ax, ay, az, dqw, dqx, dqy, dqz, dwx, dwy, dwz

    def _rk4(self, h: float) -> None:
        px, py, pz = self.px, self.py, self.pz
        vx, vy, vz = self.vx, self.vy, self.vz
        qw, qx, qy, qz = self.qw, self.qx, self.qy, self.qz
        wx, wy, wz = self.wx, self.wy, self.wz
        d = self._deriv
        h2 = 0.5 * h
        k1 = d(vx, vy, vz, qw, qx, qy, qz, wx, wy, wz)
        v1 = (vx, vy, vz)
        s = k1
        k2 = d(vx + h2 * s[0], vy + h2 * s[1], vz + h2 * s[2], qw + h2 * s[3], qx + h2 * s[4], qy + h2 * s[5],
               qz + h2 * s[6], wx + h2 * s[7], wy + h2 * s[8], wz + h2 * s[9])
        v2 = (vx + h2 * k1[0], vy + h2 * k1[1], vz + h2 * k1[2])
        s = k2
        k3 = d(vx + h2 * s[0], vy + h2 * s[1], vz + h2 * s[2], qw + h2 * s[3], qx + h2 * s[4], qy + h2 * s[5],
               qz + h2 * s[6], wx + h2 * s[7], wy + h2 * s[8], wz + h2 * s[9])
        v3 = (vx + h2 * k2[0], vy + h2 * k2[1], vz + h2 * k2[2])
        s = k3
        k4 = d(vx + h * s[0], vy + h * s[1], vz + h * s[2], qw + h * s[3], qx + h * s[4], qy + h * s[5],
               qz + h * s[6], wx + h * s[7], wy + h * s[8], wz + h * s[9])
        v4 = (vx + h * k3[0], vy + h * k3[1], vz + h * k3[2])
        h6 = h / 6.0
        self.px = px + h6 * (v1[0] + 2.0 * (v2[0] + v3[0]) + v4[0])
        self.py = py + h6 * (v1[1] + 2.0 * (v2[1] + v3[1]) + v4[1])
        self.pz = pz + h6 * (v1[2] + 2.0 * (v2[2] + v3[2]) + v4[2])
        self.vx = vx + h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
        self.vy = vy + h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
        self.vz = vz + h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
        qw = qw + h6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
        qx = qx + h6 * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4])
        qy = qy + h6 * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5])
        qz = qz + h6 * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6])
        n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        self.qw, self.qx, self.qy, self.qz = qw * n, qx * n, qy * n, qz * n
        self.wx = wx + h6 * (k1[7] + 2.0 * (k2[7] + k3[7]) + k4[7])
        self.wy = wy + h6 * (k1[8] + 2.0 * (k2[8] + k3[8]) + k4[8])
        self.wz = wz + h6 * (k1[9] + 2.0 * (k2[9] + k3[9]) + k4[9])
        e = d(self.vx, self.vy, self.vz, self.qw, self.qx, self.qy, self.qz, self.wx, self.wy, self.wz)
        self._accel = (e[0], e[1], e[2])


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
