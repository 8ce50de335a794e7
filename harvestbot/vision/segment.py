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
    #: Image indices (``row * image width + column``) of its interior's pixels (the mask eroded
    #: with a 3x3 cross), row by row, when segmentation found them.
    interior: npt.NDArray[np.intp] | None = None


@dataclass(frozen=True, slots=True)
class Rejected:
    """A blob that is not a ripe berry, and why."""

    bbox_px: tuple[int, int, int, int]
    reason: str


@dataclass(frozen=True, slots=True, eq=False)
class Segmentation:
    """What segmentation found: berry candidates, rejected blobs and the cleaned mask.

    The cleaned mask is kept for the band of rows that held thresholded pixels
    (``band`` from row ``band_y0``); :attr:`mask` builds the whole-image mask on request.
    """

    blobs: list[Blob]
    rejected: list[Rejected]
    band: U8
    band_y0: int
    image_shape: tuple[int, int]
    timings_ms: dict[str, float] = field(default_factory=dict)

    @property
    def mask(self) -> U8:
        """The cleaned mask (0/255) of the whole image."""
        out = np.zeros(self.image_shape, np.uint8)
        out[self.band_y0 : self.band_y0 + self.band.shape[0]] = self.band
        return out


@dataclass(slots=True, eq=False)
class _Part:
    """A berry candidate on its way through the tests; ``mask`` covers its box.

    ``key`` orders blobs and rejections as the contours and their parts were found.
    """

    mask: BoolArray
    x0: int
    y0: int
    key: int
    split: bool = False
    #: The contour in image coordinates while the part is a whole blob (else found when needed).
    outline: U8 | None = None
    #: The whole blob's mask with a one-pixel zero border (0/1), while the part is one.
    canvas: U8 | None = None
    #: The mask eroded with ``_CROSS`` (0/1) and the image indices of its pixels, when known.
    interior: U8 | None = None
    interior_index: npt.NDArray[np.intp] | None = None
    area: int = 0
    short: float = 0.0
    long_: float = 0.0
    score: float = 0.0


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
    rows = np.flatnonzero(cv2.reduce(raw, 1, cv2.REDUCE_MAX).ravel())
    cy0, band = 0, raw[:0]
    contours: Sequence[U8] = ()
    if rows.size:
        margin = _morph_kernel_size(mode, morph_kernel_px, scale) + 2
        cy0, cy1 = max(0, int(rows[0]) - margin), min(height, int(rows[-1]) + 1 + margin)
        band = clean_mask(raw[cy0:cy1], mode, morph_kernel_px, scale)
    t2 = cv2.getTickCount()
    if rows.size:
        contours, _ = cv2.findContours(
            band, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE, offset=(0, cy0)
        )
    t3 = cv2.getTickCount()
    rejected: list[tuple[int, Rejected]] = []
    parts = _candidates(
        contours, band, cy0, hsv.shape[:2], mode, scale, depth_mm, rejected
    )  # fmt: skip
    blobs = _describe(parts, hsv, mode, window, scale, min_red_fraction, rejected)
    rejected.sort(key=lambda kr: kr[0])
    t4 = cv2.getTickCount()
    f = 1000.0 / cv2.getTickFrequency()
    return Segmentation(
        blobs,
        [r for _, r in rejected],
        band,
        cy0,
        (height, width),
        {
            "threshold": (t1 - t0) * f,
            "morphology": (t2 - t1) * f,
            "components": (t3 - t2) * f,
            "blobs": (t4 - t3) * f,
        },
    )


def _candidates(
    contours: Sequence[U8],
    band: U8,
    band_y0: int,
    image_shape: tuple[int, int],
    mode: SegmentationMode,
    scale: float,
    depth_mm: npt.NDArray[np.uint16] | None,
    rejected: list[tuple[int, Rejected]],
) -> list[_Part]:
    """The blobs of the external contours, cut into parts (improved mode: depth layers and
    necks); blobs too large for a berry go to ``rejected``."""
    min_area = MIN_BLOB_AREA_PX * scale * scale
    max_side = 0.6 * max(image_shape)
    parts: list[_Part] = []
    wholes: list[tuple[_Part, U8]] = []  # improved: (the whole blob, its zero-padded canvas)
    key = 0  # (blob number << 16) | part number
    for contour in contours:
        x, y, w, h = cv2.boundingRect(contour)
        if w * h < min_area:
            continue
        key += 1 << 16
        if max(w, h) > max_side:
            bbox = (x, y, x + w, y + h)
            rejected.append((key, Rejected(bbox, "too large for a berry in this image")))
            continue
        # The filled outline on a canvas with a zero border (the distance transform wants one).
        canvas = np.zeros((h + 2, w + 2), np.uint8)
        cv2.drawContours(canvas, [contour], -1, 1, thickness=cv2.FILLED, offset=(1 - x, 1 - y))
        filled = canvas[1:-1, 1:-1]
        if mode == "paper":
            # The paper's blob: the mask's pixels (holes stay holes).
            crop = band[y - band_y0 : y - band_y0 + h, x : x + w]
            component = cv2.bitwise_and(filled, crop).view(bool)
            parts.append(_Part(component, x, y, key, outline=contour))
            continue
        # Holes (highlights) filled. Its 4-connected interior (cv2.erode's border: outside the
        # box counts as inside) serves the depth layers and the shading test of the whole blob.
        whole = _Part(filled.view(bool), x, y, key, outline=contour, canvas=canvas)
        whole.area = cv2.countNonZero(filled)
        whole.interior = cv2.erode(filled, _CROSS)
        wholes.append((whole, canvas))
    if mode == "paper":
        return parts
    # The interiors' image indices, all at once (the depth layers and shading read them).
    index, counts = pixel_index([_flat_pixels(w, True) for w, _ in wholes], image_shape[1])
    for (whole, _), own in zip(wholes, _runs(index, counts), strict=True):
        whole.interior_index = own
    layered = (
        _layered_depths(wholes, index, counts, depth_mm, scale)
        if depth_mm is not None
        else [None] * len(wholes)
    )
    for (whole, canvas), ordered in zip(wholes, layered, strict=True):
        origin = (whole.x0, whole.y0)
        layers = (
            [(whole.mask, origin, False)]
            if ordered is None or depth_mm is None
            else _split_by_depth(whole, depth_mm, ordered)
        )
        k = whole.key
        for layer, layer_origin, by_depth in layers:
            pieces = (
                _split(layer, layer_origin, scale)
                if by_depth
                else _split(layer, layer_origin, scale, canvas, whole.area)
            )
            for piece, (px, py), by_shape in pieces:
                if by_depth or by_shape:
                    parts.append(_Part(piece, px, py, k, split=True))
                else:
                    whole.key = k
                    parts.append(whole)
                k += 1
    return parts


def _layered_depths(
    wholes: Sequence[tuple[_Part, U8]],
    index: npt.NDArray[np.intp],
    counts: list[int],
    depth_mm: npt.NDArray[np.uint16],
    scale: float,
) -> list[npt.NDArray[np.int32] | None]:
    """For each blob: the sorted valid depths of its interior when they fall into at least two
    layers (gaps of more than ``DEPTH_STEP_MM``, each layer at least ``MIN_PART_SHARE`` of the
    valid samples), else None. Depths on the outline mix the berry with what is behind it,
    hence the interior; blobs too small to hold two berries are not layered.

    All blobs at once: their interior depths (``index``, ``counts``: the interiors' image
    indices, concatenated) sorted by (blob, depth) in one pass.
    """
    n = len(wholes)
    out: list[npt.NDArray[np.int32] | None] = [None] * n
    if not n:
        return out
    min_area = SPLIT_MIN_AREA_PX * scale * scale
    picked = [p.mask.size >= min_area for p, _ in wholes]
    if not any(picked):
        return out
    ids = np.repeat(np.arange(n, dtype=np.uint32), counts)
    values = depth_mm.reshape(-1).take(index)
    valid = (values > 0) & np.repeat(picked, counts)
    # One sort over (blob, depth): each blob's valid depths, ascending, in one run.
    key = np.sort((ids[valid] << 16) | values[valid])
    blob = key >> 16
    ordered = (key & 0xFFFF).astype(np.int32)
    n_valid = np.bincount(blob, minlength=n)
    starts = np.cumsum(n_valid) - n_valid
    step = np.flatnonzero((blob[1:] == blob[:-1]) & (ordered[1:] - ordered[:-1] > DEPTH_STEP_MM))
    if not step.size:
        return out
    # Layers: the runs between a blob's start and its gaps; count those big enough.
    bounds = np.sort(np.concatenate([starts[n_valid > 0], step + 1]))
    run = np.diff(np.append(bounds, key.size))
    run_blob = blob[bounds]
    big = run >= MIN_PART_SHARE * n_valid[run_blob]
    n_big = np.bincount(run_blob[big], minlength=n)
    for i in np.flatnonzero((n_big >= 2) & (n_valid >= 8)).tolist():
        out[i] = ordered[starts[i] : starts[i] + n_valid[i]]
    return out


def _split_by_depth(
    whole: _Part, depth_mm: npt.NDArray[np.uint16], ordered: npt.NDArray[np.int32]
) -> list[tuple[BoolArray, tuple[int, int], bool]]:
    """Cut a blob into depth layers at the gaps of ``ordered`` (its valid interior depths,
    sorted; at least two layers big enough); pixels without depth join the nearest layer."""
    component, (x0, y0) = whole.mask, (whole.x0, whole.y0)
    h, w = component.shape
    depth = depth_mm[y0 : y0 + h, x0 : x0 + w]
    assert whole.interior is not None
    n_valid = ordered.size
    gaps = np.flatnonzero(np.diff(ordered) > DEPTH_STEP_MM)
    edges = [int(ordered[0]) - 1] + [int(ordered[g] + ordered[g + 1]) // 2 for g in gaps]
    edges.append(int(ordered[-1]) + 1)
    sizes = np.diff([0, *(gaps + 1).tolist(), n_valid]).tolist()
    area = cv2.countNonZero(component.view(np.uint8))
    # Each layer big enough: its interior pixels with depth in (lo, hi] (the edges are the
    # midpoints of the gaps, so for integer depths that is [floor(lo) + 1, floor(hi)]).
    layers = [
        cv2.bitwise_and(cv2.inRange(depth, lo + 1, hi), whole.interior)
        for lo, hi, size in zip(edges[:-1], edges[1:], sizes, strict=True)
        if size >= MIN_PART_SHARE * n_valid
    ]
    # Each pixel joins the nearest layer (the first on ties, as argmin picks).
    dists = [cv2.distanceTransform(1 - layer, cv2.DIST_L2, 3) for layer in layers]
    owner = np.argmin(np.stack(dists), axis=0).astype(np.uint8) + 1
    owner *= component
    pieces: list[tuple[BoolArray, tuple[int, int], bool]] = []
    for k in range(1, len(layers) + 1):
        piece = (owner == k).view(np.uint8)
        if cv2.countNonZero(piece) < MIN_PART_SHARE * area:
            continue
        # A layer may be several objects at one depth: keep its connected parts apart.
        n, labels, stats, _ = cv2.connectedComponentsWithStats(piece, connectivity=8)
        for i in range(1, n):
            if stats[i, cv2.CC_STAT_AREA] < MIN_PART_SHARE * area:
                continue
            x, y, pw, ph = (int(v) for v in stats[i, :4])
            sub = labels[y : y + ph, x : x + pw] == i
            pieces.append((sub, (x0 + x, y0 + y), True))
    return pieces or [(component, (x0, y0), False)]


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
    component: BoolArray,
    origin: tuple[int, int],
    scale: float,
    padded: U8 | None = None,
    area: int = 0,
) -> list[tuple[BoolArray, tuple[int, int], bool]]:
    """Split a blob of touching berries at its necks (distance-transform peaks).

    ``padded``: the mask (0/1) with a one-pixel zero border, and ``area`` its pixel count, if
    already at hand."""
    m8 = component.view(np.uint8)
    area = area or cv2.countNonZero(m8)
    if area < SPLIT_MIN_AREA_PX * scale * scale:
        return [(component, origin, False)]
    if padded is None:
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
        # Plateaus give many maxima inside one lobe: skip those inside an accepted circle
        # (a plain loop: cheaper than any() over a generator for a handful of circles).
        inside = False
        for ax, ay, ar in accepted:
            if math.hypot(x - ax, y - ay) < (r if r > ar else ar):
                inside = True
                break
        if inside:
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
    """Smallest distance-transform value on the straight line between two peaks (the pixels an
    8-connected line from one to the other passes)."""
    line = np.zeros(dist.shape, np.uint8)
    cv2.line(line, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), 1)
    return float(cv2.minMaxLoc(dist, mask=line)[0])


@functools.lru_cache(maxsize=64)
def _square(size: int) -> U8:
    """A square structuring element (cached; never written to)."""
    return np.ones((size, size), np.uint8)


def _describe(
    parts: Sequence[_Part],
    hsv: U8,
    mode: SegmentationMode,
    window: HsvWindow,
    scale: float,
    min_red_fraction: float,
    rejected: list[tuple[int, Rejected]],
) -> list[Blob]:
    """Measure the parts, reject those that are no (ripe) berry, return the rest as Blobs.

    Per part only what needs its outline (size and shape) and its surroundings (ripeness);
    brightness range, widest section and centroid for all parts at once from their pixels.
    """
    min_area = MIN_BLOB_AREA_PX * scale * scale
    kept: list[_Part] = []
    for part in parts:
        h, w = part.mask.shape
        bbox = (part.x0, part.y0, part.x0 + w, part.y0 + h)
        area = part.area or cv2.countNonZero(part.mask.view(np.uint8))
        if area < min_area:
            rejected.append((part.key, Rejected(bbox, "too small")))
            continue
        outline = part.outline
        if outline is None:
            m8 = part.mask.view(np.uint8)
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
            reason = None
            if (
                area >= RECTANGLE_MIN_AREA_PX * scale * scale
                and rectangularity > MAX_RECTANGULARITY
            ):
                reason = "rectangular (a sign or label, not a berry)"
            elif elongation > MAX_ELONGATION:
                reason = "elongated (not a berry)"
            elif solidity < MIN_SOLIDITY:
                reason = "ragged outline (not a berry)"
            if reason is not None:
                rejected.append((part.key, Rejected(bbox, reason)))
                continue
        part.area, part.short, part.long_ = area, short, long_
        # Score: how berry-like the outline is (solid, not elongated), in [0, 1].
        part.score = solidity * min(1.0, max(0.2, 1.6 - 0.3 * elongation))
        kept.append(part)
    if mode == "improved" and kept:
        flat = _shading_ranges(kept, hsv) < MIN_SHADING_RANGE
        for part in itertools.compress(kept, flat.tolist()):
            h, w = part.mask.shape
            bbox = (part.x0, part.y0, part.x0 + w, part.y0 + h)
            rejected.append((part.key, Rejected(bbox, "flat colour (painted, not a curved fruit)")))
        kept = list(itertools.compress(kept, (~flat).tolist()))
    if not kept:
        return []
    centres, centroids = _centres(kept)
    pale = _pale_bounds(window)
    blobs: list[Blob] = []
    for part, (cu, cv), centroid in zip(kept, centres, centroids, strict=True):
        h, w = part.mask.shape
        bbox = (part.x0, part.y0, part.x0 + w, part.y0 + h)
        m8 = part.mask.view(np.uint8)
        ripeness = _ripeness(m8, (part.x0, part.y0), part.area, hsv, pale, part.short, cv)
        if ripeness < min_red_fraction:
            rejected.append((part.key, Rejected(bbox, f"not ripe (red fraction {ripeness:.2f})")))
            continue
        blobs.append(
            Blob(
                bbox_px=bbox,
                mask=part.mask,
                area_px=part.area,
                centroid_px=centroid,
                center_px=(part.x0 + cu, part.y0 + cv),
                diameter_px=float(part.short),
                height_px=float(part.long_),
                ripeness=ripeness,
                score=round(part.score, 3),
                split=part.split,
                interior=part.interior_index,
            )
        )
    return blobs


FlatPixels = tuple[npt.NDArray[np.intp], int, int, int]
"""Pixels as flat indices into a 2-D array of ``width`` columns whose (0, 0) lies at image
column ``x0``, row ``y0``: ``(indices, width, x0, y0)``."""


def pixel_index(parts: Sequence[FlatPixels], width: int) -> tuple[npt.NDArray[np.intp], list[int]]:
    """Image indices (``row * width + column``) of several parts' pixels, concatenated, and the
    count per part."""
    counts = [p[0].size for p in parts]
    if not parts:
        return np.zeros(0, dtype=np.intp), counts
    ids = np.repeat(np.arange(len(parts)), counts)
    rows, cols = np.divmod(
        np.concatenate([p[0] for p in parts]), np.array([p[1] for p in parts])[ids]
    )
    # (row + y0) * W + col + x0, with the per-part constant y0 * W + x0 added once.
    base = np.array([p[3] * width + p[2] for p in parts])[ids]
    return rows * width + cols + base, counts


def _runs(values: npt.NDArray[np.intp], counts: list[int]) -> list[npt.NDArray[np.intp]]:
    """``values`` cut into consecutive runs of ``counts`` elements (views)."""
    ends = list(itertools.accumulate(counts))
    return [values[e - c : e] for e, c in zip(ends, counts, strict=True)]


def _flat_pixels(part: _Part, interior: bool) -> FlatPixels:
    """A part's pixels (or its interior's, the mask eroded with ``_CROSS``) as flat indices."""
    w = part.mask.shape[1]
    if interior:
        if part.interior is None:
            part.interior = cv2.erode(part.mask.view(np.uint8), _CROSS)
        return part.interior.ravel().nonzero()[0], w, part.x0, part.y0
    if part.canvas is not None:
        return part.canvas.ravel().nonzero()[0], w + 2, part.x0 - 1, part.y0 - 1
    flat = np.ascontiguousarray(part.mask.view(np.uint8)).ravel().nonzero()[0]
    return flat, w, part.x0, part.y0


def _interior_indices(parts: Sequence[_Part], width: int) -> None:
    """Set ``interior_index`` on the parts that lack it."""
    todo = [p for p in parts if p.interior_index is None]
    if todo:
        found = pixel_index([_flat_pixels(p, True) for p in todo], width)
        for part, own in zip(todo, _runs(*found), strict=True):
            part.interior_index = own


def _shading_ranges(parts: Sequence[_Part], hsv: U8) -> npt.NDArray[np.float64]:
    """Brightness range inside each part's outline: the 95th over the 20th percentile of V over
    its interior (inf with fewer than ``SHADING_MIN_PIXELS`` interior pixels)."""
    _interior_indices(parts, hsv.shape[1])
    known = [p.interior_index for p in parts if p.interior_index is not None]
    counts = [own.size for own in known]
    index = np.concatenate(known)
    ids = np.repeat(np.arange(len(parts), dtype=np.uint32), counts)
    v = hsv.reshape(-1).take(3 * index + 2)
    # Sorted by (part, V): each part's values in one ascending run.
    ordered = np.sort((ids << 8) | v) & 0xFF
    n = np.array(counts)
    start = np.cumsum(n) - n
    out = np.full(len(parts), math.inf)
    ok = n >= SHADING_MIN_PIXELS
    k_lo = start[ok] + (0.2 * (n[ok] - 1)).astype(np.intp)
    k_hi = start[ok] + (0.95 * (n[ok] - 1)).astype(np.intp)
    out[ok] = ordered[k_hi] / np.maximum(ordered[k_lo], 1)
    return out


def _centres(
    parts: Sequence[_Part],
) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """For each part: the centre of its widest horizontal section (the berry's centre, scene
    convention) relative to its box, and its centroid in image coordinates.

    The widest section: the rows whose width, smoothed [1/4, 1/2, 1/4] (the first and last row
    as they are), reaches 0.92 of the widest (in float32); its column centre is the mean column
    of its pixels. Row and column counts per part, the rest for all parts at once."""
    n = len(parts)
    masks = [p.mask.view(np.uint8) for p in parts]
    widths = np.concatenate([cv2.reduce(m, 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S) for m in masks])
    widths = widths.ravel().astype(np.float64)
    heights = np.array([m.shape[0] for m in masks])
    row0 = np.cumsum(heights) - heights  # each part's first row in the stacked rows
    smooth = widths.copy()
    smooth[1:-1] = 0.5 * widths[1:-1] + 0.25 * (widths[:-2] + widths[2:])
    last = row0 + heights - 1
    smooth[row0], smooth[last] = widths[row0], widths[last]
    row_part = np.repeat(np.arange(n), heights)
    row = np.arange(widths.size) - row0[row_part]
    cut = (np.float32(0.92) * np.maximum.reduceat(smooth, row0).astype(np.float32)).astype(float)
    wide = smooth >= cut[row_part]
    center_v = np.bincount(row_part, wide * row, n) / np.bincount(row_part, wide, n)
    r0 = np.minimum.reduceat(np.where(wide, row, widths.size), row0).tolist()
    r1 = (np.maximum.reduceat(np.where(wide, row, -1), row0) + 1).tolist()
    # Column counts of each whole part and of its widest band.
    sums = [cv2.reduce(m, 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S) for m in masks]
    sums += [
        cv2.reduce(m[a:b], 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S)
        for m, a, b in zip(masks, r0, r1, strict=True)
    ]
    cols = np.concatenate(sums, axis=1).ravel()
    span = np.array([m.shape[1] for m in masks] * 2)
    col_part = np.repeat(np.arange(2 * n), span)
    col = np.arange(cols.size) - (np.cumsum(span) - span)[col_part]
    count = np.bincount(col_part, cols, 2 * n)
    moment = np.bincount(col_part, cols * col, 2 * n)
    area = np.bincount(row_part, widths, n)
    center_u = moment[n:] / np.maximum(1, count[n:])
    cx = np.array([p.x0 for p in parts]) + moment[:n] / area
    cy = np.array([p.y0 for p in parts]) + np.bincount(row_part, widths * row, n) / area
    return (
        list(zip(center_u.tolist(), center_v.tolist(), strict=True)),
        list(zip(cx.tolist(), cy.tolist(), strict=True)),
    )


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
    oy, ox = y0 - ry0, x0 - rx0  # the blob's origin in the band (oy >= 0 as ry0 <= y0)
    rows = min(h, ry1 - ry0 - oy)  # the blob's rows above its widest section
    if rows <= 0:
        return 1.0
    pale = cv2.inRange(hsv[ry0:ry1, rx0:rx1], pale_bounds[0], pale_bounds[1])
    if not cv2.countNonZero(pale):
        return 1.0
    red = np.zeros(pale.shape, np.uint8)
    red[oy : oy + rows, ox : ox + w] = m8[:rows]
    # Pale pixels within reach of the red part (Euclidean distance: the cost does not grow
    # with the reach, as a disc-shaped dilation's would), and the red part: 0/1. Only pale
    # pixels connected to the red part belong to this fruit.
    away = cv2.distanceTransform(red ^ 1, cv2.DIST_L2, cv2.DIST_MASK_5)
    fruit = cv2.bitwise_or(cv2.bitwise_and(pale, (away <= reach).view(np.uint8)), red)
    n_labels, labels, stats, _ = cv2.connectedComponentsWithStats(fruit, connectivity=8)
    lab_lo, lab_hi, _, _ = cv2.minMaxLoc(labels, mask=red)
    if lab_lo == lab_hi != 0:
        # The red part lies in one component (the usual case): its pale pixels are the rest.
        pale_count = int(stats[int(lab_lo), cv2.CC_STAT_AREA]) - cv2.countNonZero(red)
    else:
        own = np.zeros(n_labels, bool)
        own[labels[red.view(bool)]] = True
        own[0] = False
        pale_count = int(np.count_nonzero(own[labels[cv2.subtract(fruit, red).view(bool)]]))
    return round(area / (area + pale_count), 3)
