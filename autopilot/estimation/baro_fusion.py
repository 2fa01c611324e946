"""Barometric height fusion (PX4's EKF2 baro_height_control).

The baro's zero is taken at its first reading after the first GPS fix, where the filter's baro height is
then (``p_z``, plus ``b_baro`` unless the baro is the height reference: ``height_reference.py``); again
after a calibration change (:meth:`BaroHeightControl.reset`). Each sample's innovation, against the state
at its time, is averaged over ``baro_period`` and fused at that rate: white noise, so the mean of n has
variance sigma^2 / n, and averaging innovations rather than readings adds no lag.
"""

from __future__ import annotations

import math

from autopilot.estimation.ekf_core import AidSource, EkfCore
from autopilot.estimation.height_reference import HeightReference


class BaroHeightControl:
    """The barometer's fusion state: its zero, the innovations averaged since the last fusion, its aid source."""

    def __init__(self, core: EkfCore, height: HeightReference):
        self.core, self.height, self.cfg = core, height, core.cfg
        self.aid = AidSource("baro", 1)
        self.t_sample = -math.inf  # the last valid reading
        self._origin: float | None = None  # m: the baro altitude where the filter's baro height is 0
        self._sum, self._n, self._t_fused = 0.0, 0, -math.inf

    def update(self, t, pressure_hpa, altitude) -> None:
        if not (math.isfinite(altitude) and math.isfinite(pressure_hpa) and 100.0 < pressure_hpa < 1200.0):
            return
        self.t_sample = t
        core = self.core
        if not core.aligned or core.t_pos_aided == -math.inf:
            return
        baro_ref = self.height.baro
        if self._origin is None:  # baro height offset: its altitude where the filter's baro height is
            self._origin = altitude + core.pos[2] + (0.0 if baro_ref else core.b_baro)  # p_z (+ b_baro)
        if baro_ref:  # the reference: no offset
            self._sum += (self._origin - altitude) - core.pos[2]
        else:
            self._sum += (self._origin - altitude) - core.pos[2] - core.b_baro
        self._n += 1
        if t - self._t_fused < self.cfg.baro_period - 1e-9:
            return
        n = self._n
        innovation = self._sum / n
        self._sum, self._n, self._t_fused = 0.0, 0, t
        PHt, HPHt = self.height.baro_observation(core.P)
        core.fuse(self.aid, innovation, PHt, HPHt + self.cfg.baro_noise**2 / n)

    def reset(self) -> None:
        """The baro's calibration changed (a step in its altitude): its zero is taken again at the next reading,
        where the filter's baro height is, so the step moves neither the height nor the offset state (as EKF2
        resets its baro bias on a new calibration_count); the readings averaged before it are dropped."""
        self._origin = None
        self._sum, self._n = 0.0, 0
