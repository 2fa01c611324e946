"""The International Standard Atmosphere (ICAO Doc 7488): pressure, temperature and pressure altitude;
shared by the plant (its barometer model) and the autopilot (its barometer calibration, as PX4's
lib/atmosphere getAltitudeFromPressure with the standard sea-level pressure)."""

from __future__ import annotations

import math

# International Standard Atmosphere (ICAO Doc 7488), troposphere and the
# isothermal layer above it. The altitude is used as geopotential altitude
# (0.04 m apart at 500 m), so the usual inversion gives back the true altitude.
ISA_P0 = 101325.0  # Pa
ISA_T0 = 288.15  # K
ISA_LAPSE = 0.0065  # K/m
ISA_G0 = 9.80665  # m/s^2
ISA_R = 287.05287  # J/(kg K), specific gas constant of dry air
_ISA_N = ISA_G0 / (ISA_R * ISA_LAPSE)  # 5.2559
_H11 = 11000.0
_T11 = ISA_T0 - ISA_LAPSE * _H11
_P11 = ISA_P0 * (_T11 / ISA_T0) ** _ISA_N


def isa_pressure(alt: float) -> float:
    """Static pressure (Pa) at altitude ``alt`` (m)."""
    if alt <= _H11:
        return ISA_P0 * (1.0 - ISA_LAPSE * alt / ISA_T0) ** _ISA_N
    return _P11 * math.exp(-ISA_G0 * (alt - _H11) / (ISA_R * _T11))


def isa_temperature(alt: float) -> float:
    """Static temperature (K) at altitude ``alt`` (m)."""
    return ISA_T0 - ISA_LAPSE * min(alt, _H11)


def isa_altitude(pressure: float) -> float:
    """Pressure altitude (m) of a static pressure (Pa): the inverse of :func:`isa_pressure`."""
    if pressure >= _P11:
        return ISA_T0 / ISA_LAPSE * (1.0 - (pressure / ISA_P0) ** (1.0 / _ISA_N))
    return _H11 - ISA_R * _T11 / ISA_G0 * math.log(pressure / _P11)
