"""Return's path around the geofence, pure geometry in local NED (PX4's GeofenceAvoidancePlanner, which
RTL_DIRECT and the direct return to a mission landing fly: a visibility graph and Dijkstra).

The fence's zones are grown by a margin, PX4's ``2 NAV_ACC_RAD`` for a multicopter: exclusion polygons
outward, inclusion polygons inward (a sharp convex corner split in two, so it does not reach far out),
circles as 8-gons around (exclusion) or inside (inclusion) the circle grown or shrunk by the margin. The
corners of the grown zones are the graph's nodes; two points see each other when the straight line between
them stays inside the fence grown by a little less than the margin (so a line along a grown edge counts as
clear). The shortest path from where the vehicle is to the destination over the nodes it sees is the
return's path; no nodes when the straight line is clear. Horizontal only, as PX4's fence: the path is
flown at the return altitude. GF_MAX_HOR_DIST is not a zone here (PX4's planner reads the stored polygons
and circles only).
"""

from __future__ import annotations

import heapq
import math

from autopilot.missions.geofence import Fence, Zone

CLEARANCE = 0.98  # the fraction of the margin a line must keep from the zones to count as clear
CIRCLE_VERTICES = 8  # PX4's kCircleApproxVertices
SPLIT_BELOW = 0.5  # 1 + cos(angle between the offset normals) below this: a sharp corner, split in two

Point = tuple[float, float]


def _signed_area(vertices) -> float:
    return 0.5 * sum(a[0] * b[1] - b[0] * a[1] for a, b in zip(vertices, vertices[1:] + vertices[:1]))


def offset_polygon(vertices: tuple, distance: float, outward: bool) -> tuple:
    """``vertices`` (north, east) moved ``distance`` off every edge, outward or inward: each corner where
    the two offset edges meet, a sharp convex corner replaced by two points ``distance`` past it along
    each edge (m)."""
    vs = list(vertices)
    n = len(vs)
    side = (1.0 if _signed_area(vs) > 0.0 else -1.0) * (1.0 if outward else -1.0)

    def normal_and_dir(a, b):
        dn, de = b[0] - a[0], b[1] - a[1]
        length = math.hypot(dn, de) or 1.0
        t = (dn / length, de / length)
        return (side * t[1], -side * t[0]), t

    out = []
    for i in range(n):
        prev, v, nxt = vs[i - 1], vs[i], vs[(i + 1) % n]
        m1, t1 = normal_and_dir(prev, v)
        m2, t2 = normal_and_dir(v, nxt)
        k = 1.0 + m1[0] * m2[0] + m1[1] * m2[1]
        convex = m2[0] * t1[0] + m2[1] * t1[1] > 0.0
        if convex and k < SPLIT_BELOW:
            out.append((v[0] + distance * (m1[0] + t1[0]), v[1] + distance * (m1[1] + t1[1])))
            out.append((v[0] + distance * (m2[0] - t2[0]), v[1] + distance * (m2[1] - t2[1])))
        else:
            out.append((v[0] + distance * (m1[0] + m2[0]) / k, v[1] + distance * (m1[1] + m2[1]) / k))
    return tuple(out)


def _grown(zone: Zone, distance: float) -> Zone | None:
    """The zone grown by ``distance`` toward the vehicle's side: exclusions larger, inclusions smaller."""
    if zone.vertices:
        return Zone(zone.inclusion, zone.seq, vertices=offset_polygon(zone.vertices, distance, not zone.inclusion))
    r = zone.radius - distance if zone.inclusion else zone.radius + distance
    return Zone(zone.inclusion, zone.seq, centre=zone.centre, radius=r) if r > 0.0 else None


def _nodes(zone: Zone, margin: float) -> list[Point]:
    if zone.vertices:
        return list(offset_polygon(zone.vertices, margin, not zone.inclusion))
    if zone.inclusion:
        r = zone.radius - margin  # an 8-gon inscribed in the shrunk circle
        if r <= 0.0:
            return []
    else:
        r = (zone.radius + margin) / math.cos(math.pi / CIRCLE_VERTICES)  # circumscribed about the grown circle
    c = zone.centre
    return [
        (c[0] + r * math.cos(2 * math.pi * k / CIRCLE_VERTICES), c[1] + r * math.sin(2 * math.pi * k / CIRCLE_VERTICES))
        for k in range(CIRCLE_VERTICES)
    ]


def node_count(zones: tuple) -> int:
    """The graph's nodes the zones need (GF_AVOID_NODES caps it)."""
    return sum(len(_nodes(z, 1.0)) for z in zones)


def avoidance_path(zones: tuple, start: Point, destination: Point, margin: float) -> list[Point] | None:
    """The corners to fly through from ``start`` to ``destination`` around the fence ``zones``: [] when
    the straight line is clear, None when no path is found (the return then flies straight, as PX4's)."""
    if not zones:
        return []
    grown = tuple(g for g in (_grown(z, CLEARANCE * margin) for z in zones) if g is not None)
    clear_fence = Fence(grown)

    def clear(a: Point, b: Point) -> bool:
        return clear_fence.path_breach((a[0], a[1], 0.0), (b[0], b[1], 0.0)) is None

    if clear(start, destination):
        return []
    nodes = [p for z in zones for p in _nodes(z, margin) if clear_fence.breach((p[0], p[1], 0.0)) is None]
    # Dijkstra from the destination (index len(nodes)) over the nodes
    dest = len(nodes)
    points = nodes + [destination]
    cost = [math.inf] * len(points)
    after: list[int | None] = [None] * len(points)
    cost[dest] = 0.0
    queue = [(0.0, dest)]
    i: int | None  # a node's index; None past the destination, as after[] has it
    done = [False] * len(points)
    while queue:
        c, i = heapq.heappop(queue)
        if done[i]:
            continue
        done[i] = True
        for j in range(len(nodes)):
            if done[j]:
                continue
            d = c + math.dist(points[i], points[j])
            if d < cost[j] and clear(points[i], points[j]):
                cost[j], after[j] = d, i
                heapq.heappush(queue, (d, j))
    best, first = math.inf, None
    for j in range(len(nodes)):
        if cost[j] < math.inf:
            d = math.dist(start, nodes[j]) + cost[j]
            if d < best and clear(start, nodes[j]):
                best, first = d, j
    if first is None:
        return None
    path, i = [], first
    while i is not None and i != dest:
        path.append(nodes[i])
        i = after[i]
    return path
