"""NED <-> geodetic (WGS-84) around a home point; shared by plant and autopilot.

The local frame is the NED tangent plane at ``home = (lat deg, lon deg, alt
m)``. ``alt`` is used as the ellipsoidal height: the geoid separation (about
48 m at PX4's Zurich home) is ignored on both sides of the wire, so "AMSL"
altitudes in MAVLink messages and ``home`` agree with each other.

pymap3d supplies the ellipsoid and the home point's ECEF position; the
per-call conversions are the same exact ECEF equations written with scalar
``math``, because ``pymap3d.ned2geodetic`` costs about 90 us per call here
(numpy on scalars) and the plant needs one per 250 Hz step. They are not a
linearisation: a first-order tangent-plane model is already 8 cm off 1 km
from home (Earth curvature, ``d^2 / 2R``), far outside the 1 mm goal. Tests
check these functions against pymap3d (``tests/test_plant_bridge.py``).
"""

from __future__ import annotations

import math
from functools import lru_cache

import pymap3d

Home = tuple[float, float, float]

_WGS84 = pymap3d.Ellipsoid.from_name("wgs84")
_A = float(_WGS84.semimajor_axis)
_B = float(_WGS84.semiminor_axis)
_E2 = 1.0 - (_B / _A) ** 2  # first eccentricity squared
_EP2 = (_A / _B) ** 2 - 1.0  # second eccentricity squared
_DEG = math.pi / 180.0


class LocalFrame:
    """The NED tangent plane at one home: rotation and origin computed once."""

    __slots__ = ("home", "_x0", "_y0", "_z0", "_r")

    def __init__(self, home: Home):
        lat, lon, alt = (float(v) for v in home)
        if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)) or abs(lat) >= 90.0:
            raise ValueError(f"home must be finite with |lat| < 90, got {home!r}")
        self.home = (lat, lon, alt)
        x0, y0, z0 = pymap3d.geodetic2ecef(lat, lon, alt, _WGS84)
        self._x0, self._y0, self._z0 = float(x0), float(y0), float(z0)
        sp, cp = math.sin(lat * _DEG), math.cos(lat * _DEG)
        sl, cl = math.sin(lon * _DEG), math.cos(lon * _DEG)
        # rows: ECEF components of the north, east and down unit vectors
        self._r = (-sp * cl, -sp * sl, cp, -sl, cl, -cp * cl, -cp * sl, -sp)

    def to_geodetic(self, n: float, e: float, d: float) -> tuple[float, float, float]:
        """NED metres -> (lat deg, lon deg, alt m)."""
        nx, ny, nz, ex, ey, dx, dy, dz = self._r
        x = self._x0 + nx * n + ex * e + dx * d
        y = self._y0 + ny * n + ey * e + dy * d
        z = self._z0 + nz * n + dz * d
        p = math.hypot(x, y)
        # Bowring's iteration, twice: below 1e-12 rad near the Earth's surface
        a, b, e2 = _A, _B, _E2
        t = math.atan2(a * z, b * p)
        sb, cb = math.sin(t), math.cos(t)
        lat = math.atan2(z + _EP2 * b * sb * sb * sb, p - e2 * a * cb * cb * cb)
        t = math.atan2(b * math.sin(lat), a * math.cos(lat))
        sb, cb = math.sin(t), math.cos(t)
        lat = math.atan2(z + _EP2 * b * sb * sb * sb, p - e2 * a * cb * cb * cb)
        sp, cp = math.sin(lat), math.cos(lat)
        alt = p * cp + z * sp - a * math.sqrt(1.0 - e2 * sp * sp)
        return lat / _DEG, math.atan2(y, x) / _DEG, alt

    def to_ned(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m) -> NED metres."""
        sp, cp = math.sin(lat * _DEG), math.cos(lat * _DEG)
        sl, cl = math.sin(lon * _DEG), math.cos(lon * _DEG)
        N = _A / math.sqrt(1.0 - _E2 * sp * sp)
        dx = (N + alt) * cp * cl - self._x0
        dy = (N + alt) * cp * sl - self._y0
        dz = (N * (1.0 - _E2) + alt) * sp - self._z0
        nx, ny, nz, ex, ey, ddx, ddy, ddz = self._r
        return (nx * dx + ny * dy + nz * dz, ex * dx + ey * dy, ddx * dx + ddy * dy + ddz * dz)


@lru_cache(maxsize=64)
def local_frame(home: Home) -> LocalFrame:
    """Cached frame per home, so the module functions cost no set-up per call."""
    return LocalFrame(home)


def ned_to_geodetic(home: Home, n: float, e: float, d: float) -> tuple[float, float, float]:
    return local_frame(tuple(home)).to_geodetic(n, e, d)


def geodetic_to_ned(home: Home, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
    return local_frame(tuple(home)).to_ned(lat, lon, alt)
