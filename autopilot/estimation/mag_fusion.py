"""Magnetometer fusion (PX4's EKF2 mag_control, its 3-axis fusion): heading, and tilt, from the field.

The measured field against the Earth's at the origin, rotated into the body: ``h = R^T m_NED``, ``H_theta
= [h]x`` (the attitude error in the body frame). Each sample's innovation ``mag - h`` (h at that sample's
attitude, so a turning vehicle adds no lag) is averaged over ``mag_period`` and fused at that rate with
variance sigma^2 / n, H at the newest h. Before alignment the samples go into the mean field the heading
is aligned on (``ekf_alignment.py``).
"""

from __future__ import annotations

import math
from typing import cast

import numpy as np

from trisitl_foundation.rotations import Vec3

from autopilot.estimation.ekf_core import AidSource, EkfCore


class MagControl:
    """The magnetometer's fusion state: the innovations summed since the last fusion, its aid source."""

    def __init__(self, core: EkfCore):
        self.core, self.cfg = core, core.cfg
        self.aid = AidSource("mag", 3)
        self.t_sample = -math.inf  # the last valid sample
        self._acc, self._n, self._t_fused = [0.0, 0.0, 0.0], 0, -math.inf

    def update(self, t, mag) -> None:
        m0, m1, m2 = mag
        if not math.isfinite(m0 + m1 + m2) or not (-4.0 <= m0 <= 4.0 and -4.0 <= m1 <= 4.0 and -4.0 <= m2 <= 4.0):
            return
        self.t_sample = t
        core = self.core
        if not core.aligned:
            core.alignment.add_mag(mag)
            return
        m = cast(Vec3, core.field)  # aligned: the origin, and the field there, are known
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = core.rot()
        hx = r00 * m[0] + r10 * m[1] + r20 * m[2]  # h = R^T m
        hy = r01 * m[0] + r11 * m[1] + r21 * m[2]
        hz = r02 * m[0] + r12 * m[1] + r22 * m[2]
        acc = self._acc
        acc[0] += mag[0] - hx
        acc[1] += mag[1] - hy
        acc[2] += mag[2] - hz
        self._n += 1
        if t - self._t_fused < self.cfg.mag_period - 1e-9:
            return
        n = self._n
        innovation = np.array((acc[0] / n, acc[1] / n, acc[2] / n))
        self._acc, self._n, self._t_fused = [0.0, 0.0, 0.0], 0, t
        Hs = np.array(((0.0, -hz, hy), (hz, 0.0, -hx), (-hy, hx, 0.0)))  # H[:, 6:9] = [h]x
        PHt = core.P[:, 6:9] @ Hs.T
        S = Hs @ PHt[6:9]
        r = self.cfg.mag_noise**2 / n
        S[0, 0] += r
        S[1, 1] += r
        S[2, 2] += r
        core.fuse(self.aid, innovation, PHt, S)
