"""Ground-truth obstacle blocks of a scene's targets, from geometry instead of a rendered frame.

Every other berry and every leaf is sampled as the points a camera at ``camera_distance_mm`` in
front would see on it without occlusion: a grid with the camera's pixel footprint (distance / fx,
about 1.9 mm at 866 mm with the default 640 px camera) over the berry's front surface (its
horizontal sections from :func:`berry_radius_at`, tilt ignored) and over the leaf's ellipse. So
counts are "640x480-equivalent" points like the vision layer's and the paper's threshold of 50
keeps its meaning (a 22 mm unripe berry fully inside one block gives about 100 points).
Blocks follow :mod:`harvestbot.planning.blocks` with the target size the planner assumes
(:func:`harvestbot.planning.blocks.size_from_diameter`). Coordinates: the row frame is the arm
frame with the base at the segment's origin (``base_x_mm`` shifts it).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from harvestbot.config.models import CameraConfig
from harvestbot.core.geometry import Vec3, rotation_from_rpy
from harvestbot.core.types import BlockCounts, BlockName, ObstacleBlocks, Target
from harvestbot.planning.blocks import Box, Layer, block_boxes, size_from_diameter, under_box
from harvestbot.sim.scene import BerrySpec, LeafSpec, Scene, berry_radius_at

F64 = npt.NDArray[np.float64]


def _berry_points(b: BerrySpec, step: float) -> F64:
    """Front-surface points of a berry (row frame)."""
    cx, cy, cz = b.center_mm
    zs = np.arange(-0.6 * b.length_mm, 0.4 * b.length_mm, step)
    pts: list[tuple[float, float, float]] = []
    for dz in zs:
        r = berry_radius_at(b, float(dz))
        if r <= 0:
            continue
        for dx in np.arange(-r, r, step):
            pts.append((cx + dx, cy - math.sqrt(max(0.0, r * r - dx * dx)), cz + dz))
    return np.array(pts, dtype=np.float64).reshape(-1, 3)


def _leaf_points(leaf: LeafSpec, step: float) -> F64:
    """Points of a leaf's ellipse on its plane (row frame), as the renderer orients it."""
    rot = rotation_from_rpy(0.0, 0.0, math.radians(leaf.yaw_deg)) @ rotation_from_rpy(
        math.radians(leaf.pitch_deg), 0.0, 0.0
    )
    hw, hl = leaf.size_mm[0] / 2, leaf.size_mm[1] / 2
    a, b = np.meshgrid(np.arange(-hw, hw, step), np.arange(-hl, hl, step))
    inside = (a / hw) ** 2 + (b / hl) ** 2 <= 1.0
    local = np.stack([a[inside], b[inside], np.zeros(int(inside.sum()))], axis=1)
    return np.asarray(local @ rot.T + np.asarray(leaf.center_mm), dtype=np.float64)


def scene_points(scene: Scene, camera: CameraConfig, camera_distance_mm: float) -> dict[str, F64]:
    """Sampled points of every berry and leaf, keyed by id (row frame, mm)."""
    step = camera_distance_mm / camera.fx * (camera.width / 640.0)
    out: dict[str, F64] = {b.id: _berry_points(b, step) for b in scene.berries()}
    out.update({leaf.id: _leaf_points(leaf, step) for leaf in scene.leaves()})
    return out


def truth_blocks(
    scene: Scene,
    berry: BerrySpec,
    points: dict[str, F64],
    threshold: int,
    base_x_mm: float = 0.0,
) -> ObstacleBlocks:
    """Counts of other objects' points in the twelve blocks of ``berry``."""
    center = Vec3(berry.center_mm[0] - base_x_mm, berry.center_mm[1], berry.center_mm[2])
    size = size_from_diameter(berry.diameter_mm)
    boxes = block_boxes(center, size)
    under_column = under_box(center, size)
    under = 0
    counts: dict[Layer, dict[BlockName, int]] = {
        Layer.TOP: dict.fromkeys(BlockName, 0),
        Layer.BOTTOM: dict.fromkeys(BlockName, 0),
    }
    for ident, pts in points.items():
        if ident == berry.id or pts.size == 0:
            continue
        p = pts - np.array([base_x_mm, 0.0, 0.0])
        for (layer, name), box in boxes.items():
            counts[layer][name] += _count_inside(p, box)
        under += _count_inside(p, under_column)
    return ObstacleBlocks(
        top=BlockCounts(**{n.value: c for n, c in counts[Layer.TOP].items()}),
        bottom=BlockCounts(**{n.value: c for n, c in counts[Layer.BOTTOM].items()}),
        threshold=threshold,
        under=under,
    )


def _count_inside(p: F64, box: Box) -> int:
    """How many of the points ``p`` (N x 3) lie in the closed ``box``."""
    inside = (
        (p[:, 0] >= box.lo.x)
        & (p[:, 0] <= box.hi.x)
        & (p[:, 1] >= box.lo.y)
        & (p[:, 1] <= box.hi.y)
        & (p[:, 2] >= box.lo.z)
        & (p[:, 2] <= box.hi.z)
    )
    return int(inside.sum())


def truth_targets(
    scene: Scene,
    camera: CameraConfig,
    threshold: int,
    *,
    base_x_mm: float = 0.0,
    camera_distance_mm: float = 866.0,
    marked_only: bool = False,
) -> list[Target]:
    """Every ripe berry of the scene (or, with ``marked_only``, ``Scene.targets()``: the marked
    test targets) in the arm frame with ground-truth blocks."""
    points = scene_points(scene, camera, camera_distance_mm)
    out: list[Target] = []
    chosen = scene.targets() if marked_only else [b for b in scene.berries() if b.ripe]
    for b in chosen:
        pos = Vec3(b.center_mm[0] - base_x_mm, b.center_mm[1], b.center_mm[2])
        out.append(
            Target(b.id, pos, b.diameter_mm, truth_blocks(scene, b, points, threshold, base_x_mm))
        )
    return out
