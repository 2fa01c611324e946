"""GPS position and velocity fusion (PX4's EKF2 gps_control: controlGpsFusion, its reset on a rejected GPS).

A fix is delayed by ``gps_delay`` (the receiver's latency): the prediction of a position taken
``gps_delay`` ago is ``p - v gps_delay`` (``H = [I, -d I, 0]``), with the height's offset when the baro is
the height reference (``height_reference.py``); its noise is the fix's eph / epv or the floor, whichever
is larger. Velocity is fused against ``v`` (``H = [0, I, 0]``). The first fix puts the filter there (and
sets the local origin, the one before alignment); when every fix is rejected for ``reset_after`` s in a
row (a jump, a diverged filter), position and velocity are reset to GPS.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.estimation.ekf_core import AidSource, EkfCore
from autopilot.estimation.height_reference import HeightReference


class GpsControl:
    """The GPS's fusion state: its two aid sources (position, velocity), when it was last rejected since,
    the resets it made."""

    def __init__(self, core: EkfCore, height: HeightReference):
        self.core, self.height, self.cfg = core, height, core.cfg
        self.pos = AidSource("gps_pos", 3)
        self.vel = AidSource("gps_vel", 3)
        self.t_sample = -math.inf  # the last valid fix
        self.t_rejected_since: float | None = None  # every fix rejected since then
        self.resets = 0

    def update(self, t, lat, lon, alt, vel_ned, fix_type, eph=None, epv=None) -> None:
        if fix_type < 3 or not math.isfinite(lat + lon + alt + vel_ned[0] + vel_ned[1] + vel_ned[2]):
            return
        if not (-90.0 < lat < 90.0 and -180.0 <= lon <= 180.0 and -1000.0 < alt < 20000.0):
            return
        self.t_sample = t
        core = self.core
        if core.origin is None:
            core.set_origin((lat, lon, alt))
        pos = np.array(core.frame.to_ned(lat, lon, alt))  # type: ignore[union-attr]  # (the origin is set)
        vel = np.array(vel_ned, dtype=float)
        if not core.aligned:
            return
        c = self.cfg
        if core.t_pos_aided == -math.inf:  # first fix: start at it
            core.set_position_velocity(pos, vel)
            core.set_position_covariance(eph, epv)
            core.t_pos_aided = t
            return
        sh = max(c.gps_pos_noise_h, eph or 0.0)
        sv = max(c.gps_pos_noise_v, epv or 0.0)
        d = c.gps_delay
        P = core.P
        # position of a fix taken d ago: h = p - v d, H = [I, -d I, 0]
        PHt = P[:, 0:3] - d * P[:, 3:6]
        pred = np.array(core.pos) - d * np.array(core.vel)
        if self.height.baro:  # the GPS height is offset from the filter's (the baro's): h_z = p_z - d v_z + b
            S = self.height.offset_gps_position(P, PHt, pred, d)
        else:
            S = PHt[0:3] - d * PHt[3:6]
        S[0, 0] += sh * sh
        S[1, 1] += sh * sh
        S[2, 2] += sv * sv
        ok_p = core.fuse(self.pos, pos - pred, PHt, S)
        P = core.P
        PHt = P[:, 3:6].copy()
        S = PHt[3:6] + np.eye(3) * c.gps_vel_noise**2
        ok_v = core.fuse(self.vel, vel - np.array(core.vel), PHt, S)
        if ok_p or ok_v:
            core.t_pos_aided = t
            self.t_rejected_since = None
        else:
            if self.t_rejected_since is None:
                self.t_rejected_since = t
            elif t - self.t_rejected_since > c.reset_after:
                self._reset_to_gps(pos, vel, t, eph, epv)

    def _reset_to_gps(self, pos, vel, t, eph=None, epv=None) -> None:
        """Position (the fix's, brought forward by the delay) and velocity reset to the fix."""
        self.core.reset_position_velocity(pos + vel * self.cfg.gps_delay, vel, eph, epv)
        self.height.reset_height_to_gps()
        self.core.t_pos_aided = t
        self.t_rejected_since = None
        self.resets += 1
