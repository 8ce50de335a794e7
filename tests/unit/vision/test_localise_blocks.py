"""3D localisation and the obstacle blocks on synthetic depth images."""

from __future__ import annotations

import numpy as np
import pytest

from harvestbot.config.models import CameraConfig
from harvestbot.core.blocks import Layer, block_boxes, under_box
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import BlockName
from harvestbot.vision.blocks import (
    _block_codes,
    _point_rays,
    _under_target,
    obstacle_blocks_many,
    ray_stack,
)
from harvestbot.vision.localise import berry_depth, localise, painted_on_surface
from harvestbot.vision.segment import Blob

CAMERA = CameraConfig()
INTR = CAMERA.intrinsics()
ARM_FROM_CAMERA = CAMERA.extrinsic.arm_from_camera()
CAMERA_FROM_ARM = ARM_FROM_CAMERA.inverse()


def _project(p_arm: Vec3) -> tuple[float, float, float]:
    c = CAMERA_FROM_ARM.apply_vec(p_arm)
    return INTR.fx * c.x / c.z + INTR.cx, INTR.fy * c.y / c.z + INTR.cy, c.z


def _sphere(depth: np.ndarray, centre: Vec3, radius: float) -> Blob:
    """Draw a sphere's front surface into ``depth``; return its blob."""
    u, v, z = _project(centre)
    r_px = INTR.fx * radius / z
    ys, xs = np.mgrid[0 : depth.shape[0], 0 : depth.shape[1]]
    rho2 = ((xs - u) ** 2 + (ys - v) ** 2) / (r_px * r_px)
    inside = rho2 < 1
    depth[inside] = np.rint(z - radius * np.sqrt(1 - rho2[inside])).astype(np.uint16)
    y0, y1 = int(ys[inside].min()), int(ys[inside].max()) + 1
    x0, x1 = int(xs[inside].min()), int(xs[inside].max()) + 1
    mask = inside[y0:y1, x0:x1]
    return Blob(
        bbox_px=(x0, y0, x1, y1), mask=mask, area_px=int(mask.sum()),
        center_px=(u, v), diameter_px=2 * r_px, height_px=2 * r_px, ripeness=1.0, score=1.0,
    )  # fmt: skip


def test_sphere_centre_and_diameter_recovered():
    depth = np.full((480, 640), 1500, np.uint16)
    centre = Vec3(500.0, 300.0, 350.0)
    blob = _sphere(depth, centre, 17.0)
    surface = berry_depth(blob, depth, 200, 3000)
    assert surface is not None
    loc = localise(blob, surface, INTR, ARM_FROM_CAMERA)
    assert loc.center_arm_mm.distance_to(centre) < 3.0
    assert loc.diameter_mm == pytest.approx(34.0, abs=2.0)


def test_depth_with_too_many_holes_is_unusable():
    depth = np.full((480, 640), 1500, np.uint16)
    blob = _sphere(depth, Vec3(500.0, 300.0, 350.0), 17.0)
    x0, y0, x1, y1 = blob.bbox_px
    depth[y0:y1, x0:x1][blob.mask] = 0
    assert berry_depth(blob, depth, 200, 3000) is None


def test_flat_blob_flush_with_a_wall_is_paint():
    depth = np.full((480, 640), 946, np.uint16)  # a flat gutter face
    blob = _sphere(np.zeros_like(depth), Vec3(500.0, 380.0, 420.0), 15.0)
    assert painted_on_surface(blob, depth, 946.0)
    hanging = np.full((480, 640), 1500, np.uint16)
    berry = _sphere(hanging, Vec3(500.0, 300.0, 350.0), 17.0)
    assert not painted_on_surface(berry, hanging, float(berry_depth(berry, hanging, 200, 3000)))


def _wall_points(depth: np.ndarray, lo: Vec3, hi: Vec3, step: float = 1.5) -> None:
    """Fill the pixels that see a box's front face with the face's depth."""
    for x in np.arange(lo.x, hi.x, step):
        for z in np.arange(lo.z, hi.z, step):
            u, v, d = _project(Vec3(float(x), lo.y, float(z)))
            iu, iv = round(u), round(v)
            if 0 <= iu < 640 and 0 <= iv < 480:
                depth[iv, iu] = round(d)


def test_blocks_find_an_obstacle_left_front_and_ignore_the_target():
    depth = np.zeros((480, 640), np.uint16)
    centre = Vec3(600.0, 300.0, 350.0)
    blob = _sphere(depth, centre, 17.0)
    surface = berry_depth(blob, depth, 200, 3000)
    loc = localise(blob, float(surface), INTR, ARM_FROM_CAMERA)
    w = loc.diameter_mm
    box = block_boxes(loc.center_arm_mm, (w, w, loc.height_mm))[(Layer.TOP, BlockName.LF)]
    lo, hi = box.lo, box.hi
    # An unripe berry's face inside the top left-front block.
    _wall_points(depth, Vec3(lo.x + 2, (lo.y + hi.y) / 2, lo.z + 2), Vec3(hi.x - 2, 0, hi.z - 2))
    (blocks,) = obstacle_blocks_many(
        [(loc, blob)], depth, INTR, ARM_FROM_CAMERA, CAMERA_FROM_ARM, threshold=50,
        table_screen_mm=60.0, depth_min_mm=200, depth_max_mm=3000,
    )  # fmt: skip
    assert blocks.top_occupied == {BlockName.LF}
    assert blocks.bottom_occupied == frozenset()
    assert sum(blocks.top.as_dict().values()) > 50  # the target's own points are excluded


def test_bottom_blocks_and_table_screening():
    depth = np.zeros((480, 640), np.uint16)
    centre = Vec3(600.0, 300.0, 350.0)
    blob = _sphere(depth, centre, 17.0)
    loc = localise(blob, float(berry_depth(blob, depth, 200, 3000)), INTR, ARM_FROM_CAMERA)
    w = loc.diameter_mm
    box = block_boxes(loc.center_arm_mm, (w, w, loc.height_mm))[(Layer.BOTTOM, BlockName.RF)]
    lo, hi = box.lo, box.hi
    _wall_points(depth, Vec3(lo.x + 2, (lo.y + hi.y) / 2, lo.z + 5), Vec3(hi.x - 2, 0, hi.z - 5))
    # A wall far behind (the gutter) in front of the camera's view below: screened out.
    _wall_points(depth, Vec3(lo.x - 60, 380.0, lo.z), Vec3(lo.x - 10, 0, hi.z))
    kw = {"threshold": 50, "depth_min_mm": 200, "depth_max_mm": 3000}
    (blocks,) = obstacle_blocks_many(
        [(loc, blob)], depth, INTR, ARM_FROM_CAMERA, CAMERA_FROM_ARM, table_screen_mm=60.0, **kw
    )
    assert blocks.bottom_occupied == {BlockName.RF}
    assert blocks.top_occupied == frozenset()


@pytest.mark.parametrize("under", [True, False])
def test_a_berry_hanging_under_the_target_fills_the_under_column(under):
    depth = np.zeros((480, 640), np.uint16)
    centre = Vec3(600.0, 300.0, 350.0)
    blob = _sphere(depth, centre, 17.0)
    loc = localise(blob, float(berry_depth(blob, depth, 200, 3000)), INTR, ARM_FROM_CAMERA)
    # A 20 mm unripe berry under the target's tip, or the same beside it (33 mm to the left).
    dx = 0.0 if under else -33.0
    _sphere(depth, Vec3(centre.x + dx, centre.y, loc.center_arm_mm.z - loc.height_mm / 2 - 12), 10)
    (blocks,) = obstacle_blocks_many(
        [(loc, blob)], depth, INTR, ARM_FROM_CAMERA, CAMERA_FROM_ARM, threshold=50,
        table_screen_mm=60.0, depth_min_mm=200, depth_max_mm=3000,
    )  # fmt: skip
    assert blocks.under_occupied is under
    if under:
        assert blocks.under > 50 / 3
        assert BlockName.F in blocks.bottom_occupied  # its visible face is in front of O
    else:
        assert blocks.under == 0 and blocks.bottom_occupied == {BlockName.LF}


def test_under_column_classifier_matches_the_core_layout():
    rng = np.random.default_rng(11)
    centre, w, h = Vec3(600.0, 300.0, 350.0), 30.0, 36.0
    column = under_box(centre, (w, w, h))
    rel = rng.uniform([-1.0, -1.0, -2.5], [1.0, 1.0, 0.5], size=(3000, 3))
    inside = _under_target(*rel.T.astype(np.float32))
    for (xn, yn, zn), hit in zip(rel, inside, strict=True):
        assert hit == column.contains(Vec3(centre.x + xn * w, centre.y + yn * w, centre.z + zn * h))
    assert 150 < int(inside.sum()) < 400  # about 1 in 12: both outcomes were exercised


def test_block_classifier_matches_the_core_layout():
    # The vectorised classifier and harvestbot.core.blocks describe the same twelve blocks.
    rng = np.random.default_rng(7)
    centre, w, h = Vec3(600.0, 300.0, 350.0), 30.0, 36.0
    boxes = block_boxes(centre, (w, w, h))
    names = list(BlockName)
    rel = rng.uniform([-2.0, -2.0, -4.5], [2.0, 2.0, 1.5], size=(3000, 3))
    codes = _block_codes(*rel.T.astype(np.float32))
    for (xn, yn, zn), code in zip(rel, codes.astype(int), strict=True):
        p = Vec3(centre.x + xn * w, centre.y + yn * w, centre.z + zn * h)
        hits = [k for k, b in boxes.items() if b.contains(p)]
        want = 12 if not hits else 6 * (hits[0][0] is Layer.BOTTOM) + names.index(hits[0][1])
        assert len(hits) <= 1
        assert code == want


def test_ray_stack_and_per_point_rays_agree_bit_for_bit():
    # The pipeline reads the ray stack when the frame's intrinsics match the camera's and
    # computes the rays otherwise: both must give the same counts, so the same bits.
    stack = ray_stack(INTR, ARM_FROM_CAMERA)
    pixel = np.arange(INTR.width * INTR.height, dtype=np.intp)
    read = _point_rays(INTR, ARM_FROM_CAMERA, pixel, INTR.width, stack)
    computed = _point_rays(INTR, ARM_FROM_CAMERA, pixel, INTR.width, None)
    assert read.dtype == computed.dtype == np.float32
    assert read.tobytes() == computed.tobytes()
