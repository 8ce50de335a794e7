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

from harvestbot.vision.blob_features import BlobEvidence, feature_matrix
from harvestbot.vision.fruit import colour_bounds, whole_fruit
from harvestbot.vision.light import HsvWindow, mirror_hue
from harvestbot.vision.refiner import THRESHOLD, Refiner, suppress

SegmentationMode = Literal["paper", "improved"]
#: Images as OpenCV returns them (its stubs type them loosely).
U8 = npt.NDArray[Any]
BoolArray = npt.NDArray[np.bool_]

#: Reference width the pixel constants below are stated for.
REFERENCE_WIDTH_PX = 640
#: Smallest blob worth looking at (a 12 mm berry at 1.1 m is about 25 px).
MIN_BLOB_AREA_PX = 20
#: In a photograph (no depth, no known scale): the fewest pixels whose outline can tell a berry
#: from a speck at all, at any resolution.
PHOTO_MIN_BLOB_PX = 16
#: Improved mode: a blob whose area exceeds this multiple of its inscribed circle may be several
#: berries (one conical berry is about 1.2-1.4, two touching equal berries about 2.4).
SPLIT_AREA_RATIO = 1.65
#: Blobs smaller than this cannot hold two berries of the smallest size at working distance.
SPLIT_MIN_AREA_PX = 60
#: Two distance-transform peaks are separate berries only if the ridge between them dips below
#: this share of the smaller peak (a neck).
NECK_RATIO = 0.4
#: The same in photographs: no depth layers cut touching berries apart there, the outline is the
#: only evidence, so a shallower neck counts (checked on the photos' valid split).
PHOTO_NECK_RATIO = 0.6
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
SHAPE_LIMITS = (MAX_RECTANGULARITY, MAX_ELONGATION, MIN_SOLIDITY)
#: The same limits in photographs (rectangularity, elongation, solidity), where only the
#: extremes are ruled out outright.
PHOTO_SHAPE_LIMITS = (0.92, 4.0, 0.45)
#: A curved, lit fruit shows a range of brightness inside its outline (shading, a highlight):
#: the 95th over the 20th percentile of V. Painted labels and signs are flat (about 1.03-1.10).
MIN_SHADING_RANGE = 1.16
PHOTO_MIN_SHADING_RANGE = 1.05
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
    center_px: tuple[float, float]
    diameter_px: float
    height_px: float
    ripeness: float
    score: float
    split: bool = False
    #: Image indices (``row * image width + column``) of its interior's pixels (the mask eroded
    #: with a 3x3 cross), row by row, when segmentation found them.
    interior: npt.NDArray[np.intp] | None = None
    #: Photographs: the blob's features (``blob_features.FEATURES``) the refiner read.
    features: tuple[float, ...] | None = None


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
    #: The mask's :func:`interior_mask` and the image indices of its pixels, when known.
    interior: U8 | None = None
    interior_index: npt.NDArray[np.intp] | None = None
    area: int = 0
    short: float = 0.0
    long_: float = 0.0
    score: float = 0.0
    solidity: float = 0.0
    rectangularity: float = 0.0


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


def clean_mask(
    mask: U8, mode: SegmentationMode, morph_kernel_px: int, scale: float, out: U8 | None = None
) -> U8:
    """Morphology: erosion then dilation (paper) or closing then opening (improved).

    ``out``: an array of the mask's shape (uint8) to write the result into."""
    k = _morph_kernel_size(mode, morph_kernel_px, scale)
    kernel = _disc(k)
    if mode == "paper":
        cleaned: U8 = cv2.dilate(cv2.erode(mask, kernel), kernel, dst=out)
        return cleaned
    closed = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, kernel)
    opened: U8 = cv2.morphologyEx(closed, cv2.MORPH_OPEN, kernel, dst=out)
    return opened


def segment(
    hsv: U8,
    window: HsvWindow,
    *,
    mode: SegmentationMode,
    morph_kernel_px: int,
    min_red_fraction: float,
    depth_mm: npt.NDArray[np.uint16] | None = None,
    refiner: Refiner | None = None,
) -> Segmentation:
    """Find berry candidates in ``hsv`` (OpenCV HSV, HxWx3 uint8).

    With ``depth_mm`` (aligned, 0 = no depth) the improved mode also cuts blobs at depth steps,
    which separates a berry from the one behind it even where their colours merge, and size is
    judged later in millimetres. Without depth (a photograph) the improved mode assumes no pixel
    size: no blob is too large (a berry may fill the image), the smallest blob looked at is
    ``PHOTO_MIN_BLOB_PX`` at any resolution, and each blob's box and ripeness are those of the
    whole fruit round it (``vision.fruit``), and ``refiner`` (``vision.refiner``) judges
    what the blob and its surroundings show and gives the whole berry's box.
    """
    photo = mode == "improved" and depth_mm is None
    t0 = cv2.getTickCount()
    height, width = hsv.shape[:2]
    scale = scale_of(width)
    raw = threshold(hsv, window)
    t1 = cv2.getTickCount()
    # Morphology and contours only on the runs of rows holding thresholded pixels, each grown
    # by more than the morphology can reach: the result is identical to the whole-image one, as
    # everything outside stays 0. Runs closer than twice that margin are merged, so the runs'
    # results never overlap. (Finding the rows is a cheap row-wise maximum; a column bound
    # would cost a slow column-wise pass.)
    rows = cv2.reduce(raw, 1, cv2.REDUCE_MAX).ravel().nonzero()[0]
    cy0, band = 0, raw[:0]
    runs: list[tuple[int, int]] = []
    if rows.size:
        margin = _morph_kernel_size(mode, morph_kernel_px, scale) + 2
        cuts = ((rows[1:] - rows[:-1]) > 2 * margin).nonzero()[0]
        firsts = [int(rows[0]), *(rows[cuts + 1].tolist())]
        lasts = [*(rows[cuts].tolist()), int(rows[-1])]
        runs = [
            (max(0, a - margin), min(height, b + 1 + margin))
            for a, b in zip(firsts, lasts, strict=True)
        ]
        cy0 = runs[0][0]
        if len(runs) == 1:
            band = clean_mask(raw[cy0 : runs[0][1]], mode, morph_kernel_px, scale)
        else:
            band = np.zeros((runs[-1][1] - cy0, width), np.uint8)
            for a, b in runs:
                clean_mask(raw[a:b], mode, morph_kernel_px, scale, out=band[a - cy0 : b - cy0])
    t2 = cv2.getTickCount()
    # findContours lists external contours in reverse raster order of their first pixel: the
    # runs' lists, last run first, are the whole band's list.
    contours: list[U8] = []
    for a, b in reversed(runs):
        found, _ = cv2.findContours(
            band[a - cy0 : b - cy0], cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE, offset=(0, a)
        )
        contours.extend(found)
    t3 = cv2.getTickCount()
    rejected: list[tuple[int, Rejected]] = []
    parts = _candidates(
        contours, band, cy0, hsv.shape[:2], mode, scale, depth_mm, rejected
    )  # fmt: skip
    blobs = _describe(
        parts, hsv, mode, window, scale, min_red_fraction, rejected, photo=photo,
        refiner=refiner,
    )  # fmt: skip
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
    photo = mode == "improved" and depth_mm is None
    min_area = PHOTO_MIN_BLOB_PX if photo else MIN_BLOB_AREA_PX * scale * scale
    # With depth, size is judged in millimetres later; this only spares the work on huge blobs.
    max_side = math.inf if photo else 0.6 * max(image_shape)
    neck = PHOTO_NECK_RATIO if photo else NECK_RATIO
    parts: list[_Part] = []
    wholes: list[_Part] = []  # improved: the whole blobs, with their zero-padded canvases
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
        cv2.fillPoly(canvas, (contour,), 1, offset=(1 - x, 1 - y))  # drawContours(FILLED)
        filled = canvas[1:-1, 1:-1]
        if mode == "paper":
            # The paper's blob: the mask's pixels (holes stay holes).
            crop = band[y - band_y0 : y - band_y0 + h, x : x + w]
            component = (filled & crop).view(bool)
            parts.append(_Part(component, x, y, key, outline=contour))
            continue
        # Holes (highlights) filled. Its 4-connected interior (cv2.erode's border: outside the
        # box counts as inside) serves the depth layers and the shading test of the whole blob.
        whole = _Part(filled.view(bool), x, y, key, outline=contour, canvas=canvas)
        whole.area = cv2.countNonZero(filled)
        whole.interior = interior_mask(filled)
        wholes.append(whole)
    if mode == "paper":
        return parts
    # The interiors' image indices, all at once (the depth layers and shading read them).
    index, counts = pixel_index([_placed_interior(w) for w in wholes], image_shape)
    for whole, own in zip(wholes, _runs(index, counts), strict=True):
        whole.interior_index = own
    # With depth: the blobs whose interior depths fall into layers, cut at the gaps.
    cuts: list[list[tuple[BoolArray, tuple[int, int], bool]] | None] = [None] * len(wholes)
    if depth_mm is not None:
        layered = _layered_depths(wholes, index, counts, depth_mm, scale)
        for i, (whole, ordered) in enumerate(zip(wholes, layered, strict=True)):
            if ordered is not None:
                cuts[i] = _split_by_depth(whole, depth_mm, ordered)
    for whole, cut in zip(wholes, cuts, strict=True):
        layers = [(whole.mask, (whole.x0, whole.y0), False)] if cut is None else cut
        k = whole.key
        for layer, layer_origin, by_depth in layers:
            pieces = (
                _split(layer, layer_origin, scale, neck=neck)
                if by_depth
                else _split(layer, layer_origin, scale, whole.canvas, whole.area, neck=neck)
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
    wholes: Sequence[_Part],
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
    picked = [p.mask.size >= min_area for p in wholes]
    if not any(picked):
        return out
    ids = np.arange(n, dtype=np.uint32).repeat(counts)
    values = depth_mm.reshape(-1).take(index)
    # Valid depths: 1 .. 65527 mm (0 is no depth; the top few values are treated as none too,
    # so that consecutive keys of two blobs always differ by more than a depth step).
    valid = values - np.uint16(1) < np.uint16(0xFFF7)
    if not all(picked):
        valid &= np.array(picked).repeat(counts)
    # One sort over (blob, depth): each blob's valid depths, ascending, in one run. Runs of
    # depths: cut wherever consecutive keys differ by more than a depth step (a gap, or the
    # next blob).
    key = (ids[valid] << 16) | values[valid]
    key.sort()  # in place: it is a temporary
    if not key.size:
        return out
    bounds = np.concatenate([[0], ((key[1:] - key[:-1]) > DEPTH_STEP_MM).nonzero()[0] + 1])
    run = np.concatenate([bounds[1:], [key.size]]) - bounds
    run_blob = key[bounds] >> 16
    n_valid = np.bincount(run_blob, run, n)
    # Layers: the runs big enough; a blob with two of them is layered.
    n_big = np.bincount(run_blob[run >= MIN_PART_SHARE * n_valid[run_blob]], minlength=n)
    layered = ((n_big >= 2) & (n_valid >= 8)).nonzero()[0].tolist()
    if layered:
        starts = (n_valid.cumsum() - n_valid).astype(np.intp).tolist()
        for i in layered:
            run_i = key[starts[i] : starts[i] + int(n_valid[i])]
            out[i] = (run_i & 0xFFFF).astype(np.int32)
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
    gaps = ((ordered[1:] - ordered[:-1]) > DEPTH_STEP_MM).nonzero()[0].tolist()
    edges = [int(ordered[0]) - 1] + [int(ordered[g] + ordered[g + 1]) // 2 for g in gaps]
    edges.append(int(ordered[-1]) + 1)
    bounds = [0, *(g + 1 for g in gaps), n_valid]
    sizes = [b - a for a, b in itertools.pairwise(bounds)]
    share = MIN_PART_SHARE * (whole.area or cv2.countNonZero(component.view(np.uint8)))
    # Each layer big enough: its interior pixels with depth in (lo, hi] (the edges are the
    # midpoints of the gaps, so for integer depths that is [floor(lo) + 1, floor(hi)]).
    # (numpy operators: cheaper than OpenCV calls on arrays this small)
    layers = [
        cv2.inRange(depth, lo + 1, hi) & whole.interior
        for lo, hi, size in zip(edges[:-1], edges[1:], sizes, strict=True)
        if size >= MIN_PART_SHARE * n_valid
    ]
    # Each pixel joins the nearest layer (the first on ties, as argmin picks).
    dists = [cv2.distanceTransform(1 - layer, cv2.DIST_L2, 3) for layer in layers]
    if len(dists) == 2:  # the usual case, without stacking
        owner = (dists[1] < dists[0]).view(np.uint8) + np.uint8(1)
    else:
        owner = np.argmin(np.stack(dists), axis=0).astype(np.uint8) + 1
    owner *= component
    pieces: list[tuple[BoolArray, tuple[int, int], bool]] = []
    for k in range(1, len(layers) + 1):
        piece = (owner == k).view(np.uint8)
        if cv2.countNonZero(piece) < share:
            continue
        # A layer may be several objects at one depth: keep its connected parts apart.
        _, labels, stats, _ = cv2.connectedComponentsWithStats(piece, connectivity=8)
        for i, (x, y, pw, ph, size) in enumerate(stats.tolist()):
            if i and size >= share:
                pieces.append((labels[y : y + ph, x : x + pw] == i, (x0 + x, y0 + y), True))
    return pieces or [(component, (x0, y0), False)]


def _owned_pieces(
    owner: U8, count: int, origin: tuple[int, int], area: int
) -> list[tuple[BoolArray, tuple[int, int], bool]]:
    """Cropped masks of the pixels each of ``count`` pieces owns (``owner``: 1..count over the
    blob's box, 0 outside it); pieces under ``MIN_PART_SHARE`` of the blob are dropped."""
    parts: list[tuple[BoolArray, tuple[int, int], bool]] = []
    for k in range(1, count + 1):
        piece = (owner == k).view(np.uint8)
        if cv2.countNonZero(piece) < MIN_PART_SHARE * area:
            continue
        x, y, w, h = cv2.boundingRect(piece)
        parts.append(
            (piece[y : y + h, x : x + w].view(bool).copy(), (origin[0] + x, origin[1] + y), True)
        )
    return parts


def _split(
    component: BoolArray,
    origin: tuple[int, int],
    scale: float,
    padded: U8 | None = None,
    area: int = 0,
    *,
    neck: float = NECK_RATIO,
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
    peaks = _peaks(dist, r_max, neck)
    if len(peaks) < 2:
        return [(component, origin, False)]
    # Each pixel goes to the peak whose inscribed circle it is "deepest" in (a power diagram;
    # the first peak on ties).
    owner = _power_owner(component.shape, peaks)
    owner *= component
    parts = _owned_pieces(owner, len(peaks), origin, area)
    return parts or [(component, origin, False)]


#: Costs of two peaks closer than this are compared again with np.hypot (see _power_owner).
_COST_TIE_TOL = 1e-9


def _power_owner(shape: tuple[int, ...], peaks: list[tuple[float, float, float]]) -> U8:
    """For each pixel of a box of ``shape``: 1 + the index of the peak ``(x, y, r)`` that
    minimises ``hypot(x' - x, y' - y) - r`` (the first on ties).

    The distances are taken as ``sqrt(dx^2 + dy^2)`` (exact squares of integers and a correctly
    rounded root: several times cheaper than ``np.hypot``, and within an ulp of it); the pixels
    where the best two costs come within ``_COST_TIE_TOL`` are decided with ``np.hypot``, so
    the answer is exactly the ``np.hypot`` one."""
    h, w = shape[0], shape[1]
    cols, rows = np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64)[:, None]
    costs = [np.sqrt((cols - px) ** 2 + (rows - py) ** 2) - r for px, py, r in peaks]
    if len(costs) == 2:  # the usual case, without stacking
        owner = (costs[1] < costs[0]).view(np.uint8) + np.uint8(1)
        close = np.abs(costs[1] - costs[0]) <= _COST_TIE_TOL
    else:
        stack = np.stack(costs)
        owner = stack.argmin(axis=0).astype(np.uint8) + np.uint8(1)
        close = (stack <= stack.min(axis=0) + _COST_TIE_TOL).sum(axis=0) >= 2
    if close.any():
        ys, xs = close.nonzero()
        exact = np.stack([np.hypot(xs - px, ys - py) - r for px, py, r in peaks])
        owner[ys, xs] = exact.argmin(axis=0) + 1
    return owner


def _peaks(dist: U8, r_max: float, neck: float) -> list[tuple[float, float, float]]:
    """Centres (x, y, radius) of inscribed circles that are separate lobes of the blob."""
    k = _odd(max(3.0, r_max * 0.6))
    # Local maxima at least 0.45 of the highest (in float32, as the comparisons were).
    local_max = dist >= np.maximum(cv2.dilate(dist, _square(k)), 0.45 * r_max)
    flat = local_max.ravel().nonzero()[0]
    values = dist[local_max]  # the same raster order
    order = (-values).argsort().tolist()
    # Python lists: the loop reads a handful of candidates, numpy scalars cost more than lists.
    fl, vl, width = flat.tolist(), values.tolist(), dist.shape[1]
    accepted: list[tuple[float, float, float]] = []
    ridge_checks = 0
    for j in order:
        row, col = divmod(fl[j], width)
        x, y, r = float(col), float(row), vl[j]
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
        if all(_ridge_min(dist, (ax, ay), (x, y)) <= neck * min(r, ar) for ax, ay, ar in accepted):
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
    *,
    photo: bool = False,
    refiner: Refiner | None = None,
) -> list[Blob]:
    """Measure the parts, reject those that are no (ripe) berry, return the rest as Blobs.

    Per part only what needs its outline (size and shape) and its surroundings (ripeness);
    brightness range and widest section for all parts at once from their pixels. ``photo``: the
    box, mask and ripeness are the whole fruit's (:func:`vision.fruit.whole_fruit`).
    """
    min_area = PHOTO_MIN_BLOB_PX if photo else MIN_BLOB_AREA_PX * scale * scale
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
        # The minimum-area rectangle of a point set is that of its convex hull: hull first.
        hull = cv2.convexHull(outline)
        (_, _), (rw, rh), _ = cv2.minAreaRect(hull)
        short, long_ = max(1.0, min(rw, rh) + 1), max(1.0, max(rw, rh) + 1)
        rectangularity = area / (short * long_)
        elongation = long_ / short
        # Contour areas run through pixel centres: add half the perimeter to compare with pixels.
        hull_area = cv2.contourArea(hull) + 0.5 * cv2.arcLength(hull, True) + 1.0
        solidity = min(1.0, area / hull_area)
        if mode == "improved":
            # In photographs the limits are wider (a berry may be seen side-on or squashed by
            # a resized image): the refiner weighs the same measures.
            limits = PHOTO_SHAPE_LIMITS if photo else SHAPE_LIMITS
            reason = None
            if area >= RECTANGLE_MIN_AREA_PX * scale * scale and rectangularity > limits[0]:
                reason = "rectangular (a sign or label, not a berry)"
            elif elongation > limits[1]:
                reason = "elongated (not a berry)"
            elif solidity < limits[2]:
                reason = "ragged outline (not a berry)"
            if reason is not None:
                rejected.append((part.key, Rejected(bbox, reason)))
                continue
        part.area, part.short, part.long_ = area, short, long_
        part.solidity, part.rectangularity = solidity, rectangularity
        # Score: how berry-like the outline is (solid, not elongated), in [0, 1].
        part.score = solidity * min(1.0, max(0.2, 1.6 - 0.3 * elongation))
        kept.append(part)
    shading = np.zeros(0)
    if mode == "improved" and kept:
        shading = _shading_ranges(kept, hsv)
        flat = shading < (PHOTO_MIN_SHADING_RANGE if photo else MIN_SHADING_RANGE)
        for part in itertools.compress(kept, flat.tolist()):
            h, w = part.mask.shape
            bbox = (part.x0, part.y0, part.x0 + w, part.y0 + h)
            rejected.append((part.key, Rejected(bbox, "flat colour (painted, not a curved fruit)")))
        kept = list(itertools.compress(kept, (~flat).tolist()))
        shading = shading[~flat]
    if not kept:
        return []
    centres = _centres(kept)
    if photo:
        return _photo_blobs(
            kept, centres, shading, hsv, window, min_red_fraction, refiner, rejected
        )
    pale = _pale_bounds(window)
    blobs: list[Blob] = []
    for part, (cu, cv) in zip(kept, centres, strict=True):
        h, w = part.mask.shape
        bbox = (part.x0, part.y0, part.x0 + w, part.y0 + h)
        m8 = part.mask.view(np.uint8)
        ripeness = _ripeness(m8, (part.x0, part.y0), part.area, hsv, pale, part.short, cv)
        if ripeness < min_red_fraction:
            rejected.append((part.key, Rejected(bbox, f"not ripe (red fraction {ripeness:.2f})")))
            continue
        # Positional (cheaper than keywords, once per blob): bbox_px, mask, area_px,
        # center_px, diameter_px, height_px, ripeness, score, split, interior.
        blobs.append(
            Blob(
                bbox,
                part.mask,
                part.area,
                (part.x0 + cu, part.y0 + cv),
                float(part.short),
                float(part.long_),
                ripeness,
                round(part.score, 3),
                part.split,
                part.interior_index,
            )
        )
    return blobs


def _photo_blobs(
    kept: Sequence[_Part],
    centres: Sequence[tuple[float, float]],
    shading: npt.NDArray[np.float64],
    hsv: U8,
    window: HsvWindow,
    min_red_fraction: float,
    refiner: Refiner | None,
    rejected: list[tuple[int, Rejected]],
) -> list[Blob]:
    """Photographs: each part grown to its whole fruit (box, mask, ripeness), then judged by the
    berry refiner on its context and its evidence among the image's other candidates (its
    probability is the blob's score, its box the whole berry's, fragments of one berry merged
    into the likeliest). Without a refiner every ripe part is kept with its fruit's box and its
    evidence (training)."""
    bounds = colour_bounds(window)
    owners = np.zeros(hsv.shape[:2], np.int32)
    for label, p in enumerate(kept, start=1):
        h, w = p.mask.shape
        owners[p.y0 : p.y0 + h, p.x0 : p.x0 + w][p.mask] = label
    fruits = [
        whole_fruit(p.mask, (p.x0, p.y0), hsv, bounds, p.short, owners, label)
        for label, p in enumerate(kept, start=1)
    ]
    evidence = [
        BlobEvidence(
            area_px=float(p.area),
            solidity=p.solidity,
            elongation=p.long_ / p.short,
            rectangularity=p.rectangularity,
            shading_range=float(r),
            saturation_vs_model=f.s_mean / max(1.0, window.s_mean),
            brightness_vs_model=f.v_mean / max(1.0, window.v_mean),
            brightness_spread=f.v_spread,
            ripeness=f.ripeness,
            ring_red=f.ring_red,
            ring_green=f.ring_green,
            ring_dark=f.ring_dark,
            highlight=f.highlight,
            fruit_growth=f.red_px / max(1, p.area),
            broad_pale=f.broad_pale,
        )
        for p, f, r in zip(kept, fruits, shading.tolist(), strict=True)
    ]
    features = feature_matrix(evidence, hsv.shape[0] * hsv.shape[1])
    fruit_boxes = [f.bbox_px for f in fruits]
    if refiner is not None:
        probability, refined = refiner.refine(hsv, fruit_boxes, features)
    else:
        probability, refined = np.ones(len(kept)), np.array(fruit_boxes, float)
    blobs: list[Blob] = []
    keys: list[int] = []  # each blob's part's key (the order of rejections)
    for i, (part, fruit, (cu, cv)) in enumerate(zip(kept, fruits, centres, strict=True)):
        if fruit.ripeness < min_red_fraction:
            reason = f"not ripe (red fraction {fruit.ripeness:.2f})"
            rejected.append((part.key, Rejected(fruit.bbox_px, reason)))
            continue
        prob = float(probability[i])
        if refiner is not None and prob < THRESHOLD:
            reason = f"not a ripe berry (refiner {prob:.2f})"
            rejected.append((part.key, Rejected(fruit.bbox_px, reason)))
            continue
        box = _pixel_box(refined[i], hsv.shape[:2])
        keys.append(part.key)
        blobs.append(
            Blob(
                box,
                reframed(fruit.mask, fruit.bbox_px, box),
                part.area,
                (part.x0 + cu, part.y0 + cv),
                float(part.short),
                float(part.long_),
                fruit.ripeness,
                round(prob, 3),
                part.split,
                None,
                tuple(features[i].tolist()),
            )
        )
    if refiner is None or len(blobs) < 2:
        return blobs
    boxes = np.array([b.bbox_px for b in blobs], float)
    keep = set(suppress(boxes, np.array([b.score for b in blobs])))
    for k, blob in enumerate(blobs):
        if k not in keep:
            reason = "part of a likelier berry's box (one berry seen in fragments)"
            rejected.append((keys[k], Rejected(blob.bbox_px, reason)))
    return [b for k, b in enumerate(blobs) if k in keep]


def _pixel_box(box: npt.NDArray[np.float64], shape: tuple[int, int]) -> tuple[int, int, int, int]:
    """A box in pixels (exclusive upper bounds) clipped to the image, at least one pixel."""
    height, width = shape
    x0 = min(width - 1, max(0, round(float(box[0]))))
    y0 = min(height - 1, max(0, round(float(box[1]))))
    x1 = min(width, max(x0 + 1, round(float(box[2]))))
    y1 = min(height, max(y0 + 1, round(float(box[3]))))
    return x0, y0, x1, y1


def reframed(
    mask: BoolArray, box: tuple[int, int, int, int], new_box: tuple[int, int, int, int]
) -> BoolArray:
    """A mask over ``box`` as a mask over ``new_box`` (cut where it leaves, False where the new
    box reaches beyond the old)."""
    x0, y0, x1, y1 = new_box
    out = np.zeros((y1 - y0, x1 - x0), bool)
    ix0, iy0 = max(x0, box[0]), max(y0, box[1])
    ix1, iy1 = min(x1, box[2]), min(y1, box[3])
    if ix1 > ix0 and iy1 > iy0:
        out[iy0 - y0 : iy1 - y0, ix0 - x0 : ix1 - x0] = mask[
            iy0 - box[1] : iy1 - box[1], ix0 - box[0] : ix1 - box[0]
        ]
    return out


PlacedMask = tuple[npt.NDArray[Any], int, int]
"""A 0/1 (or boolean) mask whose (0, 0) lies at image column ``x0``, row ``y0``:
``(mask, x0, y0)``."""


def pixel_index(
    masks: Sequence[PlacedMask], image_shape: tuple[int, ...]
) -> tuple[npt.NDArray[np.intp], list[int]]:
    """Image indices (``row * width + column``) of the set pixels of several masks in the
    image, each mask's in raster order, concatenated; and the count per mask."""
    if not masks:
        return np.zeros(0, dtype=np.intp), []
    # Cut from an image of indices (one boolean selection per mask, no index arithmetic).
    index = _index_image(image_shape[0], image_shape[1])
    found = [index[y : y + m.shape[0], x : x + m.shape[1]][m.view(bool)] for m, x, y in masks]
    return np.concatenate(found), [f.size for f in found]


@functools.lru_cache(maxsize=4)
def _index_image(height: int, width: int) -> npt.NDArray[np.intp]:
    """``row * width + column`` of every pixel (cached per image size; read-only)."""
    index = np.arange(height * width, dtype=np.intp).reshape(height, width)
    index.setflags(write=False)
    return index


def _runs(values: npt.NDArray[np.intp], counts: list[int]) -> list[npt.NDArray[np.intp]]:
    """``values`` cut into consecutive runs of ``counts`` elements (views)."""
    ends = list(itertools.accumulate(counts))
    return [values[e - c : e] for e, c in zip(ends, counts, strict=True)]


def pixel_runs(
    masks: Sequence[PlacedMask], image_shape: tuple[int, ...]
) -> list[npt.NDArray[np.intp]]:
    """:func:`pixel_index` cut into one array per mask (views of the concatenation)."""
    return _runs(*pixel_index(masks, image_shape))


def interior_mask(mask: npt.NDArray[Any]) -> U8:
    """A 0/1 or boolean mask's 4-connected interior (0/1): the mask eroded with a 3x3 cross
    (OpenCV's erosion border: outside the mask's box counts as set). Edge pixels mix a berry's
    depth and colour with the background's; the interior does not."""
    eroded: U8 = cv2.erode(np.ascontiguousarray(mask).view(np.uint8), _CROSS)
    return eroded


def interior_indices(
    masks: Sequence[PlacedMask],
    image_shape: tuple[int, ...],
    known: Sequence[npt.NDArray[np.intp] | None] | None = None,
) -> list[npt.NDArray[np.intp]]:
    """For each placed mask: the image indices of its :func:`interior_mask`'s pixels, row by
    row. ``known`` (one per mask, if given) holds indices already found: those are returned as
    they are and only the masks whose entry is None are eroded."""
    have = [None] * len(masks) if known is None else known
    todo = [(interior_mask(m), x, y) for (m, x, y), k in zip(masks, have, strict=True) if k is None]
    found = iter(pixel_runs(todo, image_shape))
    return [k if k is not None else next(found) for k in have]


def _placed_interior(part: _Part) -> PlacedMask:
    """A part's interior (:func:`interior_mask`, computed if not yet known), placed."""
    if part.interior is None:
        part.interior = interior_mask(part.mask)
    return part.interior, part.x0, part.y0


def _interior_indices(parts: Sequence[_Part], image_shape: tuple[int, ...]) -> None:
    """Set ``interior_index`` on the parts that lack it."""
    found = interior_indices(
        [(p.mask, p.x0, p.y0) for p in parts], image_shape, [p.interior_index for p in parts]
    )
    for part, own in zip(parts, found, strict=True):
        part.interior_index = own


def _shading_ranges(parts: Sequence[_Part], hsv: U8) -> npt.NDArray[np.float64]:
    """Brightness range inside each part's outline: the 95th over the 20th percentile of V over
    its interior (inf with fewer than ``SHADING_MIN_PIXELS`` interior pixels)."""
    _interior_indices(parts, hsv.shape)
    known = [p.interior_index for p in parts if p.interior_index is not None]
    counts = [own.size for own in known]
    index = np.concatenate(known)
    ids = np.arange(len(parts), dtype=np.uint32).repeat(counts)
    v = hsv.reshape(-1).take(3 * index + 2)
    # Sorted by (part, V): each part's values in one ascending run.
    ordered = (ids << 8) | v
    ordered.sort()  # in place: it is a temporary
    ordered &= 0xFF
    n = np.array(counts)
    start = n.cumsum() - n
    out = np.full(len(parts), math.inf)
    ok = n >= SHADING_MIN_PIXELS
    k_lo = start[ok] + (0.2 * (n[ok] - 1)).astype(np.intp)
    k_hi = start[ok] + (0.95 * (n[ok] - 1)).astype(np.intp)
    out[ok] = ordered[k_hi] / np.maximum(ordered[k_lo], 1)
    return out


def _centres(parts: Sequence[_Part]) -> list[tuple[float, float]]:
    """For each part: the centre of its widest horizontal section (the berry's centre, scene
    convention) relative to its box.

    The widest section: the rows whose width, smoothed [1/4, 1/2, 1/4] (the first and last row
    as they are), reaches 0.92 of the widest (in float32); its column centre is the mean column
    of its pixels in the rows from the section's first to its last. All parts at once: their
    masks stacked (left-aligned) give every row's width and column sum in two reductions."""
    n = len(parts)
    masks = [p.mask.view(np.uint8) for p in parts]
    shapes = [m.shape for m in masks]
    heights = np.array([s[0] for s in shapes])
    stack = np.zeros((int(heights.sum()), max(s[1] for s in shapes)), np.uint8)
    r = 0
    for m, (h, w) in zip(masks, shapes, strict=True):
        stack[r : r + h, :w] = m
        r += h
    widths = cv2.reduce(stack, 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel().astype(np.float64)
    row0 = heights.cumsum() - heights  # each part's first row in the stacked rows
    smooth = widths.copy()
    smooth[1:-1] = 0.5 * widths[1:-1] + 0.25 * (widths[:-2] + widths[2:])
    last = row0 + heights - 1
    smooth[row0], smooth[last] = widths[row0], widths[last]
    row_part = np.arange(n).repeat(heights)
    row = np.arange(widths.size) - row0[row_part]
    cut = (np.float32(0.92) * np.maximum.reduceat(smooth, row0).astype(np.float32)).astype(float)
    wide = smooth >= cut[row_part]
    center_v = np.bincount(row_part, wide * row, n) / np.bincount(row_part, wide, n)
    r0 = np.minimum.reduceat(np.where(wide, row, widths.size), row0)
    r1 = np.maximum.reduceat(np.where(wide, row, -1), row0) + 1
    band = (row >= r0[row_part]) & (row < r1[row_part])
    # Each row's sum of the column indices of its pixels (integers, exact in float32 here).
    col_sum = cv2.reduce(stack * np.arange(stack.shape[1], dtype=np.float32), 1, cv2.REDUCE_SUM)
    center_u = np.bincount(row_part, col_sum.ravel() * band, n) / np.maximum(
        1, np.bincount(row_part, widths * band, n)
    )
    return list(zip(center_u.tolist(), center_v.tolist(), strict=True))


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
    # (numpy operators: cheaper than OpenCV calls on arrays this small)
    fruit = (pale & (away <= reach).view(np.uint8)) | red
    # Flood the fruit (8-connected) from the blob's first top-row pixel, in place (1 -> 2).
    seed = (ox + int(m8[0].argmax()), oy)
    reached = int(cv2.floodFill(fruit, None, seed, 2, flags=8)[0])
    if cv2.minMaxLoc(fruit, mask=red)[0] == 2:
        # Every red pixel was reached (the usual case): the pale pixels reached are its own.
        pale_count = reached - cv2.countNonZero(red)
    else:
        n_labels, labels = cv2.connectedComponents(fruit, connectivity=8)
        own = np.zeros(n_labels, bool)
        own[labels[red.view(bool)]] = True
        own[0] = False
        pale_px = (fruit != 0) & ~red.view(bool)
        pale_count = int(np.count_nonzero(own[labels[pale_px]]))
    return round(area / (area + pale_count), 3)
