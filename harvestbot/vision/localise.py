"""3D localisation of a segmented berry: robust depth inside its mask, back-projection with the
intrinsics, the camera-to-arm extrinsic, and the diameter in millimetres.

The depth camera sees the berry's front surface. For a round fruit the median depth of the
visible surface lies ``SURFACE_TO_CENTRE * radius`` in front of its centre (the median of
``sqrt(1 - rho^2)`` over a disc is ``sqrt(1/2)``), so the centre is pushed back by that amount.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.core.geometry import RigidTransform, Vec3
from harvestbot.core.types import CameraIntrinsics
from harvestbot.vision.segment import Blob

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
#: Structuring element of the one-pixel erosion of a berry mask.
_SQUARE3 = np.ones((3, 3), np.uint8)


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

    The mask is eroded by one pixel first: edge pixels mix berry and background depths.
    """
    x0, y0, x1, y1 = blob.bbox_px
    roi = depth_mm[y0:y1, x0:x1]
    mask = np.ascontiguousarray(blob.mask)
    mask_px = None
    if min(mask.shape) >= 5:
        # 3x3 square erosion; the masks are 0/1, so views suffice.
        eroded = cv2.erode(mask.view(np.uint8), _SQUARE3)
        eroded_px = cv2.countNonZero(eroded)
        if eroded_px >= MIN_DEPTH_SAMPLES:
            mask, mask_px = eroded.view(bool), eroded_px
    if mask_px is None:
        mask_px = int(np.count_nonzero(mask))
    values = roi[mask]
    values = values[(values >= depth_min_mm) & (values <= depth_max_mm)]
    if values.size < max(MIN_DEPTH_SAMPLES, MIN_VALID_SHARE * mask_px):
        return None
    med = _median(values)
    # Integer depths and a (half-)integer median: the comparisons are exact.
    near = values[(values >= med - OUTLIER_MM) & (values <= med + OUTLIER_MM)]
    return _median(near) if near.size >= MIN_DEPTH_SAMPLES else med


def _median(values: npt.NDArray[np.uint16]) -> float:
    """Median of a small array (a partition is cheaper than np.median's machinery)."""
    k = values.size // 2
    part = np.partition(values, k)
    if values.size % 2:
        return float(part[k])
    return 0.5 * (float(part[k]) + float(part[:k].max()))


def localise(
    blob: Blob,
    surface_mm: float,
    intrinsics: CameraIntrinsics,
    arm_from_camera: RigidTransform,
) -> Localised:
    """Back-project a berry whose visible surface lies at ``surface_mm`` from the camera."""
    diameter_mm = blob.diameter_px * surface_mm / intrinsics.fx
    z = surface_mm + SURFACE_TO_CENTRE * diameter_mm / 2
    # The size is measured at the silhouette, which lies at the centre's depth: refine once.
    diameter_mm = blob.diameter_px * z / intrinsics.fx
    z = surface_mm + SURFACE_TO_CENTRE * diameter_mm / 2
    u, v = blob.center_px
    # OpenCV convention: the centre of pixel index (u, v) is at (u, v).
    x = (u - intrinsics.cx) * z / intrinsics.fx
    y = (v - intrinsics.cy) * z / intrinsics.fy
    cam = Vec3(x, y, z)
    # R @ cam + t with Python floats (the numpy round trip costs more than the arithmetic).
    (r0, r1, r2), t = arm_from_camera.rotation.tolist(), arm_from_camera.translation.tolist()
    arm = Vec3(
        r0[0] * x + r0[1] * y + r0[2] * z + t[0],
        r1[0] * x + r1[1] * y + r1[2] * z + t[1],
        r2[0] * x + r2[1] * y + r2[2] * z + t[2],
    )
    return Localised(
        center_camera_mm=cam,
        center_arm_mm=arm,
        diameter_mm=diameter_mm,
        height_mm=blob.height_px * z / intrinsics.fy,
        surface_depth_mm=surface_mm,
    )


def painted_on_surface(blob: Blob, depth_mm: npt.NDArray[np.uint16], surface_mm: float) -> bool:
    """True when the blob is flat in depth and flush with its surroundings (a label on the
    gutter, a sign on a post): the 3D cue that separates red paint from red fruit."""
    x0, y0, x1, y1 = blob.bbox_px
    values = depth_mm[y0:y1, x0:x1][blob.mask]
    values = values[values > 0]
    if values.size < 2 * MIN_DEPTH_SAMPLES:
        return False
    # The central spread ignores pixels of a stem or leaf edge in front.
    k30, k70 = int(0.3 * (values.size - 1)), int(0.7 * (values.size - 1))
    ordered = np.partition(values, (k30, k70))  # the two order statistics, without a full sort
    p30, p70 = ordered[k30], ordered[k70]
    if float(p70 - p30) >= FLAT_SPREAD_MM:
        return False
    pad = max(2, int(0.3 * blob.diameter_px))
    height, width = depth_mm.shape
    rx0, ry0 = max(0, x0 - pad), max(0, y0 - pad)
    rx1, ry1 = min(width, x1 + pad), min(height, y1 + pad)
    ring = np.ones((ry1 - ry0, rx1 - rx0), dtype=bool)
    ring[y0 - ry0 : y1 - ry0, x0 - rx0 : x1 - rx0] &= ~blob.mask
    around = depth_mm[ry0:ry1, rx0:rx1][ring]
    around = around[around > 0].astype(np.float32)
    if around.size < MIN_DEPTH_SAMPLES:
        return False
    flush = float(np.mean(np.abs(around - surface_mm) <= FLUSH_MM))
    return flush >= FLUSH_SHARE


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
