"""The error-state filter's core: the nominal state and its covariance, the prediction, and the fusion
every aiding source goes through (PX4's EKF2: ``ekf.cpp``, ``covariance.cpp``, the generic fusion of
``ekf_helper.cpp``). The aiding sources (``gps_fusion.py``, ``baro_fusion.py``, ``mag_fusion.py``) build
their observations from blocks of P and fuse them here; ``autopilot/estimation/ekf.py`` puts them together.

Nominal state: position p and velocity v (local NED), attitude q (body FRD to NED), gyro bias b_g,
accelerometer bias b_a and the height offset b_baro (whose offset it is: ``height_reference.py``).
Error state (16): ``dx = [dp, dv, dtheta, db_g, db_a, db_baro]`` with the attitude error in the body
frame, ``R_true = R Exp(dtheta)``.

- Alignment (PX4's initialiseFilter, ``ekf_alignment.py``): roll and pitch from the mean specific force at
  rest, yaw from the mean field, tilt-compensated, plus the declination of the field at the origin.
- Prediction: the nominal state at every IMU sample (``w = gyro - b_g``, ``f = accel - b_a``,
  ``v += (R f + g e3) dt``, ``p += v dt + ...``, ``R <- R Exp(w dt)``: what the controller flies on is
  current at once); the covariance ``P <- F P F^T + Q`` once per filter period (PX4's EKF2_PREDICT_US,
  10 ms: every third sample at 250 Hz), over the samples since the last, with
  ``dv' = -R [f]x dtheta - R db_a``, ``dtheta' = -[w]x dtheta - db_g``, random-walk biases, ``f`` and
  ``w`` their means over the period and ``R`` the attitude at its start (PX4's EKF2 predicts on its
  down-sampled delta angles and velocities the same way).
- Fusion: every update is gated on its normalised innovation (chi-square, 99.99 %); the covariance update
  is Joseph's form and P is symmetrised after every step, so it stays symmetric positive definite; the
  error state is injected into the nominal state.
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np

from trisitl_foundation.earth import magnetic_field_ned
from trisitl_foundation.geodesy import LocalFrame
from trisitl_foundation.rotations import Vec3, quat_to_rot

from autopilot.estimation.ekf_alignment import Alignment
from autopilot.estimation.ekf_config import EkfConfig

G = 9.81
N = 16  # error-state size: dp, dv, dtheta, db_g, db_a, db_baro
# chi-square thresholds at 99.99 % for 1 and 3 degrees of freedom
CHI2 = {1: 15.14, 3: 21.11}


def _quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _quat_exp(rv) -> tuple[float, float, float, float]:
    a = math.sqrt(rv[0] * rv[0] + rv[1] * rv[1] + rv[2] * rv[2])
    if a < 1e-12:
        return (1.0, 0.5 * rv[0], 0.5 * rv[1], 0.5 * rv[2])
    s = math.sin(0.5 * a) / a
    return (math.cos(0.5 * a), rv[0] * s, rv[1] * s, rv[2] * s)


def _normalised(q):
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def _inv3(S: np.ndarray):
    """Inverse of a 3x3 matrix by cofactors (numpy's inv costs 3-10 us at this size); None if singular."""
    (a, b, c), (d, e, f), (g, h, i) = S.tolist()
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A + b * B + c * C
    if not (det != 0.0 and math.isfinite(det)):
        return None
    r = 1.0 / det
    return np.array(
        (
            (A * r, (c * h - b * i) * r, (b * f - c * e) * r),
            (B * r, (a * i - c * g) * r, (c * d - a * f) * r),
            (C * r, (b * g - a * h) * r, (a * e - b * d) * r),
        )
    )


def initial_covariance(c: EkfConfig) -> np.ndarray:
    """P at alignment: position and velocity unknown until the first GPS fix (which sets their block), the
    attitude from the alignment's accuracy, the biases at their turn-on sigmas."""
    P = np.zeros((N, N))
    P[0:3, 0:3] = np.eye(3) * 100.0
    P[3:6, 3:6] = np.eye(3) * 1.0
    P[6:9, 6:9] = np.diag([0.02, 0.02, 0.1]) ** 2 * 25.0
    P[9:12, 9:12] = np.eye(3) * c.gyro_bias_init**2
    P[12:15, 12:15] = np.eye(3) * c.accel_bias_init**2
    P[15, 15] = max(c.gps_pos_noise_v, c.baro_noise) ** 2  # the offset between the baro's and the GPS's height
    return P


# The entries of the transition matrix F that change from step to step (the rest is I, or dt-only):
# dv/dtheta = -R [f]x dt (rows 3-5, cols 6-8), dv/db_a = -R dt (rows 3-5, cols 12-14), and the
# off-diagonal of dtheta/dtheta = I - [w]x dt (rows 6-8, cols 6-8); then the dt-only entries dp/dv = dt
# (rows 0-2, cols 3-5) and dtheta/db_g = -dt (rows 6-8, cols 9-11): the step's dt differs from the last one's
# in its last bits nearly every step (a difference of float times), so they are written at every prediction too.
_F_ROWS = np.array([3, 3, 3, 4, 4, 4, 5, 5, 5] * 2 + [6, 6, 7, 7, 8, 8] + [0, 1, 2, 6, 7, 8])
_F_COLS = np.array([6, 7, 8] * 3 + [12, 13, 14] * 3 + [7, 8, 6, 8, 6, 7] + [3, 4, 5, 9, 10, 11])
_F_FLAT = _F_ROWS * 16 + _F_COLS  # the same entries in F.ravel() (a view: F is C-contiguous)


class AidSource:
    """One fused measurement's status (PX4's estimator_aid_source1d / 3d): its gate (the chi-square
    threshold for its degrees of freedom), the last innovation and test ratio (``nis / gate``, 1 at the
    gate; the flight log's estimator_innovations, ESTIMATOR_STATUS), and how many updates were fused and
    rejected."""

    __slots__ = ("name", "gate", "innovation", "test_ratio", "fused", "rejected")

    def __init__(self, name: str, dof: int):
        self.name = name
        self.gate = CHI2[dof]
        self.innovation: Any = None  # a float (1 dof) or a 3-vector; None until one is tested
        self.test_ratio = 0.0
        self.fused = 0
        self.rejected = 0


class EkfCore:
    """The nominal state (plain floats: the hot loop is scalar), the covariance and the local origin;
    predicted by the IMU, corrected through :meth:`fuse`."""

    def __init__(self, cfg: EkfConfig):
        self.cfg = cfg
        self.origin: tuple[float, float, float] | None = None
        self.frame: LocalFrame | None = None
        self.field: Vec3 | None = None  # the Earth's field at the origin, NED, gauss
        self.aligned = False
        self.pos = [0.0, 0.0, 0.0]  # m, local NED
        self.vel = [0.0, 0.0, 0.0]  # m/s, NED
        self.q = (1.0, 0.0, 0.0, 0.0)
        self._Rq, self._R = None, None  # the attitude rot() last converted, and its R
        self.gyro_bias = [0.0, 0.0, 0.0]
        self.accel_bias = [0.0, 0.0, 0.0]
        self.b_baro = 0.0  # m, down: the offset of the height sensor that is not the reference
        self._P = np.zeros((N, N))
        # the covariance prediction not made yet: [R at its start, sum w dt (3), sum f dt (3), dt, samples, samples due]
        self.pending: list[Any] | None = None
        self.t_imu: float | None = None
        self.omega = (0.0, 0.0, 0.0)
        self.alignment = Alignment()
        # when GPS last aided position and velocity (a fusion, a reset, the start); -inf before the first fix
        self.t_pos_aided = -math.inf
        self._F = np.eye(N)
        self._F_flat = self._F.ravel()
        self.configured()

    def configured(self) -> None:
        """The process noise per second (the diagonal of Q is this times dt), from the configuration as it is
        now: at the start, and after a noise parameter changed in flight."""
        c = self.cfg
        self._Q_rate = np.array(
            [0.0] * 3
            + [c.accel_noise**2] * 3
            + [c.gyro_noise**2] * 3
            + [c.gyro_bias_rw**2] * 3
            + [c.accel_bias_rw**2] * 3
            + [c.baro_bias_rw**2]
        )

    def __setstate__(self, state: dict) -> None:
        """A copy (copy.deepcopy, pickle) writes F through a view of its own F: copied as an array of
        its own, ``_F_flat`` would leave the copy's F stale and its covariance would drift from the original's."""
        self.__dict__.update(state)
        self._F_flat = self._F.ravel()

    @property
    def P(self) -> np.ndarray:
        """The error-state covariance, with any prediction still pending made first."""
        if self.pending is not None:
            self.propagate()
        return self._P

    @P.setter
    def P(self, value: np.ndarray) -> None:
        self.pending = None
        self._P = value

    def rot(self):
        """R of the attitude ``q``, converted once per attitude: the prediction, the estimate and
        the magnetometer each need it, mostly for the same q."""
        q = self.q
        if q is not self._Rq:
            self._Rq, self._R = q, quat_to_rot(q)
        return self._R

    # ------------------------------------------------------------- alignment
    def level(self, t: float, accel) -> None:
        """An IMU sample before alignment, into the alignment's means; aligned once they span 50 samples,
        the magnetometer has been seen and the field at the origin is known."""
        alignment = self.alignment
        alignment.add_accel(accel)
        self.t_imu = t
        if alignment.ready() and self.field is not None:
            self.q = alignment.attitude(self.field)
            self._start()

    def _start(self) -> None:
        """Aligned: the filter starts, from its initial covariance."""
        self.P = initial_covariance(self.cfg)
        self.aligned = True

    def initialize(self, t: float, q, velocity, lat: float, lon: float, alt: float) -> None:
        """Start aligned at a known state, the local origin at (lat, lon, alt)."""
        self.set_origin((lat, lon, alt))
        self._start()
        self.q = _normalised(tuple(q))
        self.set_position_velocity((0.0, 0.0, 0.0), velocity)
        self.set_position_covariance()
        self.P[6:9, 6:9] = np.eye(3) * math.radians(1.0) ** 2
        self.t_pos_aided = self.t_imu = t

    def set_origin(self, origin) -> None:
        """The local NED origin, and the Earth's field there (the world model's, unless configured)."""
        self.origin = cast(Vec3, tuple(origin))  # (lat, lon, alt)
        self.frame = LocalFrame(self.origin)
        f = self.cfg.mag_field_ned
        self.field = cast(Vec3, tuple(f)) if f is not None else magnetic_field_ned(*self.origin)

    # ---------------------------------------------------------------- resets
    def set_position_velocity(self, pos, vel) -> None:
        self.pos = [float(c) for c in pos]
        self.vel = [float(c) for c in vel]

    def set_position_covariance(self, sh: float | None = None, sv: float | None = None) -> None:
        """P's position and velocity block: the GPS noise (the fix's eph / epv, or the floor), nothing between."""
        c = self.cfg
        sh = max(c.gps_pos_noise_h, sh or 0.0)
        sv = max(c.gps_pos_noise_v, sv or 0.0)
        self.P[0:6, 0:6] = np.diag([sh * sh, sh * sh, sv * sv] + [c.gps_vel_noise**2] * 3)

    def reset_position_velocity(self, pos, vel, sh: float | None = None, sv: float | None = None) -> None:
        """Position and velocity reset to a measurement: their covariance with the rest dropped, their own
        the measurement's (PX4's resetHorizontalPositionTo, resetVelocityTo)."""
        self.set_position_velocity(pos, vel)
        P = self.P
        P[0:6, :] = 0.0
        P[:, 0:6] = 0.0
        self.set_position_covariance(sh, sv)

    # ------------------------------------------------------------ prediction
    def predict(self, t: float, a, w) -> None:
        """The IMU sample at ``t`` (0 < dt < 0.1 s since the last, else only its time is taken).
        Strapdown step now; the sample into the pending covariance prediction, made (scalars except the
        one 16x16 product) once per filter period (``flush``) or when P is next needed: the nominal
        state the controller flies on is current at once, the covariance only matters to the next update."""
        dt = t - self.t_imu if self.t_imu is not None else 0.0
        self.t_imu = t
        if not (0.0 < dt < 0.1):
            return
        bg, ba, p, v = self.gyro_bias, self.accel_bias, self.pos, self.vel
        ox, oy, oz = w[0] - bg[0], w[1] - bg[1], w[2] - bg[2]
        fx, fy, fz = a[0] - ba[0], a[1] - ba[1], a[2] - ba[2]
        R = self.rot()
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
        ax = r00 * fx + r01 * fy + r02 * fz
        ay = r10 * fx + r11 * fy + r12 * fz
        az = r20 * fx + r21 * fy + r22 * fz + G
        h = 0.5 * dt * dt
        p[0] += v[0] * dt + ax * h
        p[1] += v[1] * dt + ay * h
        p[2] += v[2] * dt + az * h
        v[0] += ax * dt
        v[1] += ay * dt
        v[2] += az * dt
        # q <- normalised(q (x) Exp(w dt)): _normalised(_quat_mul(q, _quat_exp(w dt))) written out
        rx, ry, rz = ox * dt, oy * dt, oz * dt
        an = math.sqrt(rx * rx + ry * ry + rz * rz)
        if an < 1e-12:
            bw, bx, by, bz = 1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz
        else:
            s = math.sin(0.5 * an) / an
            bw, bx, by, bz = math.cos(0.5 * an), rx * s, ry * s, rz * s
        sw, sx, sy, sz = self.q
        qw = sw * bw - sx * bx - sy * by - sz * bz
        qx = sw * bx + sx * bw + sy * bz - sz * by
        qy = sw * by - sx * bz + sy * bw + sz * bx
        qz = sw * bz + sx * by - sy * bx + sz * bw
        n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        self.q = (qw / n, qx / n, qy / n, qz / n)
        self.omega = (ox, oy, oz)
        pend = self.pending
        if pend is None:  # F at the attitude the period started from, w and f summed over it; the period in
            # whole samples, the nearest (a tie up: 10 ms of 4 ms samples is 3, whatever dt's last bits)
            due = max(1, int(self.cfg.predict_period / dt + 0.5 + 1e-6))
            self.pending = [R, ox * dt, oy * dt, oz * dt, fx * dt, fy * dt, fz * dt, dt, 1, due]
        else:
            pend[1] += ox * dt
            pend[2] += oy * dt
            pend[3] += oz * dt
            pend[4] += fx * dt
            pend[5] += fy * dt
            pend[6] += fz * dt
            pend[7] += dt
            pend[8] += 1

    def propagate(self) -> None:
        """``P <- F P F^T + Q`` over the pending samples: one step of their summed dt, with the mean
        w and f (their sums over dt: ``[w]x dt = [sum w dt]x``) and R at the first one's attitude."""
        ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22)), rx, ry, rz, fx, fy, fz, dt, _, _ = cast(
            list[Any], self.pending
        )  # P and flush call it only with one pending
        self.pending = None
        F = self._F
        # -R [f]x dt = -R [sum f dt]x, column by column: [u]x e_j gives (0, uz, -uy), (-uz, 0, ux), (uy, -ux, 0)
        self._F_flat[_F_FLAT] = (
            r02 * fy - r01 * fz,
            r00 * fz - r02 * fx,
            r01 * fx - r00 * fy,
            r12 * fy - r11 * fz,
            r10 * fz - r12 * fx,
            r11 * fx - r10 * fy,
            r22 * fy - r21 * fz,
            r20 * fz - r22 * fx,
            r21 * fx - r20 * fy,
            -dt * r00,
            -dt * r01,
            -dt * r02,
            -dt * r10,
            -dt * r11,
            -dt * r12,
            -dt * r20,
            -dt * r21,
            -dt * r22,
            rz,
            -ry,
            -rz,
            rx,
            ry,
            -rx,
            dt,
            dt,
            dt,
            -dt,
            -dt,
            -dt,
        )
        P = np.dot(np.dot(F, self._P), F.T)
        P.ravel()[:: N + 1] += self._Q_rate * dt
        P = P + P.T
        P *= 0.5  # 0.5 * (P + P^T) without a third array
        self._P = P

    # ---------------------------------------------------------------- fusion
    def fuse(self, source: AidSource, innovation, PHt: np.ndarray, S) -> bool:
        """Gate and fuse one update, given ``P H^T`` and ``S = H P H^T + R`` (H is sparse: the
        callers build both from blocks of P). Joseph's form, expanded for any gain K:
        ``(I - K H) P (I - K H)^T + K R K^T = P - K (P H^T)^T - (P H^T) K^T + K S K^T``."""
        scalar = PHt.ndim == 1
        if scalar:
            if not S > 0.0:
                return False
            nis = innovation * innovation / S
        else:
            Sinv = _inv3(S)
            if Sinv is None:
                return False
            nis = float(innovation @ Sinv @ innovation)
        if not math.isfinite(nis):
            return False
        gate = source.gate
        source.test_ratio = nis / gate
        source.innovation = innovation
        if nis > gate:
            source.rejected += 1
            return False
        if scalar:
            K = PHt / S
            dx = K * innovation
            KPHt = np.outer(K, PHt)
            P = self.P - KPHt - KPHt.T + S * np.outer(K, K)
        else:
            K = PHt @ Sinv
            dx = K @ innovation
            KPHt = K @ PHt.T
            P = self.P - KPHt - KPHt.T + K @ S @ K.T
        self.P = 0.5 * (P + P.T)
        self._inject(dx.tolist())
        source.fused += 1
        return True

    def _inject(self, dx) -> None:
        """The error state into the nominal state (the attitude's on the right: ``q <- q (x) Exp(dtheta)``)."""
        p, v, bg, ba = self.pos, self.vel, self.gyro_bias, self.accel_bias
        for i in range(3):
            p[i] += dx[i]
            v[i] += dx[3 + i]
            bg[i] += dx[9 + i]
            ba[i] += dx[12 + i]
        self.q = _normalised(_quat_mul(self.q, _quat_exp(dx[6:9])))
        self.b_baro += dx[15]
