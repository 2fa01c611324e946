"""An error-state extended Kalman filter: attitude, velocity, position, gyro and
accelerometer biases from HIL_SENSOR and HIL_GPS (pure: data and time in).

Nominal state: position p and velocity v (local NED), attitude q (body FRD
to NED), gyro bias b_g, accelerometer bias b_a, and the barometer's height
offset b_baro (the baro's zero is set from a noisy first GPS height, and
drifts with the weather; GPS heights make it observable). That is GPS as the
height reference (``height_reference`` 1, PX4's EKF2_HGT_REF, the default);
with the barometer as the reference (0) the same state is the GPS height's
offset from the baro's, and the filter's height follows the barometer (PX4's
"baro" height mode). Error state (16):
``dx = [dp, dv, dtheta, db_g, db_a, db_baro]`` with the attitude error in
the body frame, ``R_true = R Exp(dtheta)``.

- Prediction: the nominal state at every IMU sample (``w = gyro - b_g``,
  ``f = accel - b_a``, ``v += (R f + g e3) dt``, ``p += v dt + ...``,
  ``R <- R Exp(w dt)``: what the controller flies on is current at once); the
  covariance ``P <- F P F^T + Q`` once per filter period (PX4's
  EKF2_PREDICT_US, 10 ms: every third sample at 250 Hz), over the samples
  since the last, with ``dv' = -R [f]x dtheta - R db_a``,
  ``dtheta' = -[w]x dtheta - db_g``, random-walk biases, ``f`` and ``w``
  their means over the period and ``R`` the attitude at its start (PX4's
  EKF2 predicts on its down-sampled delta angles and velocities the same way).
- Updates: GPS position and velocity (delayed by ``gps_delay``: the
  prediction of a fix taken ``gps_delay`` ago is ``p - v gps_delay``),
  barometric height, and the magnetometer vector against the Earth field
  (``h = R^T m``, ``H_theta = [R^T m]x``).
- Every update is gated on its normalised innovation (chi-square, 99.99 %);
  non-finite data never reach the filter; the covariance update is Joseph's
  form and P is symmetrised after every step, so it stays symmetric positive
  definite. When GPS is rejected for ``reset_after`` s in a row (a jump, a
  diverged filter), position and velocity are reset to GPS.
- Health: attitude once aligned; horizontal position while GPS was fused
  within ``no_aid_timeout`` (dead reckoning in between).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from trisitl_foundation.earth import magnetic_field_ned
from trisitl_foundation.geodesy import LocalFrame
from trisitl_foundation.rotations import Vec3, quat_to_rot

from autopilot.estimation.estimator import Estimate, Estimator, EstimatorHealth

G = 9.81
HGT_REF_BARO, HGT_REF_GPS = 0, 1  # EkfConfig.height_reference: PX4's EKF2_HGT_REF values
N = 16  # error-state size: dp, dv, dtheta, db_g, db_a, db_baro
# chi-square thresholds at 99.99 % for 1 and 3 degrees of freedom
CHI2 = {1: 15.14, 3: 21.11}


@dataclass
class EkfConfig:
    """Noise the filter assumes (per sample sigmas come from densities and dt)."""

    # defaults: the plant's `default` sensors (docs/sensors.md): the IMU's densities inflated 1.2x and its
    # bias walks 3x for what the filter does not model (actuators changing inside a step, discretisation);
    # NEES on the plant's own sensor models (trisitl/bench/ekf_goals.py) is 0.7-0.9 per axis for those blocks
    gyro_noise: float = 2.9e-4  # rad/s/sqrt(Hz) (BMI088: 2.44e-4)
    accel_noise: float = 2.1e-3  # m/s^2/sqrt(Hz) (BMI088: 1.72e-3)
    gyro_bias_rw: float = 3.0e-6  # rad/s^2/sqrt(Hz) (the plant's BMI088 walk: 9.7e-7)
    accel_bias_rw: float = 1.0e-4  # m/s^3/sqrt(Hz) (the plant's: 3.9e-5)
    gyro_bias_init: float = 0.02  # rad/s, 1 sigma at start (BMI088 turn-on: 1 deg/s)
    accel_bias_init: float = 0.3  # m/s^2 (BMI088 turn-on: 20 mg)
    # GPS position noise floor: the fix's eph/epv take over when they report more. The default RTK
    # receiver reports 0.0085 / 0.0148 m, but its error wanders (correlated over ~100 s) and the filter
    # takes fixes as independent: a floor 2.4x the reported sigma keeps the position NEES at its
    # 3 degrees of freedom. (PX4's EKF2_GPS_P_NOISE floor is 0.5 m, set for uncorrected receivers.)
    gps_pos_noise_h: float = 0.02  # m
    gps_pos_noise_v: float = 0.035  # m
    gps_vel_noise: float = 0.1  # m/s
    gps_delay: float = 0.12  # s (the plant's GPS latency; PX4's EKF2_GPS_DELAY is 0.11)
    baro_noise: float = 0.3  # m (MS5611 at OSR 1024: 0.24 m)
    baro_bias_rw: float = 0.005  # m/sqrt(s): the baro's offset from the GPS height wanders (weather)
    mag_noise: float = 0.002  # gauss (RM3100: 1.5e-4)
    baro_period: float = 0.04  # s: barometer innovations averaged and fused at 25 Hz
    mag_period: float = 0.04  # s: magnetometer innovations averaged and fused at 25 Hz (PX4's EKF2 fuses
    #                           downsampled data too; a fusion costs ~14 us, too much for every sample)
    reset_after: float = 2.0  # s of rejected GPS before a reset to it
    no_aid_timeout: float = 5.0  # s without GPS before horizontal position is invalid
    height_reference: int = 1  # PX4's EKF2_HGT_REF: 0 the barometer, 1 GPS (the height b_baro is relative to)
    predict_period: float = 0.01  # s: PX4's EKF2_PREDICT_US, the covariance prediction's period (whole IMU samples,
    #                               the nearest: 3 at 250 Hz); 0: every sample
    mag_field_ned: Vec3 | None = (
        None  # gauss, NED; None: the world model's field at the origin (trisitl_foundation/earth.py)
    )


def ekf_from_params(params) -> "Ekf":
    """The EKF as the parameters configure it (EKF2_HGT_REF, EKF2_PREDICT_US; the rest is EkfConfig's defaults)."""
    return Ekf(
        EkfConfig(
            height_reference=params.get_int("EKF2_HGT_REF"), predict_period=params.get_int("EKF2_PREDICT_US") * 1e-6
        )
    )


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


# The entries of the transition matrix F that change from step to step (the rest is I, or dt-only):
# dv/dtheta = -R [f]x dt (rows 3-5, cols 6-8), dv/db_a = -R dt (rows 3-5, cols 12-14), and the
# off-diagonal of dtheta/dtheta = I - [w]x dt (rows 6-8, cols 6-8); then the dt-only entries dp/dv = dt
# (rows 0-2, cols 3-5) and dtheta/db_g = -dt (rows 6-8, cols 9-11): the step's dt differs from the last one's
# in its last bits nearly every step (a difference of float times), so they are written at every prediction too.
_F_ROWS = np.array([3, 3, 3, 4, 4, 4, 5, 5, 5] * 2 + [6, 6, 7, 7, 8, 8] + [0, 1, 2, 6, 7, 8])
_F_COLS = np.array([6, 7, 8] * 3 + [12, 13, 14] * 3 + [7, 8, 6, 8, 6, 7] + [3, 4, 5, 9, 10, 11])
_F_FLAT = _F_ROWS * 16 + _F_COLS  # the same entries in F.ravel() (a view: F is C-contiguous)


class Ekf(Estimator):
    def __init__(self, config: EkfConfig | None = None):
        self.cfg = config or EkfConfig()
        self.reset()

    def reset(self) -> None:
        self.origin: tuple[float, float, float] | None = None
        self._frame: LocalFrame | None = None
        self.field: Vec3 | None = None  # the Earth's field at the origin, NED, gauss
        self.aligned = False
        # nominal state as plain floats (the hot loop is scalar); p, v, bg, ba read as arrays
        self._p = [0.0, 0.0, 0.0]
        self._v = [0.0, 0.0, 0.0]
        self.q = (1.0, 0.0, 0.0, 0.0)
        self._Rq, self._R = None, None  # the attitude _rot() last converted, and its R
        self._bg = [0.0, 0.0, 0.0]
        self._ba = [0.0, 0.0, 0.0]
        self.b_baro = 0.0  # m, down: baro height = p_z + b_baro
        self._P = np.zeros((N, N))
        # the covariance prediction not made yet: [R at its start, sum w dt (3), sum f dt (3), dt, samples, samples due]
        self._pending: list[Any] | None = None
        self.t_imu: float | None = None
        self.omega = (0.0, 0.0, 0.0)
        self._acc_sum = np.zeros(3)
        self._mag_sum = np.zeros(3)
        self._n_align = 0
        self._baro_origin: float | None = None
        self._baro_sum, self._baro_n, self._t_baro_fused = 0.0, 0, -math.inf
        self._mag_acc, self._mag_n, self._t_mag_fused = [0.0, 0.0, 0.0], 0, -math.inf
        self._F = np.eye(N)
        self._F_flat = self._F.ravel()
        c = self.cfg
        # process noise per second (the diagonal of Q is this times dt), from the configuration given
        self._Q_rate = np.array(
            [0.0] * 3
            + [c.accel_noise**2] * 3
            + [c.gyro_noise**2] * 3
            + [c.gyro_bias_rw**2] * 3
            + [c.accel_bias_rw**2] * 3
            + [c.baro_bias_rw**2]
        )
        self.t_gps_fused = -math.inf
        self.t_gps_rejected_since: float | None = None
        self.t_sensor = {"imu": -math.inf, "mag": -math.inf, "baro": -math.inf, "gps": -math.inf}
        self.rejected = {"gps_pos": 0, "gps_vel": 0, "baro": 0, "mag": 0, "imu": 0}
        self.test_ratio = {"gps_pos": 0.0, "gps_vel": 0.0, "baro": 0.0, "mag": 0.0}
        self.innovation = {}  # the last innovation by aiding source (the flight log's estimator_innovations)
        self.fused = {"gps_pos": 0, "gps_vel": 0, "baro": 0, "mag": 0}
        self.resets = 0
        self._baro_ref = self.cfg.height_reference == HGT_REF_BARO

    def __setstate__(self, state: dict) -> None:
        """A copy (copy.deepcopy, pickle) writes F through a view of its own F: copied as an array of
        its own, ``_F_flat`` would leave the copy's F stale and its covariance would drift from the original's."""
        self.__dict__.update(state)
        self._F_flat = self._F.ravel()

    @property
    def P(self) -> np.ndarray:
        """The error-state covariance, with any prediction still pending made first."""
        if self._pending is not None:
            self._propagate()
        return self._P

    @P.setter
    def P(self, value: np.ndarray) -> None:
        self._pending = None
        self._P = value

    def flush(self) -> None:
        """Make the pending covariance prediction once it spans the filter period (``predict_period``).
        The autopilot calls it after it has answered the HIL_SENSOR, so the 16x16 product is off the
        lockstep's critical path; reading ``P`` or any update makes it anyway, over the samples so far."""
        pend = self._pending
        if pend is not None and pend[8] >= pend[9]:
            self._propagate()

    def _rot(self):
        """R of the attitude ``q``, converted once per attitude: the prediction, the estimate and
        the magnetometer each need it, mostly for the same q."""
        q = self.q
        if q is not self._Rq:
            self._Rq, self._R = q, quat_to_rot(q)
        return self._R

    # nominal state, read as arrays (tests, tools); the filter keeps floats
    p = property(lambda self: np.array(self._p), lambda self, x: setattr(self, "_p", [float(c) for c in x]))
    v = property(lambda self: np.array(self._v), lambda self, x: setattr(self, "_v", [float(c) for c in x]))
    bg = property(lambda self: np.array(self._bg), lambda self, x: setattr(self, "_bg", [float(c) for c in x]))
    ba = property(lambda self: np.array(self._ba), lambda self, x: setattr(self, "_ba", [float(c) for c in x]))

    # ------------------------------------------------------------- alignment
    def _align(self) -> None:
        """Roll and pitch from the mean specific force, yaw from the mean field."""
        f = self._acc_sum / self._n_align
        m = self._mag_sum / self._n_align
        roll = math.atan2(-f[1], -f[2])
        pitch = math.atan2(f[0], math.hypot(f[1], f[2]))
        # field in the level frame (undo roll and pitch), heading from its horizontal part
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        mx = m[0] * cp + m[1] * sr * sp + m[2] * cr * sp
        my = m[1] * cr - m[2] * sr
        ref = cast(Vec3, self.field)  # _align runs once the field at the origin is known
        yaw = math.atan2(-my, mx) + math.atan2(ref[1], ref[0])  # + declination
        cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
        c1, s1 = math.cos(pitch / 2), math.sin(pitch / 2)
        c0, s0 = math.cos(roll / 2), math.sin(roll / 2)
        self.q = (
            c0 * c1 * cy + s0 * s1 * sy,
            s0 * c1 * cy - c0 * s1 * sy,
            c0 * s1 * cy + s0 * c1 * sy,
            c0 * c1 * sy - s0 * s1 * cy,
        )
        P = np.zeros((N, N))
        P[0:3, 0:3] = np.eye(3) * 100.0
        P[3:6, 3:6] = np.eye(3) * 1.0
        P[6:9, 6:9] = np.diag([0.02, 0.02, 0.1]) ** 2 * 25.0
        P[9:12, 9:12] = np.eye(3) * self.cfg.gyro_bias_init**2
        P[12:15, 12:15] = np.eye(3) * self.cfg.accel_bias_init**2
        P[15, 15] = max(self.cfg.gps_pos_noise_v, self.cfg.baro_noise) ** 2  # the baro's offset from the GPS height
        self.P = P
        self.aligned = True

    def initialize(self, t: float, q, velocity, lat: float, lon: float, alt: float) -> None:
        """Start aligned at a known state (a simulation study's "initialised from truth"),
        the local origin at (lat, lon, alt)."""
        self._set_origin((lat, lon, alt))
        self._n_align = 1
        self._acc_sum = np.array([0.0, 0.0, -G])
        self._mag_sum = np.array(self.field)
        self._align()
        self.q = _normalised(tuple(q))
        self.p, self.v = (0.0, 0.0, 0.0), velocity
        self._set_position_covariance()
        self.P[6:9, 6:9] = np.eye(3) * math.radians(1.0) ** 2
        self.t_gps_fused = self.t_imu = t

    def _set_origin(self, origin) -> None:
        """The local NED origin, and the Earth's field there (the world model's, unless configured)."""
        self.origin = cast(Vec3, tuple(origin))  # (lat, lon, alt)
        self._frame = LocalFrame(self.origin)
        f = self.cfg.mag_field_ned
        self.field = cast(Vec3, tuple(f)) if f is not None else magnetic_field_ned(*self.origin)

    def _set_position_covariance(self, sh: float | None = None, sv: float | None = None) -> None:
        c = self.cfg
        sh = max(c.gps_pos_noise_h, sh or 0.0)
        sv = max(c.gps_pos_noise_v, sv or 0.0)
        self.P[0:6, 0:6] = np.diag([sh * sh, sh * sh, sv * sv] + [c.gps_vel_noise**2] * 3)

    # ------------------------------------------------------------ prediction
    def update_imu(self, t, accel, gyro):
        a0, a1, a2 = accel
        g0, g1, g2 = gyro
        # (finite, so max(abs(...)) > limit is "one outside [-limit, limit]", without six calls)
        if (
            not math.isfinite(a0 + a1 + a2 + g0 + g1 + g2)
            or not (-240.0 <= a0 <= 240.0 and -240.0 <= a1 <= 240.0 and -240.0 <= a2 <= 240.0)
            or not (-35.0 <= g0 <= 35.0 and -35.0 <= g1 <= 35.0 and -35.0 <= g2 <= 35.0)
        ):
            self.rejected["imu"] += 1  # beyond any real IMU's range (BMI088: 24 g, 2000 deg/s): a bad sample, skip it
            return
        self.t_sensor["imu"] = t
        if not self.aligned:
            self._acc_sum += accel
            self._n_align += 1
            self.t_imu = t
            if self._n_align >= 50 and np.any(self._mag_sum) and self.field is not None:  # field: at the origin
                self._align()
            return
        dt = t - self.t_imu if self.t_imu is not None else 0.0
        self.t_imu = t
        if not (0.0 < dt < 0.1):
            return
        self._predict(accel, gyro, dt)

    def _predict(self, a, w, dt: float) -> None:
        """Strapdown step now; the sample into the pending covariance prediction, made (scalars
        except the one 16x16 product) once per filter period (:meth:`flush`) or when P is next
        needed: the nominal state the controller flies on is current at once, the covariance only
        matters to the next update."""
        bg, ba, p, v = self._bg, self._ba, self._p, self._v
        ox, oy, oz = w[0] - bg[0], w[1] - bg[1], w[2] - bg[2]
        fx, fy, fz = a[0] - ba[0], a[1] - ba[1], a[2] - ba[2]
        R = self._rot()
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
        pend = self._pending
        if pend is None:  # F at the attitude the period started from, w and f summed over it; the period in
            # whole samples, the nearest (a tie up: 10 ms of 4 ms samples is 3, whatever dt's last bits)
            due = max(1, int(self.cfg.predict_period / dt + 0.5 + 1e-6))
            self._pending = [R, ox * dt, oy * dt, oz * dt, fx * dt, fy * dt, fz * dt, dt, 1, due]
        else:
            pend[1] += ox * dt
            pend[2] += oy * dt
            pend[3] += oz * dt
            pend[4] += fx * dt
            pend[5] += fy * dt
            pend[6] += fz * dt
            pend[7] += dt
            pend[8] += 1

    def _propagate(self) -> None:
        """``P <- F P F^T + Q`` over the pending samples: one step of their summed dt, with the mean
        w and f (their sums over dt: ``[w]x dt = [sum w dt]x``) and R at the first one's attitude."""
        ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22)), rx, ry, rz, fx, fy, fz, dt, _, _ = cast(
            list[Any], self._pending
        )  # P and flush call it only with one pending
        self._pending = None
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

    # --------------------------------------------------------------- updates
    def _fuse(self, kind: str, innovation, PHt: np.ndarray, S) -> bool:
        """Gate and fuse one update, given ``P H^T`` and ``S = H P H^T + R`` (H is sparse: the
        callers build both from blocks of P). Joseph's form, expanded for any gain K:
        ``(I - K H) P (I - K H)^T + K R K^T = P - K (P H^T)^T - (P H^T) K^T + K S K^T``."""
        scalar = PHt.ndim == 1
        if scalar:
            if not S > 0.0:
                return False
            nis = innovation * innovation / S
            dof = 1
        else:
            Sinv = _inv3(S)
            if Sinv is None:
                return False
            nis = float(innovation @ Sinv @ innovation)
            dof = 3
        if not math.isfinite(nis):
            return False
        self.test_ratio[kind] = nis / CHI2[dof]
        self.innovation[kind] = innovation
        if nis > CHI2[dof]:
            self.rejected[kind] += 1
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
        self.fused[kind] += 1
        return True

    def _inject(self, dx) -> None:
        p, v, bg, ba = self._p, self._v, self._bg, self._ba
        for i in range(3):
            p[i] += dx[i]
            v[i] += dx[3 + i]
            bg[i] += dx[9 + i]
            ba[i] += dx[12 + i]
        self.q = _normalised(_quat_mul(self.q, _quat_exp(dx[6:9])))
        self.b_baro += dx[15]

    def update_gps(self, t, lat, lon, alt, vel_ned, fix_type, eph=None, epv=None):
        if fix_type < 3 or not math.isfinite(lat + lon + alt + vel_ned[0] + vel_ned[1] + vel_ned[2]):
            return
        if not (-90.0 < lat < 90.0 and -180.0 <= lon <= 180.0 and -1000.0 < alt < 20000.0):
            return
        self.t_sensor["gps"] = t
        if self.origin is None:
            self._set_origin((lat, lon, alt))
        pos = np.array(self._frame.to_ned(lat, lon, alt))
        vel = np.array(vel_ned, dtype=float)
        if not self.aligned:
            return
        c = self.cfg
        if self.t_gps_fused == -math.inf:  # first fix: start at it
            self.p, self.v = pos, vel
            self._set_position_covariance(eph, epv)
            self.t_gps_fused = t
            return
        sh = max(c.gps_pos_noise_h, eph or 0.0)
        sv = max(c.gps_pos_noise_v, epv or 0.0)
        d = c.gps_delay
        P = self.P
        # position of a fix taken d ago: h = p - v d, H = [I, -d I, 0]
        PHt = P[:, 0:3] - d * P[:, 3:6]
        S = PHt[0:3] - d * PHt[3:6]
        pred = np.array(self._p) - d * np.array(self._v)
        if self._baro_ref:  # the GPS height is offset from the filter's (the baro's): h_z = p_z - d v_z + b
            PHt[:, 2] += P[:, 15]
            S = PHt[0:3] - d * PHt[3:6]
            S[2] += PHt[15]
            pred[2] += self.b_baro
        S[0, 0] += sh * sh
        S[1, 1] += sh * sh
        S[2, 2] += sv * sv
        ok_p = self._fuse("gps_pos", pos - pred, PHt, S)
        P = self.P
        PHt = P[:, 3:6].copy()
        S = PHt[3:6] + np.eye(3) * c.gps_vel_noise**2
        ok_v = self._fuse("gps_vel", vel - np.array(self._v), PHt, S)
        if ok_p or ok_v:
            self.t_gps_fused = t
            self.t_gps_rejected_since = None
        else:
            if self.t_gps_rejected_since is None:
                self.t_gps_rejected_since = t
            elif t - self.t_gps_rejected_since > c.reset_after:
                self._reset_to_gps(pos, vel, t, eph, epv)

    def _reset_to_gps(self, pos, vel, t, eph=None, epv=None) -> None:
        c = self.cfg
        self.p, self.v = pos + vel * c.gps_delay, vel
        if self._baro_ref:  # the filter's height is the baro's: the GPS height less its offset
            self._p[2] -= self.b_baro
        self.P[0:6, :] = 0.0
        self.P[:, 0:6] = 0.0
        self._set_position_covariance(eph, epv)
        self.t_gps_fused = t
        self.t_gps_rejected_since = None
        self.resets += 1

    def update_baro(self, t, pressure_hpa, altitude):
        """Barometric height. Each sample's innovation (against the state at its time) is
        averaged over ``baro_period`` and fused at that rate: white noise, so the mean of n has
        variance sigma^2 / n, and averaging innovations rather than readings adds no lag."""
        if not (math.isfinite(altitude) and math.isfinite(pressure_hpa) and 100.0 < pressure_hpa < 1200.0):
            return
        self.t_sensor["baro"] = t
        if not self.aligned or self.t_gps_fused == -math.inf:
            return
        if self._baro_origin is None:  # baro height offset: its altitude where the filter's baro height is
            self._baro_origin = altitude + self._p[2] + (0.0 if self._baro_ref else self.b_baro)  # p_z (+ b_baro)
        if self._baro_ref:  # the reference: no offset
            self._baro_sum += (self._baro_origin - altitude) - self._p[2]
        else:
            self._baro_sum += (self._baro_origin - altitude) - self._p[2] - self.b_baro
        self._baro_n += 1
        if t - self._t_baro_fused < self.cfg.baro_period - 1e-9:
            return
        n = self._baro_n
        innovation = self._baro_sum / n
        self._baro_sum, self._baro_n, self._t_baro_fused = 0.0, 0, t
        P = self.P
        if self._baro_ref:
            PHt = P[:, 2].copy()  # H = e_2
            S = float(PHt[2]) + self.cfg.baro_noise**2 / n
        else:
            PHt = P[:, 2] + P[:, 15]  # H = e_2 + e_15
            S = float(PHt[2] + PHt[15]) + self.cfg.baro_noise**2 / n
        self._fuse("baro", innovation, PHt, S)

    def baro_reset(self) -> None:
        """The baro's calibration changed (a step in its altitude): its zero is taken again at the next reading,
        where the filter's baro height is, so the step moves neither the height nor the offset state (as EKF2
        resets its baro bias on a new calibration_count); the readings averaged before it are dropped."""
        self._baro_origin = None
        self._baro_sum, self._baro_n = 0.0, 0

    def update_mag(self, t, mag):
        """The field vector against ``h = R^T m_NED``. Each sample's innovation ``mag - h``
        (h at that sample's attitude, so a turning vehicle adds no lag) is averaged over
        ``mag_period`` and fused at that rate with variance sigma^2 / n, H at the newest h."""
        m0, m1, m2 = mag
        if not math.isfinite(m0 + m1 + m2) or not (-4.0 <= m0 <= 4.0 and -4.0 <= m1 <= 4.0 and -4.0 <= m2 <= 4.0):
            return
        self.t_sensor["mag"] = t
        if not self.aligned:
            self._mag_sum += mag
            return
        m = self.field
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self._rot()
        hx = r00 * m[0] + r10 * m[1] + r20 * m[2]  # h = R^T m
        hy = r01 * m[0] + r11 * m[1] + r21 * m[2]
        hz = r02 * m[0] + r12 * m[1] + r22 * m[2]
        acc = self._mag_acc
        acc[0] += mag[0] - hx
        acc[1] += mag[1] - hy
        acc[2] += mag[2] - hz
        self._mag_n += 1
        if t - self._t_mag_fused < self.cfg.mag_period - 1e-9:
            return
        n = self._mag_n
        innovation = np.array((acc[0] / n, acc[1] / n, acc[2] / n))
        self._mag_acc, self._mag_n, self._t_mag_fused = [0.0, 0.0, 0.0], 0, t
        Hs = np.array(((0.0, -hz, hy), (hz, 0.0, -hx), (-hy, hx, 0.0)))  # H[:, 6:9] = [h]x
        PHt = self.P[:, 6:9] @ Hs.T
        S = Hs @ PHt[6:9]
        r = self.cfg.mag_noise**2 / n
        S[0, 0] += r
        S[1, 1] += r
        S[2, 2] += r
        self._fuse("mag", innovation, PHt, S)

    def update_ground_truth(self, *args) -> None:
        pass  # the EKF does not look at the simulator's truth

    # --------------------------------------------------------------- outputs
    def position_valid(self, t: float) -> bool:
        return self.aligned and t - self.t_gps_fused <= self.cfg.no_aid_timeout

    def estimate(self, t):
        if not self.aligned or self.origin is None or self.t_gps_fused == -math.inf:
            return None
        if t - self.t_sensor["imu"] > 0.5:
            return None
        return Estimate(
            t,
            tuple(self._p),
            tuple(self._v),
            self._rot(),
            self.q,
            self.omega,
            horizontal_valid=self.position_valid(t),
            to_geodetic=self._frame.to_geodetic,
        )

    def health(self, t):
        ok = {k: t - v <= 0.5 for k, v in self.t_sensor.items()}
        ok["gps"] = t - self.t_sensor["gps"] <= 1.0
        pos = self.position_valid(t)
        return EstimatorHealth(
            self.aligned,
            self.aligned and pos,
            pos,
            pos and self.origin is not None,
            ok["imu"],
            ok["imu"],
            ok["mag"],
            ok["baro"],
            ok["gps"],
        )

    def std(self) -> np.ndarray:
        """1-sigma of the error state (m, m/s, rad, rad/s, m/s^2, m)."""
        return np.sqrt(np.clip(np.diag(self.P), 0.0, None))
