"""Segmentation of ripe berries in an HSV image: threshold, morphology, blobs, splitting of
touching berries, shape rejection and a ripeness score.

Two modes (``vision.segmentation``):
- ``paper``: the two-sided window, erosion then dilation with ``morph_kernel_px`` and connected
  components (Xiong et al. 2017), blobs kept by size only;
- ``improved``: closing then opening with a small kernel (thin stems in front of a berry no longer
  cut it in two), holes filled (specular highlights), merged blobs split at their neck with the
  distance transform (the paper's type-B failure), and blobs rejected whose shape cannot be a
  berry (rectangular signs and labels, elongated tape and hoses, ragged leaf edges).

Every pixel size is given for a 640 px wide image and scales with the image width. Masks of the
returned blobs cover their bounding box only (``mask.shape == (y1 - y0, x1 - x0)``). The HSV image
is hue-mirrored (converted with ``COLOR_RGB2HSV`` from BGR, see ``light.mirror_hue``) so the red
window needs one ``inRange`` pass; hue constants below are stated in normal OpenCV hue.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.vision.light import HsvWindow, mirror_hue

SegmentationMode = Literal["paper", "improved"]
#: Images as OpenCV returns them (its stubs type them loosely).
U8 = npt.NDArray[Any]
BoolArray = npt.NDArray[np.bool_]

#: Reference width the pixel constants below are stated for.
REFERENCE_WIDTH_PX = 640
#: Smallest blob worth looking at (a 12 mm berry at 1.1 m is about 25 px).
MIN_BLOB_AREA_PX = 20
#: Improved mode: a blob whose area exceeds this multiple of its inscribed circle may be several
#: berries (one conical berry is about 1.2-1.4, two touching equal berries about 2.4).
SPLIT_AREA_RATIO = 1.65
#: Blobs smaller than this cannot hold two berries of the smallest size at working distance.
SPLIT_MIN_AREA_PX = 60
#: Two distance-transform peaks are separate berries only if the ridge between them dips below
#: this share of the smaller peak (a neck).
NECK_RATIO = 0.4
#: Lobe centres examined per blob (each costs a ridge check).
MAX_PEAK_CANDIDATES = 4
#: A part smaller than this share of the blob after splitting is merged back (not a berry).
MIN_PART_SHARE = 0.12
#: Improved mode with depth: a gap this wide in the sorted depths of a blob separates surfaces
#: (a berry in front of another, a berry against a red thing far behind); the blob is cut there.
DEPTH_STEP_MM = 8.0
#: Shape limits (improved mode): area / minimum-area-rectangle above this is a rectangle
#: (a berry silhouette is about 0.75-0.85); long/short side above this is tape, a hose or a stem.
MAX_RECTANGULARITY = 0.85
MAX_ELONGATION = 2.5
MIN_SOLIDITY = 0.6
#: A curved, lit fruit shows a range of brightness inside its outline (shading, a highlight):
#: the 95th over the 20th percentile of V. Painted labels and signs are flat (about 1.03-1.10).
MIN_SHADING_RANGE = 1.16
#: ...judged only on at least this many interior pixels.
SHADING_MIN_PIXELS = 15
#: Rectangularity is meaningless for tiny blobs (pixelated); only judge blobs at least this big.
RECTANGLE_MIN_AREA_PX = 80
#: "Pale fruit" around a red blob: the unripe shoulders of a turning berry (white-pink-orange):
#: hue between red and yellow, paler (less saturated) and brighter than a ripe berry's mean at
#: this light. Pixels where red blurs into the green calyx are as saturated as the berry and
#: darker, so they do not count.
PALE_HUE = (6, 32)
PALE_S_MIN = 30
PALE_S_OF_RIPE = 0.85
PALE_V_OF_RIPE = 0.95
#: Pale shoulders lie within this many berry diameters of the red part.
PALE_REACH = 0.4


@dataclass(frozen=True, slots=True, eq=False)
class Blob:
    """One berry candidate in image coordinates (pixels, exclusive upper bounds)."""

    bbox_px: tuple[int, int, int, int]
    mask: BoolArray
    area_px: int
    centroid_px: tuple[float, float]
    center_px: tuple[float, float]
    diameter_px: float
    height_px: float
    ripeness: float
    score: float
    split: bool = False


@dataclass(frozen=True, slots=True)
class Rejected:
    """A blob that is not a ripe berry, and why."""

    bbox_px: tuple[int, int, int, int]
    reason: str


@dataclass(frozen=True, slots=True, eq=False)
class Segmentation:
    """What segmentation found: berry candidates, rejected blobs and the cleaned mask."""

    blobs: list[Blob]
    rejected: list[Rejected]
    mask: U8
    timings_ms: dict[str, float] = field(default_factory=dict)


def scale_of(width_px: int) -> float:
    """Pixel-size scale of an image relative to the 640 px reference."""
    return max(0.25, width_px / REFERENCE_WIDTH_PX)


def _odd(n: float) -> int:
    k = max(1, round(n))
    return k if k % 2 == 1 else k + 1


def threshold(hsv: U8, window: HsvWindow, *, mirrored: bool = True) -> U8:
    """The binary mask (0/255) of pixels inside the window (two passes when the hue wraps)."""
    ranges = window.ranges(mirrored=mirrored)
    mask: U8 = cv2.inRange(hsv, ranges[0][0], ranges[0][1])
    for lo, hi in ranges[1:]:
        mask = cv2.bitwise_or(mask, cv2.inRange(hsv, lo, hi))
    return mask


def _morph_kernel_size(mode: SegmentationMode, morph_kernel_px: int, scale: float) -> int:
    """Side of the structuring element :func:`clean_mask` uses."""
    return _odd(morph_kernel_px * scale) if mode == "paper" else _odd(3 * scale)


def clean_mask(mask: U8, mode: SegmentationMode, morph_kernel_px: int, scale: float) -> U8:
    """Morphology: erosion then dilation (paper) or closing then opening (improved)."""
    k = _morph_kernel_size(mode, morph_kernel_px, scale)
    kernel = _disc(k)
    if mode == "paper":
        out: U8 = cv2.dilate(cv2.erode(mask, kernel), kernel)
        return out
    closed = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, kernel)
    opened: U8 = cv2.morphologyEx(closed, cv2.MORPH_OPEN, kernel)
    return opened


def segment(
    hsv: U8,
    window: HsvWindow,
    *,
    mode: SegmentationMode,
    morph_kernel_px: int,
    min_red_fraction: float,
    depth_mm: npt.NDArray[np.uint16] | None = None,
) -> Segmentation:
    """Find berry candidates in ``hsv`` (OpenCV HSV, HxWx3 uint8).

    With ``depth_mm`` (aligned, 0 = no depth) the improved mode also cuts blobs at depth steps,
    which separates a berry from the one behind it even where their colours merge.
    """
    t0 = cv2.getTickCount()
    height, width = hsv.shape[:2]
    scale = scale_of(width)
    raw = threshold(hsv, window)
    t1 = cv2.getTickCount()
    # Morphology and contours only on the rows holding thresholded pixels (usually a band of
    # the image), grown by more than the morphology can reach: the result is identical to the
    # whole-image one, as everything outside stays 0. (Finding the rows is a cheap row-wise
    # maximum; a column bound would cost a slow column-wise pass.)
    mask = np.zeros_like(raw)
    rows = np.flatnonzero(cv2.reduce(raw, 1, cv2.REDUCE_MAX).ravel())
    contours: Sequence[U8] = ()
    if rows.size:
        margin = _morph_kernel_size(mode, morph_kernel_px, scale) + 2
        cy0, cy1 = max(0, int(rows[0]) - margin), min(height, int(rows[-1]) + 1 + margin)
        crop = clean_mask(raw[cy0:cy1], mode, morph_kernel_px, scale)
        mask[cy0:cy1] = crop
    t2 = cv2.getTickCount()
    if rows.size:
        contours, _ = cv2.findContours(
            crop, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE, offset=(0, cy0)
        )
    t3 = cv2.getTickCount()
    min_area = MIN_BLOB_AREA_PX * scale * scale
    max_side = 0.6 * max(width, height)
    blobs: list[Blob] = []
    rejected: list[Rejected] = []
    pale = _pale_bounds(window)
    for contour in contours:
        x, y, w, h = cv2.boundingRect(contour)
        if w * h < min_area:
            continue
        bbox = (x, y, x + w, y + h)
        if max(w, h) > max_side:
            rejected.append(Rejected(bbox, "too large for a berry in this image"))
            continue
        filled = np.zeros((h, w), np.uint8)
        cv2.drawContours(filled, [contour], -1, 1, thickness=cv2.FILLED, offset=(-x, -y))
        if mode == "paper":
            # The paper's blob: the mask's pixels (holes stay holes).
            component = (filled & (mask[y : y + h, x : x + w] > 0)).astype(bool)
            parts: list[tuple[BoolArray, tuple[int, int], bool, U8 | None]] = [
                (component, (x, y), False, contour)
            ]
        else:
            component = filled.view(bool)  # holes (highlights) filled
            # Its 4-connected interior (cv2.erode's border: outside the box counts as inside),
            # shared by the depth layers and the shading test of the whole blob.
            interior = cv2.erode(filled, _CROSS)
            layers = (
                _split_by_depth(component, depth_mm[y : y + h, x : x + w], (x, y), interior)
                if depth_mm is not None and w * h >= SPLIT_MIN_AREA_PX * scale * scale
                else [(component, (x, y), False)]
            )
            parts = []  # (mask, origin, was split, outline if still the whole blob)
            for layer, layer_origin, by_depth in layers:
                for piece, piece_origin, by_shape in _split(layer, layer_origin, scale):
                    whole = not (by_depth or by_shape)
                    parts.append((piece, piece_origin, not whole, contour if whole else None))
        for part, origin, was_split, outline in parts:
            _describe(
                part, origin, was_split, outline, hsv, mode, window, pale, scale, min_area,
                min_red_fraction, blobs, rejected,
                interior if mode == "improved" and outline is not None else None,
            )  # fmt: skip
    t4 = cv2.getTickCount()
    f = 1000.0 / cv2.getTickFrequency()
    return Segmentation(
        blobs,
        rejected,
        mask,
        {
            "threshold": (t1 - t0) * f,
            "morphology": (t2 - t1) * f,
            "components": (t3 - t2) * f,
            "blobs": (t4 - t3) * f,
        },
    )


def _split_by_depth(
    component: BoolArray,
    depth: npt.NDArray[np.uint16],
    origin: tuple[int, int],
    interior_u8: U8 | None = None,
) -> list[tuple[BoolArray, tuple[int, int], bool]]:
    """Cut a blob into depth layers: its valid depths sorted, split wherever consecutive values
    jump by more than ``DEPTH_STEP_MM``; pixels without depth join the nearest layer.

    ``interior_u8``: the blob's mask eroded with ``_CROSS`` (0/1), if already computed."""
    # Depths on the outline mix the berry with what is behind it: judge the interior only.
    if interior_u8 is None:
        interior_u8 = cv2.erode(component.view(np.uint8), _CROSS)
    interior = interior_u8.view(bool)
    values = depth[interior]
    values = values[values > 0]
    n_valid = values.size
    if n_valid < 8:
        return [(component, origin, False)]
    ordered_mm = np.sort(values)
    # Most blobs are one surface: the largest step of the sorted integer depths says so cheaply.
    if int((ordered_mm[1:] - ordered_mm[:-1]).max()) <= DEPTH_STEP_MM:
        return [(component, origin, False)]
    ordered = ordered_mm.astype(np.float32)
    gaps = np.flatnonzero(np.diff(ordered) > DEPTH_STEP_MM)
    edges = [float(ordered[0]) - 1.0] + [float(ordered[g] + ordered[g + 1]) / 2 for g in gaps]
    edges.append(float(ordered[-1]) + 1.0)
    area = cv2.countNonZero(component.view(np.uint8))
    layer_masks = []
    # The edges are (half-)integers: comparing the integer depths with them directly is exact.
    for lo, hi in itertools.pairwise(edges):
        layer = interior & (depth > lo) & (depth <= hi)
        if np.count_nonzero(layer) >= MIN_PART_SHARE * n_valid:
            layer_masks.append(layer)
    if len(layer_masks) < 2:
        return [(component, origin, False)]
    ys, xs = np.nonzero(component)
    # Each pixel joins the nearest layer (the first on ties, as argmin picks).
    dists = np.stack(
        [
            cv2.distanceTransform((~layer).view(np.uint8), cv2.DIST_L2, 3)[ys, xs]
            for layer in layer_masks
        ]
    )
    owner = np.argmin(dists, axis=0).astype(np.int64)
    pieces: list[tuple[BoolArray, tuple[int, int], bool]] = []
    for piece, piece_origin, _ in _pieces(ys, xs, owner, len(layer_masks), origin, area):
        # A layer may be several objects at one depth: keep its connected parts apart.
        n, labels, stats, _ = cv2.connectedComponentsWithStats(
            piece.astype(np.uint8), connectivity=8
        )
        for i in range(1, n):
            if stats[i, cv2.CC_STAT_AREA] < MIN_PART_SHARE * area:
                continue
            x, y, w, h = (int(v) for v in stats[i, :4])
            sub = labels[y : y + h, x : x + w] == i
            pieces.append((sub, (piece_origin[0] + x, piece_origin[1] + y), True))
    return pieces or [(component, origin, False)]


def _pieces(
    ys: npt.NDArray[np.intp],
    xs: npt.NDArray[np.intp],
    owner: npt.NDArray[np.int64],
    count: int,
    origin: tuple[int, int],
    area: int,
) -> list[tuple[BoolArray, tuple[int, int], bool]]:
    """Cropped masks of the pixels owned by each of ``count`` pieces."""
    parts: list[tuple[BoolArray, tuple[int, int], bool]] = []
    for k in range(count):
        sel = owner == k
        if np.count_nonzero(sel) < MIN_PART_SHARE * area:
            continue
        py, px = ys[sel], xs[sel]
        y0, y1, x0, x1 = int(py.min()), int(py.max()) + 1, int(px.min()), int(px.max()) + 1
        part = np.zeros((y1 - y0, x1 - x0), dtype=bool)
        part[py - y0, px - x0] = True
        parts.append((part, (origin[0] + x0, origin[1] + y0), True))
    return parts


def _split(
    component: BoolArray, origin: tuple[int, int], scale: float
) -> list[tuple[BoolArray, tuple[int, int], bool]]:
    """Split a blob of touching berries at its necks (distance-transform peaks)."""
    m8 = component.view(np.uint8)
    area = cv2.countNonZero(m8)
    if area < SPLIT_MIN_AREA_PX * scale * scale:
        return [(component, origin, False)]
    padded = cv2.copyMakeBorder(m8, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    dist = cv2.distanceTransform(padded, cv2.DIST_L2, 3)[1:-1, 1:-1]
    r_max = float(cv2.minMaxLoc(dist)[1])
    if r_max < 2.0 * scale or area < SPLIT_AREA_RATIO * math.pi * r_max * r_max:
        return [(component, origin, False)]
    peaks = _peaks(dist, r_max)
    if len(peaks) < 2:
        return [(component, origin, False)]
    ys, xs = np.nonzero(component)
    # Each pixel goes to the peak whose inscribed circle it is "deepest" in (a power diagram).
    cost = np.stack([np.hypot(xs - px, ys - py) - r for px, py, r in peaks])
    owner = np.argmin(cost, axis=0).astype(np.int64)
    parts = _pieces(ys, xs, owner, len(peaks), origin, area)
    return parts or [(component, origin, False)]


def _peaks(dist: U8, r_max: float) -> list[tuple[float, float, float]]:
    """Centres (x, y, radius) of inscribed circles that are separate lobes of the blob."""
    k = _odd(max(3.0, r_max * 0.6))
    local_max = (dist >= cv2.dilate(dist, _square(k))) & (dist >= 0.45 * r_max)
    ys, xs = np.nonzero(local_max)
    values = dist[ys, xs]
    order = np.argsort(-values).tolist()
    # Python lists: the loop reads a handful of candidates, numpy scalars cost more than lists.
    xl, yl, vl = xs.tolist(), ys.tolist(), values.tolist()
    accepted: list[tuple[float, float, float]] = []
    ridge_checks = 0
    for j in order:
        x, y, r = float(xl[j]), float(yl[j]), vl[j]
        # Plateaus give many maxima inside one lobe: skip those inside an accepted circle.
        if any(math.hypot(x - ax, y - ay) < max(r, ar) for ax, ay, ar in accepted):
            continue
        ridge_checks += 1
        if ridge_checks > MAX_PEAK_CANDIDATES:
            break
        if all(
            _ridge_min(dist, (ax, ay), (x, y)) <= NECK_RATIO * min(r, ar) for ax, ay, ar in accepted
        ):
            accepted.append((x, y, r))
        if len(accepted) >= 4:
            break
    return accepted


def _ridge_min(
    dist: npt.NDArray[np.float32], a: tuple[float, float], b: tuple[float, float]
) -> float:
    """Smallest distance-transform value on the straight line between two peaks."""
    n = max(2, int(math.hypot(b[0] - a[0], b[1] - a[1])) + 1)
    # Both coordinates at once, in float32 as before: start + step * s, rounded.
    start = np.array([[a[0]], [a[1]]], dtype=np.float32)
    step = np.array([[b[0] - a[0]], [b[1] - a[1]]], dtype=np.float32)
    pts = np.rint(start + step * _unit_steps(n)).astype(np.intp)
    return float(dist[pts[1], pts[0]].min())


@functools.lru_cache(maxsize=256)
def _unit_steps(n: int) -> npt.NDArray[np.float32]:
    """``n`` evenly spaced float32 values from 0 to 1 (cached; read-only)."""
    s = (np.arange(n, dtype=np.float32) / (n - 1)).astype(np.float32, copy=False)
    s.setflags(write=False)
    return s


@functools.lru_cache(maxsize=64)
def _square(size: int) -> U8:
    """A square structuring element (cached; never written to)."""
    return np.ones((size, size), np.uint8)


def _describe(
    part: BoolArray,
    origin: tuple[int, int],
    was_split: bool,
    outline: U8 | None,
    hsv: U8,
    mode: SegmentationMode,
    window: HsvWindow,
    pale: tuple[U8, U8],
    scale: float,
    min_area: float,
    min_red_fraction: float,
    blobs: list[Blob],
    rejected: list[Rejected],
    interior: U8 | None = None,
) -> None:
    """Measure one part, reject it or append it as a Blob.

    ``outline`` is the part's contour in image coordinates when it is a whole blob (else None);
    ``interior`` its mask eroded with ``_CROSS`` when already computed.
    """
    h, w = part.shape
    x0, y0 = origin
    bbox = (x0, y0, x0 + w, y0 + h)
    m8 = part.view(np.uint8)
    area = cv2.countNonZero(m8)
    if area < min_area:
        rejected.append(Rejected(bbox, "too small"))
        return
    if outline is None:
        contours, _ = cv2.findContours(m8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        outline = max(contours, key=cv2.contourArea)
    (_, _), (rw, rh), _ = cv2.minAreaRect(outline)
    short, long_ = max(1.0, min(rw, rh) + 1), max(1.0, max(rw, rh) + 1)
    rectangularity = area / (short * long_)
    elongation = long_ / short
    hull = cv2.convexHull(outline)
    # Contour areas run through pixel centres: add half the perimeter to compare with pixels.
    hull_area = cv2.contourArea(hull) + 0.5 * cv2.arcLength(hull, True) + 1.0
    solidity = min(1.0, area / hull_area)
    if mode == "improved":
        if area >= RECTANGLE_MIN_AREA_PX * scale * scale and rectangularity > MAX_RECTANGULARITY:
            rejected.append(Rejected(bbox, "rectangular (a sign or label, not a berry)"))
            return
        if elongation > MAX_ELONGATION:
            rejected.append(Rejected(bbox, "elongated (not a berry)"))
            return
        if solidity < MIN_SOLIDITY:
            rejected.append(Rejected(bbox, "ragged outline (not a berry)"))
            return
        if _shading_range(m8, origin, hsv, interior) < MIN_SHADING_RANGE:
            rejected.append(Rejected(bbox, "flat colour (painted, not a curved fruit)"))
            return
    # The widest horizontal section is the berry's centre (scene convention).
    # Row widths, smoothed [1/4, 1/2, 1/4]: in Python, as the rows are few (the sums are
    # quarter-integers, exact in any float); the 0.92 threshold in float32 as numpy would have it.
    row_px = cv2.reduce(m8, 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel().tolist()
    widths = row_px
    if h >= 3:
        widths = [
            widths[0],
            *(
                0.5 * b + 0.25 * (a + c)
                for a, b, c in zip(widths[:-2], widths[1:-1], widths[2:], strict=True)
            ),
            widths[-1],
        ]
    cut = float(np.float32(0.92) * np.float32(max(widths)))
    widest = [i for i, v in enumerate(widths) if v >= cut]
    r0, r1 = widest[0], widest[-1] + 1
    # Column centre of the widest band: its first moment over its pixel count (integer sums,
    # as cv2.moments would give them, from the column counts).
    band_cols = cv2.reduce(m8[r0:r1], 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel().tolist()
    center_u = sum(i * c for i, c in enumerate(band_cols)) / max(1, sum(band_cols))
    center_v = sum(widest) / len(widest)
    ripeness = _ripeness(m8, origin, area, hsv, pale, short, center_v)
    if ripeness < min_red_fraction:
        rejected.append(Rejected(bbox, f"not ripe (red fraction {ripeness:.2f})"))
        return
    # Centroid from the row and column counts (the moments m10/m00, m01/m00).
    col_px = cv2.reduce(m8, 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel().tolist()
    centroid = (
        x0 + sum(i * c for i, c in enumerate(col_px)) / area,
        y0 + sum(i * c for i, c in enumerate(row_px)) / area,
    )
    # Score: how berry-like the outline is (solid, not elongated), in [0, 1].
    score = solidity * min(1.0, max(0.2, 1.6 - 0.3 * elongation))
    blobs.append(
        Blob(
            bbox_px=bbox,
            mask=part,
            area_px=area,
            centroid_px=centroid,
            center_px=(x0 + center_u, y0 + center_v),
            diameter_px=float(short),
            height_px=float(long_),
            ripeness=ripeness,
            score=round(score, 3),
            split=was_split,
        )
    )


def _shading_range(m8: U8, origin: tuple[int, int], hsv: U8, interior: U8 | None = None) -> float:
    """Brightness range inside the outline (95th / 20th percentile of V), inf if too small.

    ``interior``: ``m8`` eroded with ``_CROSS``, if already computed."""
    if interior is None:
        interior = cv2.erode(m8, _CROSS)
    h, w = m8.shape
    x0, y0 = origin
    v = hsv[y0 : y0 + h, x0 : x0 + w, 2][interior.view(bool)]
    if v.size < SHADING_MIN_PIXELS:
        return math.inf
    k_lo, k_hi = int(0.2 * (v.size - 1)), int(0.95 * (v.size - 1))
    v = np.partition(v, (k_lo, k_hi))  # the two order statistics, without a full sort
    lo, hi = int(v[k_lo]), int(v[k_hi])
    return hi / max(lo, 1)


_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


@functools.lru_cache(maxsize=64)
def _disc(size: int) -> U8:
    """An elliptical structuring element (cached; never written to)."""
    k: U8 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    return k


def _pale_bounds(window: HsvWindow) -> tuple[U8, U8]:
    """``inRange`` bounds (mirrored hue) of pale fruit at the window's light level."""
    s_max = max(PALE_S_MIN + 10.0, PALE_S_OF_RIPE * window.s_mean)
    v_min = PALE_V_OF_RIPE * window.v_mean
    h_lo, h_hi = round(mirror_hue(PALE_HUE[1])), round(mirror_hue(PALE_HUE[0]))
    return (
        np.array([h_lo, PALE_S_MIN, min(255, round(v_min))], np.uint8),
        np.array([h_hi, min(255, round(s_max)), 255], np.uint8),
    )


def _ripeness(
    m8: U8,
    origin: tuple[int, int],
    area: int,
    hsv: U8,
    pale_bounds: tuple[U8, U8],
    diameter_px: float,
    center_v: float,
) -> float:
    """Share of the fruit that is red: red pixels over red plus the pale fruit joined to them.

    Strawberries ripen from the tip upwards, so the pale shoulders of a turning berry sit above
    its red part (above its widest section, within its width and ``PALE_REACH`` diameters);
    pale neighbours beside or below it are not its shoulders.
    """
    h, w = m8.shape
    x0, y0 = origin
    height, width = hsv.shape[:2]
    reach = int(PALE_REACH * diameter_px) + 1
    # Only the band above the widest section, within the berry's width, can hold its shoulders.
    rx0, rx1 = max(0, x0 - 1), min(width, x0 + w + 1)
    ry0, ry1 = max(0, y0 - reach), min(height, y0 + round(center_v))
    if ry0 >= ry1:
        return 1.0
    pale = cv2.inRange(hsv[ry0:ry1, rx0:rx1], pale_bounds[0], pale_bounds[1])
    if not cv2.countNonZero(pale):
        return 1.0
    red = np.zeros(pale.shape, np.uint8)
    oy, ox = y0 - ry0, x0 - rx0  # the blob's origin in the band (oy >= 0 as ry0 <= y0)
    rows = min(h, ry1 - ry0 - oy)
    red[oy : oy + rows, ox : ox + w] = m8[:rows]
    near = cv2.dilate(red, _disc(2 * reach + 1))
    # Pale pixels near the red part and not in it; all three masks hold 0/1 from here on.
    pale = cv2.subtract(cv2.bitwise_and(pale, near), red)
    if not cv2.countNonZero(pale):
        return 1.0
    # Only pale pixels connected to the red part belong to this fruit.
    n_labels, labels, stats, _ = cv2.connectedComponentsWithStats(
        cv2.bitwise_or(pale, red), connectivity=8
    )
    lab_lo, lab_hi, _, _ = cv2.minMaxLoc(labels, mask=red)
    if lab_lo == lab_hi != 0:
        # The red part lies in one component (the usual case): its pale pixels are the rest.
        pale_count = int(stats[int(lab_lo), cv2.CC_STAT_AREA]) - cv2.countNonZero(red)
    else:
        own = np.zeros(n_labels, bool)
        own[labels[red.view(bool)]] = True
        own[0] = False
        pale_count = int(np.count_nonzero(own[labels[pale.view(bool)]]))
    return round(area / (area + pale_count), 3)
