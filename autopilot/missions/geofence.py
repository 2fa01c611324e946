"""The geofence, pure geometry in local NED: where the vehicle may fly, how far inside it is, and
where it would stop (PX4's geofence, ``docs/safety.md``).

A :class:`Fence` is built from the stored fence items (``autopilot/missions/fence_rally.py``: inclusion
and exclusion polygons and circles, horizontal only, as PX4's) and the two limits around home,
GF_MAX_HOR_DIST (horizontal distance) and GF_MAX_VER_DIST (height above home), 0 disabling each.
A point is inside when it is within at least one inclusion zone (if there are any), outside
every exclusion zone and within both limits: PX4's rule.

:func:`predicted_position` is where the vehicle would come to rest if it braked now, the braking
distance of PX4's ``computeBrakingDistanceFromVelocity`` (``v (v / 2a + a / j)``: the jerk-limited
ramp to the deceleration limit, then the constant deceleration) with the limits Hold brakes
with (MPC_ACC_HOR / MPC_ACC_VERT, MPC_JERK_MAX). GF_PREDICT tests that point instead of the
position alone, so a breach is seen while the vehicle can still stop before the line; the
distance flown until the next check is added, as PX4 does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

from trisitl_foundation.geodesy import geodetic_to_ned
from trisitl_foundation.rotations import Vec3

from autopilot.missions.fence_rally import CIRCLE, FENCE_CIRCLE_INCLUSION, FENCE_POLYGON_VERTEX_INCLUSION, POLYGON

# MAVLink FENCE_BREACH (FENCE_STATUS.breach_type)
BREACH_NONE, BREACH_MINALT, BREACH_MAXALT, BREACH_BOUNDARY = 0, 1, 2, 3


@dataclass(frozen=True)
class Zone:
    """One fence item group: a polygon (``vertices``, (north, east) m) or a circle (``centre``, ``radius``)."""

    inclusion: bool
    seq: int  # the first fence item of the zone
    vertices: tuple = ()
    centre: tuple = (0.0, 0.0)
    radius: float = 0.0

    @property
    def name(self) -> str:
        kind = "inclusion" if self.inclusion else "exclusion"
        return f"{kind} {'polygon' if self.vertices else 'circle'} (fence item {self.seq})"

    def admits(self, p) -> bool:
        """``p`` (north, east, ...) is where this zone lets the vehicle be: inside an inclusion zone,
        outside an exclusion zone (PX4's ``checkPointAgainstPolygonCircle``)."""
        return self.contains(p[0], p[1]) == self.inclusion

    def contains(self, n: float, e: float) -> bool:
        if not self.vertices:
            dn, de = n - self.centre[0], e - self.centre[1]
            return dn * dn + de * de < self.radius * self.radius  # PX4's insideCircle: strictly
        return _inside_polygon(n, e, self.vertices)

    def signed_distance(self, n: float, e: float) -> float:
        """Distance to the zone's boundary, positive inside, negative outside (m)."""
        if not self.vertices:
            return self.radius - math.hypot(n - self.centre[0], e - self.centre[1])
        d = min(_segment_distance(n, e, a, b) for a, b in _edges(self.vertices))
        return d if _inside_polygon(n, e, self.vertices) else -d

    def crossings(self, a: tuple, b: tuple) -> list[float]:
        """The fractions 0..1 along the horizontal segment a -> b where it meets the boundary."""
        dn, de = b[0] - a[0], b[1] - a[1]
        if not self.vertices:  # |a + s d - c| = r
            fn, fe = a[0] - self.centre[0], a[1] - self.centre[1]
            qa, qb, qc = dn * dn + de * de, 2.0 * (fn * dn + fe * de), fn * fn + fe * fe - self.radius**2
            disc = qb * qb - 4.0 * qa * qc
            if qa < 1e-12 or disc < 0.0:
                return []
            r = math.sqrt(disc)
            return [s for s in ((-qb - r) / (2 * qa), (-qb + r) / (2 * qa)) if 0.0 <= s <= 1.0]
        out = []
        for p, q in _edges(self.vertices):
            en, ee = q[0] - p[0], q[1] - p[1]
            den = dn * ee - de * en
            if abs(den) < 1e-12:
                continue
            s = ((p[0] - a[0]) * ee - (p[1] - a[1]) * en) / den
            u = ((p[0] - a[0]) * de - (p[1] - a[1]) * dn) / den
            if 0.0 <= s <= 1.0 and 0.0 <= u <= 1.0:
                out.append(s)
        return out


def _edges(vertices: tuple):
    return zip(vertices, vertices[1:] + vertices[:1])


def _inside_polygon(n: float, e: float, vertices: tuple) -> bool:
    """Even-odd ray cast along +east."""
    inside = False
    for (n1, e1), (n2, e2) in _edges(vertices):
        if (n1 > n) != (n2 > n) and e < e1 + (n - n1) * (e2 - e1) / (n2 - n1):
            inside = not inside
    return inside


def _segment_distance(n: float, e: float, a: tuple, b: tuple) -> float:
    dn, de = b[0] - a[0], b[1] - a[1]
    L2 = dn * dn + de * de
    s = 0.0 if L2 < 1e-12 else max(0.0, min(1.0, ((n - a[0]) * dn + (e - a[1]) * de) / L2))
    return math.hypot(n - a[0] - s * dn, e - a[1] - s * de)


@dataclass(frozen=True)
class Breach:
    kind: int  # BREACH_MAXALT or BREACH_BOUNDARY
    what: str  # "outside inclusion polygon (fence item 0)", "beyond GF_MAX_HOR_DIST 50 m", ...


class Fence:
    def __init__(self, zones: tuple = (), home: Vec3 | None = None, max_hor: float = 0.0, max_ver: float = 0.0):
        self.zones = tuple(zones)
        self.inclusions = tuple(z for z in self.zones if z.inclusion)
        self.exclusions = tuple(z for z in self.zones if not z.inclusion)
        self.home = home
        self.max_hor = max_hor if home is not None else 0.0  # the limits around home need one
        self.max_ver = max_ver if home is not None else 0.0

    @property
    def enabled(self) -> bool:
        return bool(self.zones) or self.max_hor > 0.0 or self.max_ver > 0.0

    def breach(self, p: Vec3) -> Breach | None:
        """What ``p`` breaks, or None when it is inside."""
        n, e = p[0], p[1]
        home = cast(Vec3, self.home)  # read only when max_ver or max_hor > 0, which need a home
        if self.max_ver > 0.0 and home[2] - p[2] > self.max_ver:
            return Breach(BREACH_MAXALT, f"above GF_MAX_VER_DIST {self.max_ver:g} m")
        if self.max_hor > 0.0 and math.hypot(n - home[0], e - home[1]) > self.max_hor:
            return Breach(BREACH_BOUNDARY, f"beyond GF_MAX_HOR_DIST {self.max_hor:g} m")
        for z in self.exclusions:
            if z.contains(n, e):
                return Breach(BREACH_BOUNDARY, f"inside {z.name}")
        if self.inclusions and not any(z.contains(n, e) for z in self.inclusions):
            zones = self.inclusions
            return Breach(
                BREACH_BOUNDARY,
                f"outside {zones[0].name}" if len(zones) == 1 else f"outside all {len(zones)} inclusion zones",
            )
        return None

    def margin(self, p: Vec3) -> float:
        """How far inside the fence ``p`` is (m; negative: outside by that much): the smallest
        distance to a line it must not cross (inf with no fence)."""
        n, e = p[0], p[1]
        m = math.inf
        home = cast(Vec3, self.home)  # read only when max_ver or max_hor > 0, which need a home
        if self.max_ver > 0.0:
            m = min(m, self.max_ver - (home[2] - p[2]))
        if self.max_hor > 0.0:
            m = min(m, self.max_hor - math.hypot(n - home[0], e - home[1]))
        for z in self.exclusions:
            m = min(m, -z.signed_distance(n, e))
        if self.inclusions:
            m = min(m, max(z.signed_distance(n, e) for z in self.inclusions))
        return m

    def _horizontal_limits(self) -> tuple:
        lim = self.zones
        if self.max_hor > 0.0:
            home = cast(Vec3, self.home)  # max_hor > 0 needs a home
            lim = lim + (Zone(True, -1, centre=(home[0], home[1]), radius=self.max_hor),)
        return lim

    def path_breach(self, a: Vec3, b: Vec3) -> Breach | None:
        """The first breach along the straight line a -> b, or None. Exact: the boundaries cut the
        line into pieces each wholly inside or wholly outside every zone, and one point of each
        piece (its middle) and both ends are tested; the height is linear along the line, so its
        limit is broken only at an end."""
        cuts = sorted({0.0, 1.0, *(s for z in self._horizontal_limits() for s in z.crossings(a, b))})
        points = [cuts[0]]
        for s0, s1 in zip(cuts, cuts[1:]):
            points += [0.5 * (s0 + s1), s1]
        for s in points:
            p = (a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1]), a[2] + s * (b[2] - a[2]))
            bad = self.breach(p)
            if bad is not None:
                return bad
        return None


def fence_from_items(items: list, origin, home: Vec3 | None, max_hor: float = 0.0, max_ver: float = 0.0) -> Fence:
    """The :class:`Fence` of validated fence items (``validate_fence``) around ``origin`` (lat, lon,
    alt of local NED's zero); FENCE_RETURN_POINT items are not zones."""
    zones = []
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in POLYGON:
            n = int(it.param1)
            vertices = tuple(geodetic_to_ned(origin, v.x * 1e-7, v.y * 1e-7, origin[2])[:2] for v in items[i : i + n])
            zones.append(Zone(it.command == FENCE_POLYGON_VERTEX_INCLUSION, it.seq, vertices=vertices))
            i += n
            continue
        if it.command in CIRCLE:
            centre = geodetic_to_ned(origin, it.x * 1e-7, it.y * 1e-7, origin[2])[:2]
            zones.append(Zone(it.command == FENCE_CIRCLE_INCLUSION, it.seq, centre=centre, radius=float(it.param1)))
        i += 1
    return Fence(tuple(zones), home, max_hor, max_ver)


def braking_distance(speed: float, accel: float, jerk: float, a0: float = 0.0) -> float:
    """PX4's ``computeBrakingDistanceFromVelocity``, ``v (v / 2a + a / j)`` (m), from a speed ``v``
    still growing at ``a0`` > 0 (m/s^2 along it): the jerk-limited ramp of ``a0`` to zero first
    (``a0 / j`` s, gaining ``a0^2 / 2j`` of speed), then PX4's distance from the speed reached."""
    ramp = 0.0
    if a0 > 0.0:
        ramp = speed * a0 / jerk + a0**3 / (3.0 * jerk * jerk)
        speed += a0 * a0 / (2.0 * jerk)
    return ramp + speed * (speed / (2.0 * accel) + accel / jerk)


def shaped_braking_distance(speed: float, accel: float, omega: float) -> float:
    """The stop of the shaped reference (``autopilot/motion_planning/setpoint_shaper.py``) that Return and Land
    fly from a speed: its trapezoid's ``v^2 / 2a``, and the ``2 v / omega`` its reference model's
    output runs behind the trapezoid, which a reset puts ahead of the vehicle (m)."""
    return speed * (speed / (2.0 * accel) + 2.0 / omega)


def predicted_position(
    p: Vec3,
    v: Vec3,
    acc_hor: float,
    acc_vert: float,
    jerk: float,
    a: Vec3 = (0.0, 0.0, 0.0),
    lead: float = 0.0,
    omega: float = 0.0,
) -> Vec3:
    """Where braking from velocity ``v`` (and acceleration ``a``) at ``p`` would stop: along the
    horizontal velocity by its braking distance (MPC_ACC_HOR), up or down by the vertical one
    (MPC_ACC_VERT), each plus what ``lead`` seconds at ``v`` fly (PX4 adds its check interval so:
    the distance flown before the next check). ``omega`` > 0: the shaped reference's stop, whichever
    is longer, (Return and Land brake on it), else Hold's jerk-limited one."""

    def stop(speed: float, accel: float, a0: float) -> float:
        d = braking_distance(speed, accel, jerk, a0)
        if omega > 0.0:
            d = max(d, shaped_braking_distance(speed, accel, omega))
        return d + lead * speed

    h = math.hypot(v[0], v[1])
    n, e = p[0], p[1]
    if h > 1e-6:
        ux, uy = v[0] / h, v[1] / h
        k = stop(h, acc_hor, a[0] * ux + a[1] * uy)
        n, e = n + ux * k, e + uy * k
    vz = v[2]
    d = p[2] + math.copysign(stop(abs(vz), acc_vert, math.copysign(a[2], vz)), vz)
    return n, e, d
