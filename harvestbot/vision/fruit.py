"""The whole fruit around a red blob in a photograph (no depth): its box and its red fraction.

The ripe-red window finds a berry's lit red flesh; its shaded flanks (red, but darker and less
saturated than the window allows) and its pale unripe parts (white-green-pink shoulders of a
turning berry, in any direction, since a photograph can show the berry from any side) belong to
the same fruit when they touch the red part and lie within ``REACH`` of its diameter. The box is
the fruit's, so a berry split into a lit half and a shaded half, or a turning berry, gets one box
round the whole of it; the ripeness is the red share of that fruit.

The HSV image is hue-mirrored (``light.mirror_hue``): red sits at 120, so every range below is a
single ``inRange`` band. Hue constants are stated in normal OpenCV hue.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.vision.light import HsvWindow, mirror_hue

U8 = npt.NDArray[Any]

#: The fruit extends at most this share of the red part's diameter beyond it.
REACH = 0.45
#: Shaded red flesh: hue within this of red (normal hue 0), at least this saturated and bright.
WEAK_RED_HALF_HUE = 12
WEAK_RED_S_MIN = 70
WEAK_RED_V_MIN = 30
#: Pale fruit (unripe shoulders, white or greenish-white berries): normal hue range, saturation
#: below this share of the ripe mean, brightness at least this share of the ripe mean.
PALE_HUE = (6, 30)
PALE_S_MIN = 15
PALE_S_OF_RIPE = 0.6
PALE_V_OF_RIPE = 1.0
#: Pale in the broad sense (normal hue range, saturation share of the ripe mean at most,
#: brightness share of the ripe mean at least).
BROAD_PALE_HUE = (8, 26)
BROAD_PALE_S_MIN = 20
BROAD_PALE_S_OF_RIPE = 0.75
BROAD_PALE_V_OF_RIPE = 0.85
#: The ring round the fruit judged for context: this share of its diameter wide (at least 2 px).
RING = 0.25
#: Foliage: normal hue range, saturation floor; dark: brightness below this.
GREEN_HUE = (35, 90)
GREEN_S_MIN = 40
DARK_V_MAX = 45
#: Highlight: saturation below and brightness above these.
HIGHLIGHT_S_MAX = 60
HIGHLIGHT_V_MIN = 190


@dataclass(frozen=True, slots=True)
class Fruit:
    """The fruit round a red blob: box (exclusive), mask over the box, pixel counts."""

    bbox_px: tuple[int, int, int, int]
    mask: npt.NDArray[np.bool_]
    red_px: int
    fruit_px: int
    #: The ring round the fruit (``RING`` of its diameter wide): shares of it that are reddish
    #: (the fruit is the edge of a larger red thing), green (foliage) and dark.
    ring_red: float
    ring_green: float
    ring_dark: float
    #: Inside the fruit's box: the share of near-white pixels (specular highlights).
    highlight: float
    #: Near the red flesh (within ``REACH``): the share of pale-ish pixels in a broader sense
    #: than the fruit's (``BROAD_PALE_*``: yellow-white shoulders of a turning berry, but also
    #: soil or a flower), over red + those: evidence for the refiner, not the ripeness.
    broad_pale: float
    #: Mean saturation and brightness of the red pixels, and the brightness spread (sd / mean).
    s_mean: float
    v_mean: float
    v_spread: float

    @property
    def ripeness(self) -> float:
        """Red share of the fruit."""
        return round(self.red_px / max(1, self.fruit_px), 3)


Bounds = tuple[U8, U8]


def colour_bounds(window: HsvWindow) -> tuple[Bounds, Bounds, Bounds]:
    """``inRange`` bounds (mirrored hue) of shaded red flesh, of pale fruit and of pale-ish
    things in the broad sense at this light."""
    red = round(mirror_hue(0.0))
    weak = (
        np.array([red - WEAK_RED_HALF_HUE, WEAK_RED_S_MIN, WEAK_RED_V_MIN], np.uint8),
        np.array([red + WEAK_RED_HALF_HUE, 255, 255], np.uint8),
    )
    s_max = max(PALE_S_MIN + 10.0, PALE_S_OF_RIPE * window.s_mean)
    v_min = min(250.0, PALE_V_OF_RIPE * window.v_mean)
    pale = (
        np.array([round(mirror_hue(PALE_HUE[1])), PALE_S_MIN, round(v_min)], np.uint8),
        np.array([round(mirror_hue(PALE_HUE[0])), min(255, round(s_max)), 255], np.uint8),
    )
    broad = (
        np.array(
            [
                round(mirror_hue(BROAD_PALE_HUE[1])),
                BROAD_PALE_S_MIN,
                min(250, round(BROAD_PALE_V_OF_RIPE * window.v_mean)),
            ],
            np.uint8,
        ),
        np.array(
            [
                round(mirror_hue(BROAD_PALE_HUE[0])),
                min(255, max(BROAD_PALE_S_MIN + 10, round(BROAD_PALE_S_OF_RIPE * window.s_mean))),
                255,
            ],
            np.uint8,
        ),
    )
    return weak, pale, broad


def whole_fruit(
    red: npt.NDArray[np.bool_],
    origin: tuple[int, int],
    hsv: U8,
    bounds: tuple[Bounds, Bounds, Bounds],
    diameter_px: float,
    owners: npt.NDArray[np.int32] | None = None,
    own_label: int = 0,
) -> Fruit:
    """The fruit joined to the red blob ``red`` (a mask over its box at ``origin``).

    ``owners``: an image of the candidates' labels (0 none) and ``own_label`` this blob's: a
    pixel nearer to another candidate than to this one is not this fruit's (two touching
    berries stay two)."""
    h, w = red.shape
    x0, y0 = origin
    height, width = hsv.shape[:2]
    reach = int(max(REACH, RING) * diameter_px) + 2
    rx0, ry0 = max(0, x0 - reach), max(0, y0 - reach)
    rx1, ry1 = min(width, x0 + w + reach), min(height, y0 + h + reach)
    roi = hsv[ry0:ry1, rx0:rx1]
    (wlo, whi), (plo, phi), (blo, bhi) = bounds
    weak = cv2.inRange(roi, wlo, whi)
    pale = cv2.inRange(roi, plo, phi)
    core = np.zeros(roi.shape[:2], np.uint8)
    ox, oy = x0 - rx0, y0 - ry0
    core[oy : oy + h, ox : ox + w] = red.view(np.uint8)
    away = cv2.distanceTransform(core ^ 1, cv2.DIST_L2, cv2.DIST_MASK_5)
    near = (away <= REACH * diameter_px + 1).view(np.uint8)
    if owners is not None:
        others = owners[ry0:ry1, rx0:rx1]
        others = ((others != 0) & (others != own_label)).view(np.uint8)
        if others.any():
            to_other = cv2.distanceTransform(others ^ 1, cv2.DIST_L2, cv2.DIST_MASK_5)
            near &= (away < to_other).view(np.uint8)
    reddish = (weak > 0).view(np.uint8) & near | core
    fruit = ((pale > 0).view(np.uint8) & near) | reddish
    n, labels = cv2.connectedComponents(fruit, connectivity=8)
    own = np.zeros(n, bool)
    own[labels[core.view(bool)]] = True
    own[0] = False
    whole = own[labels]
    mask = whole & reddish.view(bool)
    red_px = int(np.count_nonzero(mask))
    fruit_px = int(np.count_nonzero(whole))
    m8 = mask.view(np.uint8)
    bx, by, bw, bh = cv2.boundingRect(m8)
    # Broad pale joined to the red flesh (through itself), not merely near it.
    joined = ((cv2.inRange(roi, blo, bhi) > 0).view(np.uint8) & near) | m8
    nb, blabels = cv2.connectedComponents(joined, connectivity=8)
    touching = np.zeros(nb, bool)
    touching[blabels[mask]] = True
    touching[0] = False
    broad = int(np.count_nonzero(touching[blabels])) - red_px
    # Context: the ring just outside the fruit.
    ring_w = max(2.0, RING * diameter_px)
    outside = cv2.distanceTransform(whole.view(np.uint8) ^ 1, cv2.DIST_L2, cv2.DIST_MASK_5)
    ring = (outside > 0) & (outside <= ring_w)
    n_ring = max(1, int(np.count_nonzero(ring)))
    hue, sat, val = roi[..., 0], roi[..., 1], roi[..., 2]
    g_lo, g_hi = sorted((round(mirror_hue(GREEN_HUE[0])), round(mirror_hue(GREEN_HUE[1]))))
    green = (hue >= g_lo) & (hue <= g_hi) & (sat >= GREEN_S_MIN) & (val > DARK_V_MAX)
    box = (slice(by, by + bh), slice(bx, bx + bw))
    bright = (sat[box] < HIGHLIGHT_S_MAX) & (val[box] > HIGHLIGHT_V_MIN)
    s_red, v_red = sat[mask].astype(np.float64), val[mask].astype(np.float64)
    v_mean = float(v_red.mean()) if v_red.size else 0.0
    return Fruit(
        (rx0 + bx, ry0 + by, rx0 + bx + bw, ry0 + by + bh),
        mask[box].copy(),
        red_px,
        fruit_px,
        ring_red=float(np.count_nonzero(ring & (weak > 0))) / n_ring,
        ring_green=float(np.count_nonzero(ring & green)) / n_ring,
        ring_dark=float(np.count_nonzero(ring & (val <= DARK_V_MAX))) / n_ring,
        highlight=float(np.count_nonzero(bright)) / max(1, bw * bh),
        broad_pale=broad / max(1, red_px + broad),
        s_mean=float(s_red.mean()) if s_red.size else 0.0,
        v_mean=v_mean,
        v_spread=float(v_red.std()) / max(1.0, v_mean) if v_red.size else 0.0,
    )
