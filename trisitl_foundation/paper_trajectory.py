"""The stand-in for the paper's section 4.2 trajectory.

The paper's waypoint table (from its ref [14]) is not printed. This table
keeps what the paper says of it: piecewise linear, one segment per 5 s,
corners at t = 5n s for n = 0..6, starting from hover at the origin. It
moves on all three axes (so the y and z steady-state errors of Figure 8
show), climbs 2 m, stays within a 2 m x 3 m box and flies 0.3-0.45 m/s
legs, and ends back at the start. docs/paper-reproduction.md has the table
and the reasons; everything that means "the paper's trajectory" uses this.
"""

from __future__ import annotations

SEGMENT_DURATION_S = 5.0

# (t [s], north [m], east [m], down [m]) in the local NED frame of the start point
PAPER_WAYPOINTS: tuple[tuple[float, float, float, float], ...] = (
    (0.0, 0.0, 0.0, 0.0),
    (5.0, 2.0, 0.0, -1.0),
    (10.0, 2.0, 2.0, -1.0),
    (15.0, 0.0, 2.0, -2.0),
    (20.0, 0.0, 0.0, -2.0),
    (25.0, 1.0, -1.0, -1.5),
    (30.0, 0.0, 0.0, 0.0),
)
