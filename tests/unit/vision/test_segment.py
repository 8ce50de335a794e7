"""Segmentation on synthetic images: touching berries split, non-berry shapes rejected, turning
berries not ripe, and pixel sizes scaling with the image width."""

from __future__ import annotations

import cv2
import numpy as np

from harvestbot.config.models import VisionConfig
from harvestbot.vision.light import expected_sv, threshold_window
from harvestbot.vision.segment import interior_indices, interior_mask, segment

VISION = VisionConfig()
LIGHT = 150.0


def _canvas(w: int = 640, h: int = 480) -> np.ndarray:
    hsv = np.zeros((h, w, 3), np.uint8)
    hsv[..., 0], hsv[..., 1], hsv[..., 2] = 40, 150, 60  # dark foliage
    return hsv


def _berry(hsv: np.ndarray, cx: int, cy: int, r: int, *, red_share: float = 1.0) -> None:
    """A shaded ripe-coloured disc (brighter top-left); the top (1 - red_share) is pale."""
    s, v = expected_sv(VISION.light, LIGHT)
    ys, xs = np.mgrid[-r : r + 1, -r : r + 1]
    inside = xs**2 + ys**2 <= r * r
    shade = 1.15 - 0.35 * (xs + ys) / (2 * r)
    for dy, dx in zip(*np.nonzero(inside), strict=True):
        y, x = cy + dy - r, cx + dx - r
        pale = (dy / (2 * r)) < (1 - red_share)
        if pale:
            hsv[y, x] = (20, 60, 200)
        else:
            hsv[y, x] = (1, int(s), int(min(255, v * shade[dy, dx])))


def _run(hsv: np.ndarray, mode: str = "improved", light: float = LIGHT):
    window = threshold_window(VISION, light, open_upper=mode == "improved")
    mirrored = cv2.cvtColor(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR), cv2.COLOR_RGB2HSV)
    return segment(
        mirrored, window, mode=mode, morph_kernel_px=VISION.morph_kernel_px,
        min_red_fraction=VISION.min_red_fraction,
    )  # fmt: skip


def test_single_berry_found_with_its_centre_and_size():
    hsv = _canvas()
    _berry(hsv, 200, 150, 12)
    seg = _run(hsv)
    assert len(seg.blobs) == 1
    b = seg.blobs[0]
    assert abs(b.center_px[0] - 200) <= 1.5 and abs(b.center_px[1] - 150) <= 1.5
    assert 22 <= b.diameter_px <= 27
    assert b.mask.shape == (b.bbox_px[3] - b.bbox_px[1], b.bbox_px[2] - b.bbox_px[0])


def test_touching_pair_side_by_side_is_split():
    hsv = _canvas()
    _berry(hsv, 200, 150, 12)
    _berry(hsv, 224, 151, 12)  # touching on the right
    assert len(_run(hsv, "improved").blobs) == 2


def test_berry_behind_another_is_split_by_depth_in_improved_mode_only():
    """One berry half hidden behind another: one colour blob, two depth layers."""
    hsv = _canvas()
    depth = np.full(hsv.shape[:2], 1500, np.uint16)
    _berry(hsv, 214, 152, 12)  # the rear berry (drawn first, partly covered)
    depth[140:165, 202:227] = 884
    _berry(hsv, 200, 150, 12)  # the front one, 34 mm nearer
    ys, xs = np.mgrid[0:480, 0:640]
    depth[(xs - 200) ** 2 + (ys - 150) ** 2 <= 144] = 850
    window = threshold_window(VISION, LIGHT, open_upper=True)
    mirrored = cv2.cvtColor(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR), cv2.COLOR_RGB2HSV)
    kw = {"morph_kernel_px": VISION.morph_kernel_px, "min_red_fraction": 0.7}
    assert len(segment(mirrored, window, mode="improved", depth_mm=depth, **kw).blobs) == 2
    assert len(segment(mirrored, window, mode="improved", **kw).blobs) == 1
    paper = threshold_window(VISION, LIGHT)
    assert len(segment(mirrored, paper, mode="paper", depth_mm=depth, **kw).blobs) == 1


def test_rectangle_and_tape_are_rejected_in_improved_mode():
    hsv = _canvas()
    s, v = expected_sv(VISION.light, LIGHT)
    cv2.rectangle(hsv, (300, 100), (325, 150), (178, int(s), int(v)), -1)  # a red label
    cv2.rectangle(hsv, (400, 300), (520, 306), (2, int(s), int(v)), -1)  # red tape
    seg = _run(hsv, "improved")
    assert seg.blobs == []
    reasons = " ".join(r.reason for r in seg.rejected)
    assert "rectangular" in reasons or "flat colour" in reasons
    assert len(seg.rejected) == 2


def test_turning_berry_is_not_ripe():
    hsv = _canvas()
    _berry(hsv, 200, 150, 12, red_share=0.5)
    seg = _run(hsv)
    assert seg.blobs == []
    assert any("not ripe" in r.reason for r in seg.rejected)


def test_pixel_sizes_scale_with_the_image():
    small, big = _canvas(640, 480), _canvas(1280, 960)
    for k in range(4):
        _berry(small, 100 + 120 * k, 200, 8)
        _berry(big, 200 + 240 * k, 400, 16)
    assert len(_run(small).blobs) == 4
    assert len(_run(big).blobs) == 4


def test_fixed_low_light_window_misses_berries_in_bright_light():
    """Figure 4 on one synthetic image: berries coloured for x = 400 fall outside a window
    fixed at low light, but inside the adaptive one."""
    hsv = _canvas()
    s, v = expected_sv(VISION.light, 400.0)
    for k in range(4):
        cv2.circle(hsv, (100 + 120 * k, 200), 12, (1, int(s), int(v)), -1)
    bgr = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    mirrored = cv2.cvtColor(bgr, cv2.COLOR_RGB2HSV)
    fixed = threshold_window(VISION, 400.0, mode="fixed")
    adaptive = threshold_window(VISION, 400.0, mode="adaptive")
    kw = {"mode": "paper", "morph_kernel_px": 5, "min_red_fraction": 0.7}
    assert len(segment(mirrored, fixed, **kw).blobs) == 0
    assert len(segment(mirrored, adaptive, **kw).blobs) == 4


def test_interior_indices_erode_only_the_masks_not_yet_known():
    disc = (np.add.outer(np.arange(-4, 5) ** 2, np.arange(-4, 5) ** 2) <= 16).astype(np.uint8)
    known = np.array([7, 8, 9], np.intp)
    got = interior_indices([(disc, 10, 20), (disc, 30, 5)], (50, 60), [None, known])
    ys, xs = np.nonzero(interior_mask(disc))
    assert got[0].tolist() == ((ys + 20) * 60 + xs + 10).tolist()  # row by row
    assert got[1] is known
    assert 0 < got[0].size < int(disc.sum())
