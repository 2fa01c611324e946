"""The world model both sides share, as a real autopilot shares it with the
real world through its tables: the Earth's magnetic field.

The field is the World Magnetic Model (WMM2025, through pygeomag) at the
place asked for, evaluated at one fixed date, ``WMM_EPOCH`` (2026.0), so
that a run does not depend on the day it is made. The plant evaluates it at
its home, the EKF at its origin (its first GPS fix): for a flight of a few
kilometres the difference is far below the magnetometer's noise. At PX4's
default home (47.397742 N, 8.545594 E, 488 m): 48364 nT, declination
3.55 deg, inclination 63.52 deg.
"""

from __future__ import annotations

from functools import lru_cache

from trisitl_foundation.hil import DEFAULT_HOME

WMM_EPOCH = 2026.0  # decimal year (WMM2025 is valid 2025.0-2030.0)


@lru_cache(maxsize=1)
def _model():
    from pygeomag import GeoMag

    return GeoMag(coefficients_file="wmm/WMM_2025.COF")


@lru_cache(maxsize=1024)
def magnetic_field_ned(lat: float, lon: float, alt: float, year: float = WMM_EPOCH) -> tuple[float, float, float]:
    """The main field (north, east, down), gauss, at ``lat``/``lon`` (deg) and ``alt`` (m above
    the WGS-84 ellipsoid; the model's height, the difference from AMSL is negligible here)."""
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 360.0 and -1000.0 < alt < 600000.0):
        raise ValueError(f"no magnetic field for lat {lat}, lon {lon}, alt {alt} m")
    r = _model().calculate(glat=float(lat), glon=float(lon), alt=float(alt) / 1000.0, time=float(year))
    return (r.x * 1e-5, r.y * 1e-5, r.z * 1e-5)  # nT -> gauss


MAG_FIELD_ZURICH_NED = magnetic_field_ned(*DEFAULT_HOME)  # (0.21523, 0.01334, 0.43290) gauss
