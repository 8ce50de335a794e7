import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from harvestbot.core.geometry import Vec3
from harvestbot.planning.motion import Trapezoid, move_time, plan_move

pos = st.floats(-1500, 1500, allow_nan=False)


def test_cruising_move_time_matches_closed_form():
    t = Trapezoid.plan(0, 600, 600, 2000)
    assert t.duration == pytest.approx(600 / 600 + 600 / 2000)
    assert t.position(t.duration) == 600
    assert t.velocity(0.5) == pytest.approx(600)


def test_short_move_is_a_triangle():
    t = Trapezoid.plan(0, 10, 600, 2000)
    assert t.duration == pytest.approx(2 * math.sqrt(10 / 2000))
    assert t.v_peak < 600


@given(pos, pos, st.floats(0, 1.2))
def test_profile_is_monotonic_and_bounded(a, b, frac):
    t = Trapezoid.plan(a, b, 600, 2000)
    p = t.position(frac * t.duration)
    assert min(a, b) - 1e-6 <= p <= max(a, b) + 1e-6
    assert abs(t.velocity(frac * t.duration)) <= 600 + 1e-6
    later = t.position(min(t.duration, frac * t.duration + 0.01))
    assert (later - p) * (b - a) >= -1e-6


@given(pos, pos, pos, pos, pos, pos)
def test_axes_arrive_together(x0, y0, z0, x1, y1, z1):
    start, end = Vec3(x0, y0, z0), Vec3(x1, y1, z1)
    move = plan_move(start, end, 600, 2000)
    assert move.duration == pytest.approx(move_time(start, end, 600, 2000), rel=1e-6)
    for axis in (move.x, move.y, move.z):
        assert axis.duration == pytest.approx(move.duration, rel=1e-6) or axis.distance == 0
    reached = move.position(move.duration)
    assert reached.distance_to(end) < 1e-6


def test_rejects_bad_limits():
    with pytest.raises(ValueError, match="positive"):
        Trapezoid.plan(0, 1, 0, 1)


@given(pos, pos, pos, pos, pos, pos, st.floats(1, 600), st.floats(10, 20_000))
def test_fast_move_time_equals_move_time(x0, y0, z0, x1, y1, z1, v, a):
    from harvestbot.planning.motion import fast_move_time

    start, end = Vec3(x0, y0, z0), Vec3(x1, y1, z1)
    assert fast_move_time(start, end, v, a) == pytest.approx(move_time(start, end, v, a), rel=1e-12)
