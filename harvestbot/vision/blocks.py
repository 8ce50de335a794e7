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

A block is occupied when it holds more than ``threshold`` points (the paper: 50). Counts are
"640x480-equivalent" points: the cloud is sampled with a stride ``k`` (2 at 640 px, scaled with
the width) and each point counts ``k^2 * (640 / width)^2``, so the threshold keeps its meaning.
The target's own pixels are excluded, and points farther than ``table_screen_mm`` behind the
target's centre (the gutter, the next row) are screened out by distance.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from harvestbot.core.geometry import RigidTransform
from harvestbot.core.types import BlockCounts, BlockName, CameraIntrinsics, ObstacleBlocks
from harvestbot.vision.localise import Localised
from harvestbot.vision.segment import REFERENCE_WIDTH_PX, Blob

_TOP = (BlockName.LF, BlockName.LR, BlockName.F, BlockName.R, BlockName.RF, BlockName.RR)
#: The cloud is sampled every this many pixels at 640 px width (more in wider images); each
#: sampled point counts for stride^2 (640 / width)^2 points, so counts stay 640x480-equivalent
#: and the paper's 50-point threshold keeps its meaning at a quarter of the work.
BLOCK_STRIDE_AT_640 = 2


def block_bounds(
    center: npt.NDArray[np.float64], w: float, h: float
) -> dict[tuple[str, BlockName], tuple[tuple[float, float], ...]]:
    """Axis-aligned bounds ``((x0, x1), (y0, y1), (z0, z1))`` of each block, keyed by
    ``("top" | "bottom", name)`` (for drawing and tests)."""
    cx, cy, cz = (float(v) for v in center)
    d = w
    cols = {"L": (cx - 1.5 * w, cx - 0.5 * w), "C": (cx - 0.5 * w, cx + 0.5 * w)}
    cols["R"] = (cx + 0.5 * w, cx + 1.5 * w)
    front, rear = (cy - 1.5 * d, cy), (cy, cy + 1.5 * d)
    top_z = (cz - h / 2, cz + h / 2)
    bottom_z = (cz - h / 2 - 3 * h, cz - h / 2)
    out: dict[tuple[str, BlockName], tuple[tuple[float, float], ...]] = {
        ("top", BlockName.LF): (cols["L"], front, top_z),
        ("top", BlockName.LR): (cols["L"], rear, top_z),
        ("top", BlockName.F): (cols["C"], (cy - 1.5 * d, cy - 0.5 * d), top_z),
        ("top", BlockName.R): (cols["C"], (cy + 0.5 * d, cy + 1.5 * d), top_z),
        ("top", BlockName.RF): (cols["R"], front, top_z),
        ("top", BlockName.RR): (cols["R"], rear, top_z),
    }
    for name, col, row in (
        (BlockName.LF, "L", front),
        (BlockName.LR, "L", rear),
        (BlockName.F, "C", front),
        (BlockName.R, "C", rear),
        (BlockName.RF, "R", front),
        (BlockName.RR, "R", rear),
    ):
        out[("bottom", name)] = (cols[col], row, bottom_z)
    return out


def obstacle_blocks(
    target: Localised,
    blob: Blob,
    depth_mm: npt.NDArray[np.uint16],
    intrinsics: CameraIntrinsics,
    arm_from_camera: RigidTransform,
    camera_from_arm: RigidTransform,
    *,
    threshold: int,
    table_screen_mm: float,
    depth_min_mm: float,
    depth_max_mm: float,
    rays: RayMaps | None = None,
) -> ObstacleBlocks:
    """Count the point cloud in the twelve blocks around ``target``.

    ``rays`` (from :func:`ray_maps` for this image size) saves recomputing the viewing rays.
    """
    c = target.center_arm_mm.to_array()
    w = max(target.diameter_mm, 1.0)
    h = max(target.height_mm, 1.0)
    height, width = depth_mm.shape
    stride = max(1, round(BLOCK_STRIDE_AT_640 * width / REFERENCE_WIDTH_PX))
    weight = stride * stride * (REFERENCE_WIDTH_PX / width) ** 2
    # The image region that can hold block points: project the corners of the whole ROI.
    lo = c + np.array([-1.5 * w, -1.5 * w, -h / 2 - 3 * h])
    hi = c + np.array([1.5 * w, 1.5 * w, h / 2])
    corners = np.where(_CORNER_PICK, hi, lo)
    cam = corners @ camera_from_arm.rotation.T + camera_from_arm.translation
    if np.any(cam[:, 2] <= 1.0):
        return _empty(threshold)
    us = intrinsics.fx * cam[:, 0] / cam[:, 2] + intrinsics.cx
    vs = intrinsics.fy * cam[:, 1] / cam[:, 2] + intrinsics.cy
    u0, u1 = max(0, int(us.min())), min(width, int(us.max()) + 2)
    v0, v1 = max(0, int(vs.min())), min(height, int(vs.max()) + 2)
    if u0 >= u1 or v0 >= v1:
        return _empty(threshold)
    roi = depth_mm[v0:v1:stride, u0:u1:stride]
    far = min(depth_max_mm, target.center_camera_mm.z + table_screen_mm)
    bad = (roi < depth_min_mm) | (roi > far)
    # The target's own points are not obstacles.
    bx0, by0, bx1, by1 = blob.bbox_px
    ox0, oy0 = max(bx0, u0), max(by0, v0)
    ox1, oy1 = min(bx1, u1), min(by1, v1)
    if ox0 < ox1 and oy0 < oy1:
        own = np.zeros((v1 - v0, u1 - u0), dtype=bool)
        own[oy0 - v0 : oy1 - v0, ox0 - u0 : ox1 - u0] = blob.mask[
            oy0 - by0 : oy1 - by0, ox0 - bx0 : ox1 - bx0
        ]
        bad |= own[::stride, ::stride]
    z = roi.astype(np.float32)
    z[bad] = np.nan  # NaN fails every comparison below
    # Back-project and move to the arm frame relative to the target centre in one go:
    # p_arm - c = z * (R @ [rx, ry, 1]) + (t - c), with rx along columns and ry along rows.
    # Python floats keep the arithmetic in float32 (numpy float64 scalars would promote it).
    off = (arm_from_camera.translation - c).tolist()
    if rays is not None and rays[0].shape == depth_mm.shape:
        ax, ay, az = (r[v0:v1:stride, u0:u1:stride] for r in rays)
    else:
        ax, ay, az = _rays(intrinsics, arm_from_camera, (u0, u1, v0, v1), stride)
    dx = z * ax + off[0]
    dy = z * ay + off[1]
    dz = z * az + off[2]
    counts = np.bincount(_block_codes(dx, dy, dz, w, h), minlength=12) * weight
    n = [round(float(v)) for v in counts]
    top = BlockCounts(**{b.value: n[i] for i, b in enumerate(_TOP)})
    bottom = BlockCounts(**{b.value: n[6 + i] for i, b in enumerate(_TOP)})
    return ObstacleBlocks(top=top, bottom=bottom, threshold=threshold)


RayMaps = tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.float32]]


def _rays(
    intrinsics: CameraIntrinsics,
    arm_from_camera: RigidTransform,
    box: tuple[int, int, int, int],
    stride: int = 1,
) -> RayMaps:
    """Arm-frame direction (per unit camera depth) of every pixel's ray in ``box``."""
    u0, u1, v0, v1 = box
    rx = ((np.arange(u0, u1, stride, dtype=np.float32) - intrinsics.cx) / intrinsics.fx)[None, :]
    ry = ((np.arange(v0, v1, stride, dtype=np.float32) - intrinsics.cy) / intrinsics.fy)[:, None]
    rot = arm_from_camera.rotation.tolist()
    out = tuple(
        np.ascontiguousarray(
            np.broadcast_to(rot[k][0] * rx + rot[k][1] * ry + rot[k][2], (ry.size, rx.size)),
            dtype=np.float32,
        )
        for k in range(3)
    )
    return out[0], out[1], out[2]


def ray_maps(intrinsics: CameraIntrinsics, arm_from_camera: RigidTransform) -> RayMaps:
    """Full-image ray directions in the arm frame (read-only; compute once per camera)."""
    maps = _rays(intrinsics, arm_from_camera, (0, intrinsics.width, 0, intrinsics.height))
    for m in maps:
        m.setflags(write=False)
    return maps


#: Which corners of the ROI box take the upper bound on each axis (all eight combinations).
_CORNER_PICK = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], dtype=bool)


def _block_codes(
    dx: npt.NDArray[np.float32],
    dy: npt.NDArray[np.float32],
    dz: npt.NDArray[np.float32],
    w: float,
    h: float,
) -> npt.NDArray[np.intp]:
    """Block index of every point inside a block: ``2 * column + rear`` (column 0 left, 1 centre,
    2 right; rear 0/1), plus 6 for the bottom layer; that is ``_TOP`` order in each layer."""
    d = w = float(w)
    h = float(h)
    col = np.floor(dx * (1.0 / w) + 1.5)
    inside = (col >= 0) & (col <= 2) & (np.abs(dy) < 1.5 * d) & (dz >= -3.5 * h) & (dz <= 0.5 * h)
    bottom = dz < -0.5 * h
    # The centre of the top layer is the target's own box, not a block.
    inside &= ~(~bottom & (col == 1) & (np.abs(dy) < 0.5 * d))
    code = 2 * col[inside] + (dy[inside] >= 0) + 6 * bottom[inside]
    out: npt.NDArray[np.intp] = code.astype(np.intp)
    return out


def _empty(threshold: int) -> ObstacleBlocks:
    return ObstacleBlocks(top=BlockCounts(), bottom=BlockCounts(), threshold=threshold)
