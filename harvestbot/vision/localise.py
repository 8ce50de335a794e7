"""3D localisation of a segmented berry: robust depth inside its mask, back-projection with the
intrinsics, the camera-to-arm extrinsic, and the diameter in millimetres.

The depth camera sees the berry's front surface. For a round fruit the median depth of the
visible surface lies ``SURFACE_TO_CENTRE * radius`` in front of its centre (the median of
``sqrt(1 - rho^2)`` over a disc is ``sqrt(1/2)``), so the centre is pushed back by that amount.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal, cast

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.core.geometry import RigidTransform, Vec3
from harvestbot.core.types import CameraIntrinsics
from harvestbot.vision.segment import Blob, interior_indices, pixel_runs

#: Median visible-surface depth lies this many radii in front of a round berry's centre.
SURFACE_TO_CENTRE = 0.707
#: Depth samples farther than this from the median belong to something else (a leaf edge behind,
#: a neighbour in front) and are dropped before the second median.
OUTLIER_MM = 25.0
#: Fewer valid depth samples than this share of the mask (and than MIN_DEPTH_SAMPLES) and the
#: depth is unusable: too many holes.
MIN_VALID_SHARE = 0.15
MIN_DEPTH_SAMPLES = 6
#: A berry's visible surface spans a few millimetres of depth (30th to 70th percentile about 0.3
#: of its radius); a label or sign is flat. Below this central spread (mm) a blob is flat...
FLAT_SPREAD_MM = 2.5
#: ...and if this share of the pixels around it lie within FLUSH_MM of its depth it is painted on
#: the surface behind (a berry hangs in front of whatever is behind it).
FLUSH_SHARE = 0.7
FLUSH_MM = 12.0


@dataclass(frozen=True, slots=True)
class Localised:
    """A berry in 3D: centre in the camera and arm frames (mm) and its size."""

    center_camera_mm: Vec3
    center_arm_mm: Vec3
    diameter_mm: float
    height_mm: float
    surface_depth_mm: float


def berry_depth(
    blob: Blob, depth_mm: npt.NDArray[np.uint16], depth_min_mm: float, depth_max_mm: float
) -> float | None:
    """Robust median depth (mm) of the berry's visible surface, or None when unusable.

    The mask is eroded by one pixel first (its 4-connected interior): edge pixels mix berry
    and background depths.
    """
    return depth_stats([blob], depth_mm, depth_min_mm, depth_max_mm)[0][0]


def depth_stats(
    blobs: Sequence[Blob],
    depth_mm: npt.NDArray[np.uint16],
    depth_min_mm: float,
    depth_max_mm: float,
) -> tuple[list[float | None], list[float]]:
    """For every blob at once: :func:`berry_depth` and the central spread of the same depth
    samples (30th to 70th percentile, holes ignored; inf with too few), the flatness half of
    :func:`painted_on_surface`.

    Segmentation's interiors are reused when the blobs carry them; medians and percentiles are
    read from one sort of all samples by (blob, depth).
    """
    n = len(blobs)
    if not n:
        return [], []
    # The samples: the blob's interior (its mask eroded with a 3x3 cross: edge pixels mix berry
    # and background depths), or its whole mask when the interior is thin or nearly empty.
    shape = depth_mm.shape
    placed = [(b.mask, b.bbox_px[0], b.bbox_px[1]) for b in blobs]
    samples = interior_indices(placed, shape, [b.interior for b in blobs])
    thin = [
        i
        for i, (b, own) in enumerate(zip(blobs, samples, strict=True))
        if own.size < MIN_DEPTH_SAMPLES or min(b.mask.shape) < 5
    ]
    whole = iter(pixel_runs([placed[i] for i in thin], shape))
    for i in thin:
        samples[i] = next(whole)
    counts = [own.size for own in samples]
    core, total = _sorted_by_blob(depth_mm, np.concatenate(samples), counts)
    blob = np.arange(n, dtype=np.uint32) << 16  # each blob's run starts at key blob << 16

    def at(depth: npt.NDArray[np.float64] | int, side: Literal["left", "right"]) -> Any:
        """Where each blob's ``depth`` (one per blob, or one for all; clipped to uint16) falls
        in its sorted run."""
        value = min(max(depth, 0), 0xFFFF) if isinstance(depth, int) else _u16(depth)
        return core.searchsorted(blob | value, side=side)

    # The surface: the in-range depths' median, outliers dropped, the median again. Integer
    # depths and a (half-)integer median: the bounds as integers are exact.
    lo = at(math.ceil(depth_min_mm), "left")
    hi = at(math.floor(depth_max_mm), "right")
    med = _run_medians(core, lo, hi - lo)
    usable = hi - lo >= np.maximum(MIN_DEPTH_SAMPLES, MIN_VALID_SHARE * total)
    near_lo = np.maximum(lo, at(np.ceil(med - OUTLIER_MM), "left"))
    near_hi = np.minimum(hi, at(np.floor(med + OUTLIER_MM), "right"))
    near = _run_medians(core, near_lo, near_hi - near_lo)
    surface = np.where(near_hi - near_lo >= MIN_DEPTH_SAMPLES, near, med)
    surfaces: list[float | None] = [
        v if u else None for v, u in zip(surface.tolist(), usable.tolist(), strict=True)
    ]
    # The central spread of the valid depths ignores a stem or leaf edge in front.
    valid = at(1, "left")
    count = total.cumsum() - valid
    spread = np.full(n, math.inf)
    enough = count >= 2 * MIN_DEPTH_SAMPLES
    depth = core & 0xFFFF
    k30 = valid[enough] + (0.3 * (count[enough] - 1)).astype(np.intp)
    k70 = valid[enough] + (0.7 * (count[enough] - 1)).astype(np.intp)
    spread[enough] = depth[k70].astype(np.float64) - depth[k30]
    return surfaces, spread.tolist()


def _sorted_by_blob(
    depth_mm: npt.NDArray[np.uint16], index: npt.NDArray[np.intp], counts: list[int]
) -> tuple[npt.NDArray[np.uint32], npt.NDArray[np.intp]]:
    """``(blob << 16) | depth`` of the pixels at ``index`` (``counts`` per blob), sorted: each
    blob's depths ascending in one run; and the run lengths."""
    ids = np.arange(len(counts), dtype=np.uint32).repeat(counts)
    key = cast(npt.NDArray[np.uint32], (ids << 16) | depth_mm.reshape(-1).take(index))
    key.sort()  # in place: it is a temporary
    return key, np.array(counts)


def _u16(depth: npt.NDArray[np.float64]) -> npt.NDArray[np.uint32]:
    """Depths clipped to the uint16 range, as uint32 (to combine with a blob's key)."""
    return np.minimum(np.maximum(depth, 0), 0xFFFF).astype(np.uint32)


def _median(values: npt.NDArray[np.uint16]) -> float:
    """Median of a small array (a partition is cheaper than np.median's machinery)."""
    k = values.size // 2
    part = np.partition(values, k)
    if values.size % 2:
        return float(part[k])
    return 0.5 * (float(part[k]) + float(part[:k].max()))


def _run_medians(
    key: npt.NDArray[np.uint32], start: npt.NDArray[np.intp], count: npt.NDArray[np.intp]
) -> npt.NDArray[np.float64]:
    """Median depth of each run ``key[start : start + count]`` (0 for empty runs)."""
    if not key.size:
        return np.zeros(start.size)
    value = (key & 0xFFFF).astype(np.float64)
    hi = np.minimum(start + count // 2, key.size - 1)
    lo = np.minimum(start + np.maximum(count - 1, 0) // 2, key.size - 1)
    return np.where(count > 0, 0.5 * (value[hi] + value[lo]), 0.0)


ArmRows = tuple[list[list[float]], list[float]]
"""A transform's rotation rows and translation as Python floats (see :func:`arm_rows`)."""


def arm_rows(transform: RigidTransform) -> ArmRows:
    """``transform`` as Python floats, for :func:`localise` (convert once per camera)."""
    return transform.rotation.tolist(), transform.translation.tolist()


def localise(
    blob: Blob,
    surface_mm: float,
    intrinsics: CameraIntrinsics,
    arm_from_camera: RigidTransform,
    *,
    rows: ArmRows | None = None,
) -> Localised:
    """Back-project a berry whose visible surface lies at ``surface_mm`` from the camera.

    ``rows``: :func:`arm_rows` of ``arm_from_camera``, if already at hand."""
    diameter_mm = blob.diameter_px * surface_mm / intrinsics.fx
    z = surface_mm + SURFACE_TO_CENTRE * diameter_mm / 2
    # The size is measured at the silhouette, which lies at the centre's depth: refine once.
    diameter_mm = blob.diameter_px * z / intrinsics.fx
    z = surface_mm + SURFACE_TO_CENTRE * diameter_mm / 2
    u, v = blob.center_px
    # OpenCV convention: the centre of pixel index (u, v) is at (u, v).
    x = (u - intrinsics.cx) * z / intrinsics.fx
    y = (v - intrinsics.cy) * z / intrinsics.fy
    # R @ cam + t with Python floats (the numpy round trip costs more than the arithmetic).
    (r0, r1, r2), t = rows or arm_rows(arm_from_camera)
    arm = Vec3(
        r0[0] * x + r0[1] * y + r0[2] * z + t[0],
        r1[0] * x + r1[1] * y + r1[2] * z + t[1],
        r2[0] * x + r2[1] * y + r2[2] * z + t[2],
    )
    # Positional: Localised(center_camera_mm, center_arm_mm, diameter_mm, height_mm,
    # surface_depth_mm), cheaper than keywords in this per-berry path.
    return Localised(
        Vec3(x, y, z), arm, diameter_mm, blob.height_px * z / intrinsics.fy, surface_mm
    )


def painted_on_surface(blob: Blob, depth_mm: npt.NDArray[np.uint16], surface_mm: float) -> bool:
    """True when the blob is flat in depth and flush with its surroundings (a label on the
    gutter, a sign on a post): the 3D cue that separates red paint from red fruit."""
    spread = depth_stats([blob], depth_mm, 0, 0xFFFF)[1][0]
    return flat_and_flush(blob, depth_mm, surface_mm, spread)


def flat_and_flush(
    blob: Blob, depth_mm: npt.NDArray[np.uint16], surface_mm: float, spread_mm: float
) -> bool:
    """:func:`painted_on_surface` given the blob's central depth spread (from
    :func:`depth_stats`): flat, and most of the pixels around it within ``FLUSH_MM``."""
    if spread_mm >= FLAT_SPREAD_MM:
        return False
    x0, y0, x1, y1 = blob.bbox_px
    pad = max(2, int(0.3 * blob.diameter_px))
    height, width = depth_mm.shape
    rx0, ry0 = max(0, x0 - pad), max(0, y0 - pad)
    rx1, ry1 = min(width, x1 + pad), min(height, y1 + pad)
    region = depth_mm[ry0:ry1, rx0:rx1]
    ring = np.ones(region.shape, np.uint8)  # the pixels around the blob: 1
    ring[y0 - ry0 : y1 - ry0, x0 - rx0 : x1 - rx0] = ~blob.mask
    valid = cv2.countNonZero(cv2.bitwise_and(cv2.inRange(region, 1, 0xFFFF), ring))
    if valid < MIN_DEPTH_SAMPLES:
        return False
    # Integer depths and a (half-)integer surface: |d - s| <= FLUSH_MM as integer bounds.
    lo, hi = math.ceil(surface_mm - FLUSH_MM), math.floor(surface_mm + FLUSH_MM)
    flush = cv2.countNonZero(cv2.bitwise_and(cv2.inRange(region, max(1, lo), hi), ring))
    return bool(flush / valid >= FLUSH_SHARE)


def surroundings_depth(blob: Blob, depth_mm: npt.NDArray[np.uint16]) -> float | None:
    """Median valid depth in the blob's box grown by half its size (for blobs whose own depth is
    all holes: small, far ones), or None."""
    x0, y0, x1, y1 = blob.bbox_px
    pad = max(2, int(0.5 * max(x1 - x0, y1 - y0)))
    height, width = depth_mm.shape
    roi = depth_mm[
        max(0, y0 - pad) : min(height, y1 + pad), max(0, x0 - pad) : min(width, x1 + pad)
    ]
    values = roi[roi > 0]
    return _median(values) if values.size >= MIN_DEPTH_SAMPLES else None
