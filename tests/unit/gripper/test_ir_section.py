"""The IR section estimate inverts the forward model; the fill fraction is monotone."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from harvestbot.core.ir_section import (
    MouthGeometry,
    circle_distances_mm,
    estimate_section,
    fill_fraction,
    surface_points_mm,
)

G = MouthGeometry(45.0, (90.0, 210.0, 330.0), 45.0)


@given(st.floats(-10, 10), st.floats(-10, 10), st.floats(8, 44))
def test_three_hits_recover_the_circle(x, y, diameter):
    assume(math.hypot(x, y) + diameter / 2 < G.radius_mm - 0.5)  # inside the mouth
    d = circle_distances_mm((x, y), diameter, G)
    assume(all(v is not None for v in d))
    # Sections through the very point where two rays cross give two coinciding hits (measure
    # zero for real, noisy sensors): tested separately below.
    pts = [p for _, p in surface_points_mm(d, G)]
    assume(min(math.dist(a, b) for a, b in itertools.combinations(pts, 2)) > 0.5)
    est = estimate_section(d, G)
    assert est is not None
    assert est.centroid_mm == pytest.approx((x, y), abs=1e-6)
    assert est.diameter_mm == pytest.approx(diameter, abs=1e-6)


@given(st.floats(0, 2 * math.pi), st.floats(3, 11), st.floats(0.87, 0.99))
def test_two_hits_give_a_consistent_lower_bound(phi, rho, size):
    # The sensor lines are 60 deg apart: a section of radius between rho sin 60 and rho, rho off
    # centre, meets two of them (and fits in the mouth).
    x, y, diameter = rho * math.cos(phi), rho * math.sin(phi), 2 * size * rho
    d = circle_distances_mm((x, y), diameter, G)
    assume(sum(v is not None for v in d) == 2)
    assume(all(v is None or v > 0 for v in d))
    est = estimate_section(d, G)
    assert est is not None
    assert est.sensors_used == 2
    assert est.diameter_mm <= diameter + 1e-6
    # The estimated circle passes through both surface points.
    r = est.diameter_mm / 2
    for _, (px, py) in surface_points_mm(d, G):
        assert math.hypot(px - est.centroid_mm[0], py - est.centroid_mm[1]) == pytest.approx(
            r, abs=1e-6
        )


def test_coinciding_hits_fall_back_to_the_farthest_pair():
    # Centred on the 90 deg sensor's line, touching the mouth centre where the other two rays
    # cross: those two hits coincide at the origin; the symmetric case is still recovered.
    est = estimate_section(circle_distances_mm((0.0, 4.0), 8.0, G), G)
    assert est is not None
    assert est.sensors_used == 2
    assert est.centroid_mm == pytest.approx((0.0, 4.0), abs=1e-6)
    assert est.diameter_mm == pytest.approx(8.0, abs=1e-6)


def test_known_section():
    # A 30 mm berry centred: every sensor reads 22.5 - 15 = 7.5 mm.
    assert circle_distances_mm((0.0, 0.0), 30.0, G) == pytest.approx((7.5, 7.5, 7.5))
    est = estimate_section((7.5, 7.5, 7.5), G)
    assert est is not None
    assert est.diameter_mm == pytest.approx(30.0)


def test_fewer_than_two_hits_give_nothing():
    assert estimate_section((None, None, None), G) is None
    assert estimate_section((10.0, None, None), G) is None
    assert estimate_section((10.0, None, 99.0), G) is None  # beyond range counts as nothing


def test_fill_fraction():
    assert fill_fraction((90.0, 90.0), 90.0, 30.0) == 0.0
    assert fill_fraction((30.0, 30.0), 90.0, 30.0) == 1.0
    assert fill_fraction((60.0, 50.0), 90.0, 30.0) == pytest.approx(0.5833333)
    assert fill_fraction((200.0, 200.0), 90.0, 30.0) == 0.0
    with pytest.raises(ValueError, match="must exceed"):
        fill_fraction((1.0, 1.0), 30.0, 90.0)
