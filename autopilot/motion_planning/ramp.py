"""A scalar brought to a target with its rate of change and that rate's change bounded, pure.

Orbit's tangential speed and Follow-me's angular rate round the target move this way: the rate
``r`` wanted is ``min(r_max, sqrt(jerk |target - x|))`` toward the target (it falls to zero as the
target nears, so it arrives without overshoot), and ``r`` moves toward it by at most ``jerk dt`` a
step (PX4's jerk-limited VelocitySmoothing does the same job with its time-optimal profile).
"""

from __future__ import annotations

import math


def ramp(x: float, rate: float, target: float, rate_max: float, jerk: float, dt: float) -> tuple[float, float]:
    """``(x, rate)`` one step ``dt`` on toward ``target``."""
    dx = target - x
    want = math.copysign(min(rate_max, math.sqrt(jerk * abs(dx))), dx)
    step = jerk * dt
    rate += max(-step, min(step, want - rate))
    return x + rate * dt, rate


def max_speed_from_distance(jerk: float, accel: float, distance: float, final_speed: float = 0.0) -> float:
    """The highest speed from which a jerk- and acceleration-limited brake still reaches ``final_speed``
    within ``distance`` (PX4's trajectory math computeMaxSpeedFromDistance)."""
    b = 4.0 * accel * accel / jerk
    c = -2.0 * accel * distance - final_speed * final_speed
    return 0.5 * (-b + math.sqrt(b * b - 4.0 * c))
