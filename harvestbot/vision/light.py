"""The light model (paper equations 1-2) and the HSV threshold window derived from it.

A ripe berry's mean saturation and value depend on the sunlight reading x of the gripper's IR
sensors: ``s(x) = s2 x^2 + s1 x + s0`` and ``v(x) = v1 x + v0`` (config ``vision.light``). The
threshold window is centred on them, ``margin_sd`` residual standard deviations wide plus the
per-pixel spread of a berry around its own mean (shading, highlights). Hue is a window around red
that wraps at 0/179 (OpenCV HSV, docs/conventions.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.config.models import LightModelConfig, VisionConfig

HUE_PERIOD = 180
ThresholdMode = Literal["adaptive", "fixed"]


def mirror_hue(hue: float) -> float:
    """Hue as seen in an image converted with ``COLOR_RGB2HSV`` from BGR data (R and B swapped).

    Swapping red and blue mirrors the hue circle, ``h' = (120 - h) mod 180``, and leaves S and V
    alone. Red then sits at 120, far from the 0/179 wrap, so one ``inRange`` pass covers it.
    """
    return (120.0 - hue) % HUE_PERIOD


#: Pixels the light estimate reads (subsampled evenly from larger images).
_ESTIMATE_PIXELS = 40_000
#: Rounds of the light estimate (each re-thresholds at the last estimate).
_ESTIMATE_ROUNDS = 5
#: Fewer red pixels than this and the image says nothing about the light level.
_MIN_RED_PIXELS_FOR_ESTIMATE = 30


def expected_sv(light: LightModelConfig, sunlight: float) -> tuple[float, float]:
    """Mean saturation and value of a ripe berry at a sunlight reading (equations 1 and 2)."""
    # Python min/max: np.clip on a scalar costs ~10 us, a noticeable share of a frame.
    x = min(max(float(sunlight), 0.0), float(light.sunlight_max))
    s = light.s2 * x * x + light.s1 * x + light.s0
    v = light.v1 * x + light.v0
    return s, v


@dataclass(frozen=True, slots=True)
class HsvWindow:
    """An OpenCV HSV threshold window. ``hue_lo > hue_hi`` means it wraps through 0/179."""

    hue_lo: int
    hue_hi: int
    s_lo: int
    s_hi: int
    v_lo: int
    v_hi: int
    light: float
    mode: ThresholdMode
    s_mean: float = 0.0  # the model's ripe-berry mean S and V at ``light``
    v_mean: float = 0.0

    def ranges(
        self, *, mirrored: bool = False
    ) -> list[tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint8]]]:
        """One or two (lower, upper) bounds for ``cv2.inRange`` (two when the hue wraps).

        ``mirrored``: bounds for a hue-mirrored image (see :func:`mirror_hue`).
        """
        lo, hi = self.hue_lo, self.hue_hi
        if mirrored:
            lo, hi = round(mirror_hue(hi)), round(mirror_hue(lo))
        hues = [(lo, hi)] if lo <= hi else [(lo, HUE_PERIOD - 1), (0, hi)]
        return [
            (
                np.array([h0, self.s_lo, self.v_lo], dtype=np.uint8),
                np.array([h1, self.s_hi, self.v_hi], dtype=np.uint8),
            )
            for h0, h1 in hues
        ]

    def contains(self, h: int, s: int, v: int) -> bool:
        """True when one HSV triple lies inside the window."""
        in_hue = (
            self.hue_lo <= h <= self.hue_hi
            if self.hue_lo <= self.hue_hi
            else h >= self.hue_lo or h <= self.hue_hi
        )
        return in_hue and self.s_lo <= s <= self.s_hi and self.v_lo <= v <= self.v_hi

    def as_dict(self) -> dict[str, object]:
        """JSON-ready description."""
        return {
            "mode": self.mode,
            "light": round(self.light, 1),
            "hue": [self.hue_lo, self.hue_hi],
            "s": [self.s_lo, self.s_hi],
            "v": [self.v_lo, self.v_hi],
        }


def _clip8(value: float) -> int:
    return min(255, max(0, round(value)))


def threshold_window(
    vision: VisionConfig,
    sunlight: float,
    *,
    mode: ThresholdMode | None = None,
    open_upper: bool = False,
) -> HsvWindow:
    """The ripe-berry window at ``sunlight`` (adaptive) or at ``vision.fixed_light`` (fixed).

    ``open_upper`` drops the upper S and V bounds: a berry redder or brighter than the model
    expects is still a berry (what the improved segmentation uses; the paper's window is two-sided).
    """
    mode = mode or vision.threshold_mode
    x = float(sunlight) if mode == "adaptive" else vision.fixed_light
    x = min(max(x, 0.0), float(vision.light.sunlight_max))
    s, v = expected_sv(vision.light, x)
    ds = vision.margin_sd * vision.light.s_residual_sd + vision.s_pixel_margin
    dv = vision.margin_sd * vision.light.v_residual_sd + vision.v_pixel_margin
    h0 = round(vision.hue_center - vision.hue_half_width) % HUE_PERIOD
    h1 = round(vision.hue_center + vision.hue_half_width) % HUE_PERIOD
    return HsvWindow(
        hue_lo=int(h0),
        hue_hi=int(h1),
        s_lo=_clip8(s - ds),
        s_hi=255 if open_upper else _clip8(s + ds),
        v_lo=_clip8(v - dv),
        v_hi=255 if open_upper else _clip8(v + dv),
        light=x,
        mode=mode,
        s_mean=s,
        v_mean=v,
    )


def estimate_light(
    hsv: npt.NDArray[np.uint8], vision: VisionConfig, *, mirrored: bool = False
) -> float:
    """The sunlight reading that best explains the image's ripe-looking pixels (``--light auto``).

    ``hsv`` may be hue-mirrored (``mirrored``, see :func:`mirror_hue`). Starting mid-range (or
    where the window is widest when nothing passes there), it takes the pixels inside the
    (upper-open) window for the current estimate, cleans them with a small opening, and moves the
    estimate to the reading whose model S and V (equations 1-2) are closest to their medians,
    each weighted by its spread; a few rounds converge. With too few such pixels (no fruit in
    view) it returns ``vision.fixed_light``.
    """
    # Every k-th pixel in each direction, k chosen so that about ``_ESTIMATE_PIXELS`` are read
    # (medians need no more; at least every second, as always): the cost does not grow with
    # the resolution.
    k = max(2, round(math.sqrt(hsv.shape[0] * hsv.shape[1] / _ESTIMATE_PIXELS)))
    small = np.ascontiguousarray(hsv[::k, ::k])
    light = vision.light
    xs = np.linspace(0.0, light.sunlight_max, 401)
    s_model = light.s2 * xs * xs + light.s1 * xs + light.s0
    v_model = light.v1 * xs + light.v0
    # A median over pixels carries both the residual of the mean and part of the pixel spread.
    sd_s = max(float(np.hypot(light.s_residual_sd, vision.s_pixel_margin / 4)), 1.0)
    sd_v = max(float(np.hypot(light.v_residual_sd, vision.v_pixel_margin / 4)), 1.0)
    # Start mid-range; if nothing passes there, retry where the window is widest.
    x = light.sunlight_max / 2
    x_wide = float(xs[int(np.argmin(s_model))])
    kernel = np.ones((2, 2), np.uint8)
    for _ in range(_ESTIMATE_ROUNDS):
        window = threshold_window(vision, x, mode="adaptive", open_upper=True)
        mask: npt.NDArray[np.uint8] = np.zeros(small.shape[:2], np.uint8)
        for lo, hi in window.ranges(mirrored=mirrored):
            mask = np.asarray(cv2.bitwise_or(mask, cv2.inRange(small, lo, hi)))
        sel = np.asarray(cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)) > 0
        if int(sel.sum()) < _MIN_RED_PIXELS_FOR_ESTIMATE:
            if x == x_wide:
                return float(vision.fixed_light)
            x = x_wide
            continue
        s_med = float(np.median(small[..., 1][sel]))
        v_med = float(np.median(small[..., 2][sel]))
        cost = ((s_model - s_med) / sd_s) ** 2 + ((v_model - v_med) / sd_v) ** 2
        x_next = float(xs[int(np.argmin(cost))])
        if x_next == x:  # converged: another round would threshold the same window
            break
        x = x_next
    return x
