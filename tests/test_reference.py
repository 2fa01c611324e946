import math

import pytest

from autopilot.motion_planning.reference import HoldReference, PiecewiseLinearReference
from trisitl_foundation.paper_trajectory import PAPER_WAYPOINTS


def test_paper_table_shape():
    assert [row[0] for row in PAPER_WAYPOINTS] == [5.0 * n for n in range(7)]
    assert PAPER_WAYPOINTS[0][1:] == (0.0, 0.0, 0.0)


def test_linear_interpolation_and_constant_speed_legs():
    ref = PiecewiseLinearReference.from_table(PAPER_WAYPOINTS, accel_limit=2.0, sample_period=1 / 60)
    for t, *p in PAPER_WAYPOINTS:
        assert ref.sample(t).position == pytest.approx(tuple(p))
    s = ref.sample(7.5)
    assert s.position == pytest.approx((2.0, 1.0, -1.0))
    assert s.velocity == pytest.approx((0.0, 0.4, 0.0))
    assert s.acceleration == (0.0, 0.0, 0.0)
    assert ref.sample(100.0).velocity == (0.0, 0.0, 0.0)


def test_corner_acceleration_is_saturated_for_one_sample():
    ref = PiecewiseLinearReference.from_table(PAPER_WAYPOINTS, accel_limit=2.0, sample_period=1 / 60)
    a = ref.sample(5.0 + 1e-6).acceleration
    assert math.sqrt(sum(c * c for c in a)) == pytest.approx(2.0)
    # direction of the velocity change at the corner: (0, 0.4, 0) - (0.4, 0, -0.2)
    dv = (-0.4, 0.4, 0.2)
    assert a[0] / dv[0] == pytest.approx(a[1] / dv[1]) == pytest.approx(a[2] / dv[2])
    assert ref.sample(5.0 + 1 / 60 + 1e-6).acceleration == (0.0, 0.0, 0.0)


def test_bad_tables_are_refused():
    with pytest.raises(ValueError):
        PiecewiseLinearReference([0.0, 0.0], [(0, 0, 0), (1, 0, 0)])
    with pytest.raises(ValueError):
        PiecewiseLinearReference([0.0], [(0, 0, 0)])
    assert HoldReference((1, 2, 3), 0.5).sample(9.0).position == (1.0, 2.0, 3.0)
