"""The height reference (PX4's EKF2_HGT_REF, its height_control): the sensor the filter's height follows.

The error state's last entry, ``b_baro``, is the offset between the barometer's height and the GPS's
(down, m); the reference decides whose offset it is:

- 1, GPS (the default): the filter's height is the GPS's; the barometer reads ``p_z + b_baro`` (its zero
  is set from a noisy first GPS height, and it drifts with the weather: GPS heights make the offset
  observable).
- 0, the barometer (PX4's "baro" height mode): the filter's height follows the baro, fused against
  ``p_z``; the same state is the GPS height's offset, a GPS position fix reading ``p_z - d v_z + b_baro``.

PX4's 2 (range) and 3 (vision) have no sensor here; any value but 0 is the GPS. The aiding sources ask
:attr:`HeightReference.baro` where their height observations differ (``gps_fusion.py``,
``baro_fusion.py``); the parts of those observations that the reference changes are here.
"""

from __future__ import annotations

import numpy as np

from autopilot.estimation.ekf_core import EkfCore

HGT_REF_BARO, HGT_REF_GPS = 0, 1  # EkfConfig.height_reference: PX4's EKF2_HGT_REF values


class HeightReference:
    """Which sensor's height is the filter's, read at start (``EkfConfig.height_reference``)."""

    def __init__(self, core: EkfCore, reference: int):
        self.core = core
        self.reference = reference
        self.baro = reference == HGT_REF_BARO  # the baro the reference: b_baro is the GPS height's offset

    def offset_gps_position(self, P: np.ndarray, PHt: np.ndarray, pred: np.ndarray, d: float) -> np.ndarray:
        """A GPS position fix with the baro the reference: its height reads ``p_z - d v_z + b_baro``, so H's
        height row gains ``e_15`` (P H^T's column 2 adds P's column 15, S's row 2 P H^T's row 15) and the
        prediction ``b_baro``. ``PHt`` and ``pred`` in place; returns ``S = H P H^T`` (no noise yet)."""
        PHt[:, 2] += P[:, 15]
        S = PHt[0:3] - d * PHt[3:6]
        S[2] += PHt[15]
        pred[2] += self.core.b_baro
        return S

    def reset_height_to_gps(self) -> None:
        """After position was reset to a GPS fix: with the baro the reference, the filter's height is the
        GPS height less its offset."""
        if self.baro:
            self.core.pos[2] -= self.core.b_baro

    def baro_observation(self, P: np.ndarray) -> tuple[np.ndarray, float]:
        """The barometer's height ``h = p_z`` (the reference; ``H = e_2``) or ``p_z + b_baro`` (``H = e_2 +
        e_15``): ``P H^T`` and ``H P H^T``."""
        if self.baro:
            PHt = P[:, 2].copy()
            return PHt, float(PHt[2])
        PHt = P[:, 2] + P[:, 15]
        return PHt, float(PHt[2] + PHt[15])
