"""Light model (equations 1-2), the HSV threshold window and the light estimate."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harvestbot.config.models import VisionConfig
from harvestbot.vision.light import (
    estimate_light,
    expected_sv,
    mirror_hue,
    threshold_window,
)

VISION = VisionConfig()


def test_expected_sv_follows_equations_1_and_2():
    s, v = expected_sv(VISION.light, 200.0)
    assert s == pytest.approx(-0.00069 * 200**2 + 0.13 * 200 + 157.03)
    assert v == pytest.approx(-0.049 * 200 + 137.07)


def test_window_is_centred_on_the_model_and_moves_with_light():
    low = threshold_window(VISION, 0.0, mode="adaptive")
    high = threshold_window(VISION, 400.0, mode="adaptive")
    assert low.s_lo > high.s_lo  # saturation drops in bright light (eq 1)
    assert low.v_lo > high.v_lo
    s, _ = expected_sv(VISION.light, 0.0)
    assert low.s_lo < s < low.s_hi


def test_fixed_mode_ignores_the_reading():
    a = threshold_window(VISION, 0.0, mode="fixed")
    b = threshold_window(VISION, 400.0, mode="fixed")
    assert (a.s_lo, a.s_hi, a.v_lo, a.v_hi) == (b.s_lo, b.s_hi, b.v_lo, b.v_hi)
    assert a.light == VISION.fixed_light


def test_hue_window_wraps_through_zero():
    w = threshold_window(VISION, 100.0)
    assert w.hue_lo > w.hue_hi  # 170 .. 10
    assert len(w.ranges()) == 2
    assert w.contains(178, 200, 150) and w.contains(3, 200, 150)
    assert not w.contains(30, 200, 150)
    # Mirrored hue puts red at 120: one range, no wrap.
    assert len(w.ranges(mirrored=True)) == 1


def test_open_upper_accepts_redder_and_brighter():
    closed = threshold_window(VISION, 200.0, open_upper=False)
    opened = threshold_window(VISION, 200.0, open_upper=True)
    assert opened.s_hi == 255 and opened.v_hi == 255
    assert closed.s_hi < 255


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 255), st.integers(0, 255), st.integers(0, 255), st.floats(0, 400))
def test_mirrored_threshold_agrees_with_plain_threshold(b, g, r, light):
    """A BGR pixel passes the window in plain HSV exactly when it passes the mirrored bounds on
    the R/B-swapped conversion (allowing one hue step of rounding at the window's edges)."""
    window = threshold_window(VISION, light)
    px = np.array([[[b, g, r]]], np.uint8)
    plain = cv2.cvtColor(px, cv2.COLOR_BGR2HSV)
    mirrored = cv2.cvtColor(px, cv2.COLOR_RGB2HSV)
    assert plain[0, 0, 1] == mirrored[0, 0, 1] and plain[0, 0, 2] == mirrored[0, 0, 2]
    h = int(plain[0, 0, 0])
    if min(abs(h - window.hue_lo), abs(h - window.hue_hi)) <= 1:
        return  # rounding of the hue at the very edge of the window
    a = any(cv2.inRange(plain, lo, hi)[0, 0] for lo, hi in window.ranges())
    m = any(cv2.inRange(mirrored, lo, hi)[0, 0] for lo, hi in window.ranges(mirrored=True))
    assert a == m


def test_mirror_hue_is_an_involution():
    for h in (0.0, 5.0, 60.0, 119.0, 170.0):
        assert mirror_hue(mirror_hue(h)) == pytest.approx(h)
    assert mirror_hue(0.0) == 120.0


def _berry_image(light: float) -> np.ndarray:
    """A grey image with ripe-berry discs coloured per the light model."""
    s, v = expected_sv(VISION.light, light)
    hsv = np.full((240, 320, 3), (20, 15, 200), np.uint8)
    for k in range(6):
        cv2.circle(hsv, (30 + 50 * k, 120), 14, (1, int(s), int(v)), -1)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)


@pytest.mark.parametrize("light", [250.0, 350.0, 400.0])
def test_estimate_light_recovers_bright_light_levels(light):
    # S is nearly flat over 0-200 (eq 1 peaks at 94), so only brighter levels are identifiable.
    hsv = cv2.cvtColor(_berry_image(light), cv2.COLOR_RGB2HSV)
    assert estimate_light(hsv, VISION, mirrored=True) == pytest.approx(light, abs=40)


def test_estimate_light_without_fruit_falls_back_to_fixed_light():
    hsv = cv2.cvtColor(np.full((100, 100, 3), 128, np.uint8), cv2.COLOR_RGB2HSV)
    assert estimate_light(hsv, VISION, mirrored=True) == VISION.fixed_light
