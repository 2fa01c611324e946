"""Reference generators: ``sample(t) -> ReferenceSample`` (pure functions of t)."""

from __future__ import annotations

import bisect
import math
from typing import Sequence, cast

from trisitl_foundation.rotations import Vec3

from autopilot.control.controller import ReferenceSample


class HoldReference:
    """Hold a point with a heading (the hover case of section 4.1)."""

    def __init__(self, position: Vec3 = (0.0, 0.0, 0.0), yaw: float = 0.0):
        self._sample = ReferenceSample(cast(Vec3, tuple(float(c) for c in position)), yaw=yaw)

    def sample(self, t: float) -> ReferenceSample:
        return self._sample


class PiecewiseLinearReference:
    """The paper's reference of section 4.2: positions linearly interpolated
    in time between waypoints (constant-velocity legs), held after the last.

    Linear interpolation makes the acceleration infinite at the corners;
    like the paper we saturate it. The acceleration fed forward is the
    backward difference of the interpolated velocity over one controller
    period ``sample_period``, clipped in norm to ``accel_limit``: a single
    saturated pulse in the controller step that contains each corner. This
    keeps ``sample`` a pure function of ``t``.
    """

    def __init__(
        self,
        times: Sequence[float],
        points: Sequence[Vec3],
        yaw: float = 0.0,
        accel_limit: float = 2.0,
        sample_period: float = 1.0 / 60.0,
    ):
        if len(times) != len(points) or len(times) < 2:
            raise ValueError("need at least two waypoints, one time each")
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError("waypoint times must increase")
        if not (accel_limit > 0.0 and sample_period > 0.0):
            raise ValueError("accel_limit and sample_period must be positive")
        self.times = [float(t) for t in times]
        self.points = cast(list[Vec3], [tuple(float(c) for c in p) for p in points])
        self.yaw = yaw
        self.accel_limit = accel_limit
        self.sample_period = sample_period

    @classmethod
    def from_table(cls, table, **kw) -> "PiecewiseLinearReference":
        return cls([row[0] for row in table], [tuple(row[1:4]) for row in table], **kw)

    @property
    def duration(self) -> float:
        return self.times[-1]

    def _pv(self, t: float) -> tuple[Vec3, Vec3]:
        ts, ps = self.times, self.points
        if t <= ts[0]:
            return ps[0], (0.0, 0.0, 0.0)
        if t >= ts[-1]:
            return ps[-1], (0.0, 0.0, 0.0)
        i = bisect.bisect_right(ts, t) - 1
        t0, t1 = ts[i], ts[i + 1]
        p0, p1 = ps[i], ps[i + 1]
        s = (t - t0) / (t1 - t0)
        h = t1 - t0
        pos = (p0[0] + s * (p1[0] - p0[0]), p0[1] + s * (p1[1] - p0[1]), p0[2] + s * (p1[2] - p0[2]))
        vel = ((p1[0] - p0[0]) / h, (p1[1] - p0[1]) / h, (p1[2] - p0[2]) / h)
        return pos, vel

    def sample(self, t: float) -> ReferenceSample:
        pos, vel = self._pv(t)
        T = self.sample_period
        _, v_prev = self._pv(t - T)
        a = ((vel[0] - v_prev[0]) / T, (vel[1] - v_prev[1]) / T, (vel[2] - v_prev[2]) / T)
        n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        if n > self.accel_limit:
            s = self.accel_limit / n
            a = (a[0] * s, a[1] * s, a[2] * s)
        return ReferenceSample(pos, vel, a, self.yaw)
