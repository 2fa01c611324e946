"""The EKF's alignment at rest (PX4's EKF2 initialiseFilter): the attitude from the mean specific force
and the mean magnetic field of the samples before the filter starts (``ekf_core.py`` starts it once there
are 50 IMU samples, the magnetometer has been seen and the field at the origin is known)."""

from __future__ import annotations

import math

import numpy as np

from trisitl_foundation.rotations import Vec3

ALIGN_SAMPLES = 50  # IMU samples averaged before the filter starts


def level_attitude(f, m, field: Vec3) -> tuple[float, float, float, float]:
    """The attitude of a vehicle at rest: roll and pitch from its specific force ``f`` (body, m/s^2), yaw from
    the field ``m`` it measures (body), tilt-compensated, plus the declination of the Earth's ``field`` (NED)."""
    roll = math.atan2(-f[1], -f[2])
    pitch = math.atan2(f[0], math.hypot(f[1], f[2]))
    # field in the level frame (undo roll and pitch), heading from its horizontal part
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    mx = m[0] * cp + m[1] * sr * sp + m[2] * cr * sp
    my = m[1] * cr - m[2] * sr
    yaw = math.atan2(-my, mx) + math.atan2(field[1], field[0])  # + declination
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    c1, s1 = math.cos(pitch / 2), math.sin(pitch / 2)
    c0, s0 = math.cos(roll / 2), math.sin(roll / 2)
    return (
        c0 * c1 * cy + s0 * s1 * sy,
        s0 * c1 * cy - c0 * s1 * sy,
        c0 * s1 * cy + s0 * c1 * sy,
        c0 * c1 * sy - s0 * s1 * cy,
    )


class Alignment:
    """The sums of the specific force and of the field measured at rest, before alignment."""

    def __init__(self):
        self.acc_sum = np.zeros(3)
        self.mag_sum = np.zeros(3)
        self.n = 0  # IMU samples

    def add_accel(self, accel) -> None:
        self.acc_sum += accel
        self.n += 1

    def add_mag(self, mag) -> None:
        self.mag_sum += mag

    def ready(self) -> bool:
        """Enough IMU samples, and a field seen."""
        return self.n >= ALIGN_SAMPLES and bool(np.any(self.mag_sum))

    def attitude(self, field: Vec3) -> tuple[float, float, float, float]:
        """The attitude of the means, ``field`` the Earth's at the origin (NED). (The field's sum is divided by
        the count of IMU samples too: only its direction counts.)"""
        return level_attitude(self.acc_sum / self.n, self.mag_sum / self.n, field)
