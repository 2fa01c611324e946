"""The barometer's offset calibrated against the GNSS altitude, as PX4's sensors module does it (pure).

PX4 (src/modules/sensors/vehicle_air_data/VehicleAirData.cpp, ``BaroGNSSAltitudeOffset``, pull
requests 24859 and 26883; docs/en/sensor/barometer.md): with SENS_BAR_AUTOCAL's bit 0 set (the
default), once per start, on the ground, with a 3D GNSS fix whose vertical accuracy (epv) is 8 m or
better, the difference between the barometer's pressure altitude and the GNSS altitude (AMSL) is
low-pass filtered over a 2 s window; once it has held within 4 m of the filtered value for that
window, the pressure offset that puts the baro's altitude on the GNSS altitude (PX4 bisects to 0.1 m)
is added to CAL_BAROx_OFF and saved. The sensors module corrects every pressure by it (pressure -
offset) before the EKF; the changed calibration makes EKF2 reset its baro bias (EKF2.cpp
UpdateBaroSample: calibration_count changed), so the height estimate does not step. SENS_BAR_AUTOCAL
stays as it is (it is an enable, not a request): the next start calibrates again, from the stored
offset. Any bad fix restarts the window.

Here the exact inverse of the standard atmosphere gives the offset (no bisection), and the flight
stack tells its estimator to reset its baro offset when the calibration changes (``Estimator.baro_reset``).
"""

from __future__ import annotations

import math

from trisitl_foundation.atmosphere import isa_altitude, isa_pressure

AUTOCAL_GNSS = 1  # SENS_BAR_AUTOCAL bit 0: the offset against the GNSS altitude
EPV_MAX = 8.0  # m: PX4's kEpvReq
WINDOW = 2.0  # s: PX4's kLpfWindow, the filter's time constant and the time the difference must hold
TOLERANCE = 4.0  # m: PX4's kDeltaOffsetTolerance
OFFSET_PARAM = "CAL_BARO0_OFF"


class BaroCalibration:
    """The barometer correction (CAL_BARO0_OFF) and its one calibration per start against the GNSS."""

    def __init__(self, params):
        self.params = params
        self.done = False  # calibrated in this run
        self.pressure: float | None = None  # Pa: the last raw reading
        self._t_first: float | None = None  # s: the start of the window of good fixes
        self._lpf = 0.0  # m: the filtered baro - GNSS altitude difference
        self._t_last = 0.0

    @property
    def offset(self) -> float:
        return self.params[OFFSET_PARAM]

    def correct(self, pressure_hpa: float) -> tuple[float, float]:
        """(corrected pressure hPa, its pressure altitude m) of a raw reading; remembers the reading."""
        self.pressure = pressure_hpa * 100.0
        p = self.pressure - self.offset
        return p * 0.01, isa_altitude(p) if p > 1.0 else math.nan

    def gnss(self, t: float, alt_msl: float, epv: float | None, fix_type: int, on_ground: bool) -> float | None:
        """A GNSS fix: the new offset (Pa) when the calibration finishes with it, else None."""
        if self.done or self.pressure is None or not self.params.get_int("SENS_BAR_AUTOCAL") & AUTOCAL_GNSS:
            return None
        if not on_ground or fix_type < 3 or epv is None or epv > EPV_MAX or not math.isfinite(alt_msl):
            self._t_first = None  # restart the window
            return None
        p = self.pressure - self.offset
        delta = isa_altitude(p) - alt_msl  # m: the baro reads this much above the GNSS
        if self._t_first is None:
            self._t_first, self._t_last, self._lpf = t, t, delta
            return None
        dt = max(0.0, t - self._t_last)
        self._t_last = t
        self._lpf += dt / (WINDOW + dt) * (delta - self._lpf)
        if abs(delta - self._lpf) > TOLERANCE:
            self._t_first, self._lpf = t, delta  # not steady: a new window from here
            return None
        if t - self._t_first < WINDOW:
            return None
        # the pressure whose altitude is the baro's less the filtered difference: the offset that puts it there
        added = p - isa_pressure(isa_altitude(p) - self._lpf)
        offset = self.params.set(OFFSET_PARAM, min(max(self.offset + added, -1e4), 1e4))
        self.done = True
        return offset
