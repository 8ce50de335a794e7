"""The twelve ROI obstacle blocks around a target (paper section 8.1.1), from the point cloud.

Block sizes follow the target's bounding box (width ``w`` along x, depth ``d = w`` along y since
the camera cannot see it, height ``h`` along z), in the arm frame (docs/conventions.md: front/rear
are -y/+y, left/right -x/+x):

- top blocks, at the target's height ``[cz - h/2, cz + h/2]``: front ``F`` and rear ``R`` are the
  target's size (``w x d``) just in front of/behind it; the left and right blocks ``LF, LR, RF, RR``
  are ``w`` wide and ``1.5 d`` long, in front of (``y < cy``) or behind (``y >= cy``) the
  centre;
- bottom blocks, below the target ``[cz - h/2 - 3h, cz - h/2]``: three columns (left, centre,
  right) by two rows (front, rear), each as long and wide as the top left/right blocks
  (``w x 1.5 d``) and three times the target's height.

Also counted: the points in the *under column* (the target's own footprint one target height under
its tip, :func:`harvestbot.core.blocks.under_box`), ``ObstacleBlocks.under``.

A block is occupied when it holds more than ``threshold`` points (the paper: 50). Counts are
"640x480-equivalent" points: the cloud is sampled with a stride ``k`` (2 at 640 px, scaled with
the width) and each point counts ``k^2 * (640 / width)^2``, so the threshold keeps its meaning.
The target's own pixels are excluded, and points farther than ``table_screen_mm`` behind the
target's centre (the gutter, the next row) are screened out by distance.

The layout as boxes (for drawing and tests) is :func:`harvestbot.core.blocks.block_boxes` with size
``(w, w, h)``; the classifier here uses the same span constants.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from harvestbot.core.blocks import BOTTOM_HEIGHT, HALF_SPAN, HALF_TARGET, UNDER_HEIGHT
from harvestbot.core.geometry import RigidTransform
from harvestbot.core.types import BlockCounts, CameraIntrinsics, ObstacleBlocks
from harvestbot.vision.localise import Localised
from harvestbot.vision.segment import REFERENCE_WIDTH_PX, Blob

#: The cloud is sampled every this many pixels at 640 px width (more in wider images); each
#: sampled point counts for stride^2 (640 / width)^2 points, so counts stay 640x480-equivalent
#: and the paper's 50-point threshold keeps its meaning at a quarter of the work.
BLOCK_STRIDE_AT_640 = 2


def obstacle_blocks_many(
    targets: Sequence[tuple[Localised, Blob]],
    depth_mm: npt.NDArray[np.uint16],
    intrinsics: CameraIntrinsics,
    arm_from_camera: RigidTransform,
    camera_from_arm: RigidTransform,
    *,
    threshold: int,
    table_screen_mm: float,
    depth_min_mm: float,
    depth_max_mm: float,
    rays: RayStack | None = None,
) -> list[ObstacleBlocks]:
    """Count the point cloud in the twelve blocks around every target of one frame, in one
    vectorised pass.

    Each target's region of the sampled cloud is cut out and the regions are concatenated, so
    the back-projection and the block assignment run once per frame instead of once per berry
    (per-call overhead, not arithmetic, dominated the per-target version). ``rays``: from
    :func:`ray_stack` for this image size, else the rays are computed here.
    """
    if not targets:
        return []
    height, width = depth_mm.shape
    stride = max(1, round(BLOCK_STRIDE_AT_640 * width / REFERENCE_WIDTH_PX))
    weight = stride * stride * (REFERENCE_WIDTH_PX / width) ** 2
    n_t = len(targets)
    # Per target, with Python floats (a dozen targets: cheaper than a dozen numpy calls; the
    # same IEEE operations as the array expressions): the corners of the whole ROI box (lower
    # and upper per axis), the table screen, and the arm-frame offsets and scales the points
    # are measured in.
    tx, ty, tz = arm_from_camera.translation.tolist()
    bounds = []
    far = []
    frame = []
    for t, _ in targets:
        c = t.center_arm_mm
        w, h = max(t.diameter_mm, 1.0), max(t.height_mm, 1.0)
        bounds.append(
            (
                (c.x + -HALF_SPAN * w, c.y + -HALF_SPAN * w, c.z + (-h / 2 - BOTTOM_HEIGHT * h)),
                (c.x + HALF_SPAN * w, c.y + HALF_SPAN * w, c.z + h / 2),
            )
        )
        far.append(math.floor(min(depth_max_mm, t.center_camera_mm.z + table_screen_mm)))
        frame.append((tx - c.x, ty - c.y, tz - c.z, 1.0 / w, 1.0 / w, 1.0 / h))
    # The image region that can hold block points: project the corners of each whole ROI.
    corners = np.array(bounds)[:, _CORNER_PICK, _AXES]  # (T, 8, 3)
    cam = corners @ camera_from_arm.rotation.T + camera_from_arm.translation
    # Corners at or behind the camera make the target unusable (below); a positive depth keeps
    # their arithmetic finite (cheaper than silencing numpy's warnings).
    k = np.array([intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy, width, height])
    uv = cam[..., :2] * k[:2] / np.maximum(cam[..., 2:], 1e-6)
    uv += k[2:4]
    # int() of each bound as before (truncation), clipped to the image: u0, v0, u1, v1.
    ext = np.trunc(np.concatenate([uv.min(axis=1), uv.max(axis=1)], axis=1))
    ext[:, 2:] += 2
    np.minimum(np.maximum(ext, 0, out=ext), k[[4, 5, 4, 5]], out=ext)
    usable = (cam[..., 2] > 1.0).all(axis=1) & (ext[:, :2] < ext[:, 2:]).all(axis=1)
    ext[~usable] = 0
    if rays is not None and rays.shape[1:] != depth_mm.shape:
        rays = None  # rays for another image size
    # Integer depths: compare with integer bounds (the table screen is per target); depth 0
    # is no depth.
    near = max(1, math.ceil(depth_min_mm))
    zs: list[npt.NDArray[np.uint16]] = []
    size_list = [0] * n_t
    col_list = [1] * n_t  # sampled columns of each target's region
    base_list = [0] * n_t  # image index of its first sampled pixel
    box_list = ext.astype(np.intp).tolist()
    for i, ((_, blob), (u0, v0, u1, v1)) in enumerate(zip(targets, box_list, strict=True)):
        if u0 >= u1:
            continue
        roi = depth_mm[v0:v1:stride, u0:u1:stride].copy()
        # The target's own points are not obstacles: their depth becomes 0 (none) here.
        bx0, by0, bx1, by1 = blob.bbox_px
        ox0, oy0 = max(bx0, u0), max(by0, v0)
        ox1, oy1 = min(bx1, u1), min(by1, v1)
        if ox0 < ox1 and oy0 < oy1:
            # Sampled pixels u0 + k * stride inside the box: the first at or after ox0.
            kx0, ky0 = -(-(ox0 - u0) // stride), -(-(oy0 - v0) // stride)
            sx0, sy0 = u0 + kx0 * stride, v0 + ky0 * stride
            if sx0 < ox1 and sy0 < oy1:
                own = blob.mask[sy0 - by0 : oy1 - by0 : stride, sx0 - bx0 : ox1 - bx0 : stride]
                roi[ky0 : ky0 + own.shape[0], kx0 : kx0 + own.shape[1]][own] = 0
        zs.append(roi.ravel())
        size_list[i], col_list[i], base_list[i] = roi.size, roi.shape[1], v0 * width + u0
    counts = np.zeros((n_t, 13))
    under = np.zeros(n_t)
    if zs:
        sizes, cols = np.array(size_list), np.array(col_list)
        raw = np.concatenate(zs)
        ok = (raw >= near) & (raw <= np.array(far, dtype=np.int32).repeat(sizes))
        # Only a few percent of the region's points survive (most lie far behind, beyond the
        # table screen): back-project those alone.
        # (Array methods: numpy's module-level wrappers cost a few microseconds each.)
        sel = ok.nonzero()[0]
        ends = sizes.cumsum()
        tid = ends.searchsorted(sel, side="right")
        row, col = np.divmod(sel - (ends - sizes)[tid], cols[tid])
        # The image index (v0 + stride * row) * W + u0 + stride * col.
        pixel = np.array(base_list)[tid] + stride * (row * width + col)
        ray = _point_rays(intrinsics, arm_from_camera, pixel, width, rays)
        # Arm-frame offsets from each target's centre, x and y in units of its width, z of its
        # height: p = (z * ray + (t - c)) * scale, float32 like the cloud.
        each = np.array(frame, dtype=np.float32).T[:, tid]  # offsets t - c, then scales
        p = (raw[sel].astype(np.float32) * ray + each[:3]) * each[3:]
        code = _block_codes(p[0], p[1], p[2]).astype(np.intp) + 13 * tid
        counts = np.bincount(code, minlength=13 * n_t).reshape(n_t, 13) * weight
        under = np.bincount(tid[_under_target(p[0], p[1], p[2])], minlength=n_t) * weight
    out = []
    # np.rint rounds half to even, as round() did.
    for n, u in zip(
        np.rint(counts[:, :12]).astype(np.int64).tolist(),
        np.rint(under).astype(np.int64).tolist(),
        strict=True,
    ):
        # BlockCounts' fields are in BlockName order, as the codes are.
        out.append(ObstacleBlocks(BlockCounts(*n[:6]), BlockCounts(*n[6:]), threshold, u))
    return out


#: Arm-frame viewing-ray directions (per unit camera depth) of every pixel: shape (3, height,
#: width), the x, y, z components.
RayStack = npt.NDArray[np.float32]


def _ray_directions(
    intrinsics: CameraIntrinsics,
    arm_from_camera: RigidTransform,
    u: npt.NDArray[np.intp],
    v: npt.NDArray[np.intp],
) -> list[npt.NDArray[np.float32]]:
    """Arm-frame direction (per unit camera depth) of the rays through pixels ``(u, v)``
    (broadcast against each other): x, y, z components, in float32. The one formula behind
    :func:`ray_stack` and the per-point fallback, so both give the same bits."""
    rx = (u.astype(np.float32) - intrinsics.cx) / intrinsics.fx
    ry = (v.astype(np.float32) - intrinsics.cy) / intrinsics.fy
    rot = arm_from_camera.rotation.tolist()
    return [rot[k][0] * rx + rot[k][1] * ry + rot[k][2] for k in range(3)]


def _point_rays(
    intrinsics: CameraIntrinsics,
    arm_from_camera: RigidTransform,
    pixel: npt.NDArray[np.intp],
    width: int,
    rays: RayStack | None,
) -> npt.NDArray[np.float32]:
    """Arm-frame ray directions ``(3, N)`` of the pixels with image index ``pixel`` (``v *
    width + u``): read from ``rays`` when given, else computed (same bits)."""
    if rays is not None:
        return np.asarray(rays.reshape(3, -1).take(pixel, axis=1))
    v, u = np.divmod(pixel, width)
    return np.stack(_ray_directions(intrinsics, arm_from_camera, u, v))


def ray_stack(intrinsics: CameraIntrinsics, arm_from_camera: RigidTransform) -> RayStack:
    """Full-image ray directions in the arm frame as one read-only ``(3, height, width)`` array
    (x, y, z components; compute once per camera)."""
    u = np.arange(intrinsics.width)[None, :]
    v = np.arange(intrinsics.height)[:, None]
    shape = (intrinsics.height, intrinsics.width)
    dirs = _ray_directions(intrinsics, arm_from_camera, u, v)
    stack = np.stack([np.broadcast_to(d, shape) for d in dirs])
    stack.setflags(write=False)
    return stack


#: Which corners of the ROI box take the upper bound (1) on each axis (all eight
#: combinations), and the axis of each coordinate: indices into (lower/upper, axis).
_CORNER_PICK = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], dtype=np.intp)
_AXES = np.array([[0, 1, 2]] * 8, dtype=np.intp)
#: Bottom of the bottom blocks below the target's centre, in units of its height (-3.5).
_FLOOR = -(HALF_TARGET + BOTTOM_HEIGHT)


def _under_target(
    xn: npt.NDArray[np.float32],
    yn: npt.NDArray[np.float32],
    zn: npt.NDArray[np.float32],
) -> npt.NDArray[np.bool_]:
    """Points in the under column (:func:`harvestbot.core.blocks.under_box`; coordinates as for
    :func:`_block_codes`)."""
    half = np.float32(HALF_TARGET)
    floor = np.float32(-HALF_TARGET - UNDER_HEIGHT)
    return (np.abs(xn) < half) & (np.abs(yn) < half) & (zn < -half) & (zn >= floor)


def _block_codes(
    xn: npt.NDArray[np.float32],
    yn: npt.NDArray[np.float32],
    zn: npt.NDArray[np.float32],
) -> npt.NDArray[np.float32]:
    """Block index of every point: ``2 * column + rear`` (column 0 left, 1 centre, 2 right;
    rear 0/1), plus 6 for the bottom layer (``BlockName`` order in each layer); 12 outside every
    block. Coordinates are relative to the target centre, x and y in units of its width
    ``w = d``, z in units of its height ``h``."""
    col = np.floor(xn + np.float32(HALF_SPAN))
    ay = np.abs(yn)
    inside = (col >= 0) & (col <= 2) & (ay < HALF_SPAN) & (zn >= _FLOOR) & (zn <= HALF_TARGET)
    bottom = zn < -HALF_TARGET
    # The centre of the top layer is the target's own box, not a block.
    inside &= bottom | (col != 1) | (ay >= HALF_TARGET)
    code = 2 * col + (yn >= 0) + 6 * bottom
    out: npt.NDArray[np.float32] = np.where(inside, code, np.float32(12))
    return out
