"""A small synthetic tunnel for the fake link: one table segment, plants, berries and a map.

Only for developing and testing the console before (and beside) the real controller: the real
simulator lives in ``harvestbot.sim``, which ``web`` may not import. Positions are in the arm frame
(mm, docs/conventions.md); the map is in the world frame (m).
"""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.state import BerryView, BoxView, FrameView, MapView, PlantView, SceneView
from web.geometry import ripeness_rgb

#: The table of the default segment (arm frame, mm): front edge, depth, top and thickness.
TABLE_FRONT_Y_MM = 380.0
TABLE_DEPTH_MM = 220.0
TABLE_TOP_Z_MM = 480.0
TABLE_THICKNESS_MM = 80.0
RAIL_LENGTH_MM = 1200.0
#: Berries at least this ripe are harvest targets (the fake has no vision; it reads the truth).
RIPE_THRESHOLD = 0.8
#: Pinhole camera of the fake frames: stands in front of the berry plane looking along +y.
IMAGE_W_PX, IMAGE_H_PX = 320, 240
CAMERA_Y_MM = -566.0
CAMERA_Z_MM = 300.0
FOCAL_PX = 230.0


def default_scene(seed: int = 1, berries_per_plant: int = 4) -> SceneView:
    """A 1.2 m table segment with six plants and their berries, plus a two-row map."""
    rng = np.random.default_rng(seed)
    plants: list[PlantView] = []
    berries: list[BerryView] = []
    for p in range(6):
        crown_x = 100.0 + p * 200.0 + float(rng.uniform(-20, 20))
        crown = (crown_x, TABLE_FRONT_Y_MM + 60.0, TABLE_TOP_Z_MM)
        leaves = tuple(
            (
                crown_x + float(rng.uniform(-90, 90)),
                TABLE_FRONT_Y_MM + float(rng.uniform(40, 160)),
                TABLE_TOP_Z_MM + float(rng.uniform(30, 120)),
            )
            for _ in range(5)
        )
        plants.append(PlantView(plant_id=f"p{p}", crown_mm=crown, leaves_mm=leaves))
        for b in range(berries_per_plant):
            x = crown_x + float(rng.uniform(-80, 80))
            y = TABLE_FRONT_Y_MM - float(rng.uniform(10, 70))
            z = TABLE_TOP_Z_MM - float(rng.uniform(90, 230))
            ripeness = float(rng.uniform(0.2, 1.0))
            diameter = float(rng.uniform(24, 44)) if b != 3 else float(rng.uniform(40, 52))
            berries.append(
                BerryView(
                    berry_id=f"p{p}b{b}",
                    position_mm=(x, y, z),
                    diameter_mm=diameter,
                    ripeness=ripeness,
                    state="target" if ripeness >= RIPE_THRESHOLD else "hanging",
                    anchor_mm=(crown_x, TABLE_FRONT_Y_MM - 5.0, TABLE_TOP_Z_MM - 10.0),
                )
            )
    boxes = (
        BoxView(
            name="table",
            center_mm=(
                RAIL_LENGTH_MM / 2,
                TABLE_FRONT_Y_MM + TABLE_DEPTH_MM / 2,
                TABLE_TOP_Z_MM - TABLE_THICKNESS_MM / 2,
            ),
            size_mm=(RAIL_LENGTH_MM, TABLE_DEPTH_MM, TABLE_THICKNESS_MM),
        ),
        BoxView(name="punnet_station", center_mm=(600.0, -60.0, -170.0), size_mm=(260, 160, 80)),
    )
    return SceneView(
        version=1, boxes=boxes, berries=tuple(berries), map=default_map(), plants=tuple(plants)
    )


def default_map() -> MapView:
    """Two parallel rows joined at both headlands (world frame, m)."""
    nodes: list[tuple[str, float, float, str]] = []
    edges: list[tuple[str, str, str]] = []
    for row, y in (("r1", 0.0), ("r2", 1.6)):
        names = [f"{row}_{i}" for i in range(6)]
        for i, name in enumerate(names):
            kind = "headland" if i in (0, 5) else "image_area"
            nodes.append((name, 2.0 + i * 1.2, y, kind))
        for a, b in itertools.pairwise(names):
            edges.append((a, b, "row_move"))
            edges.append((b, a, "row_move"))
    for i in (0, 5):
        edges.append((f"r1_{i}", f"r2_{i}", "headland_turn"))
        edges.append((f"r2_{i}", f"r1_{i}", "headland_turn"))
    return MapView(nodes=tuple(nodes), edges=tuple(edges))


def ripeness_bgr(ripeness: float) -> tuple[int, int, int]:
    """Berry colour in the fake image (BGR), the console's ripeness colour."""
    r, g, b = ripeness_rgb(ripeness)
    return (b, g, r)


def project(point_mm: tuple[float, float, float]) -> tuple[float, float, float]:
    """Image coordinates (px) and depth (mm) of an arm-frame point in the fake camera."""
    depth = point_mm[1] - CAMERA_Y_MM
    u = IMAGE_W_PX / 2 + FOCAL_PX * (point_mm[0] - 600.0) / depth
    v = IMAGE_H_PX / 2 - FOCAL_PX * (point_mm[2] - CAMERA_Z_MM) / depth
    return u, v, depth


def render_frame(scene: SceneView, frame_id: int, time_s: float) -> FrameView:
    """The fake camera's view of ``scene``: berries still hanging drawn as discs, detections of
    the ripe ones (not drawn: the console draws them) and a decimated cloud sampled on the berry
    surfaces and the table front."""
    image = np.full((IMAGE_H_PX, IMAGE_W_PX, 3), (70, 95, 60), dtype=np.uint8)
    top_v = int(project((0.0, TABLE_FRONT_Y_MM, TABLE_TOP_Z_MM))[1])
    cv2.rectangle(image, (0, 0), (IMAGE_W_PX, max(top_v, 0)), (120, 130, 120), thickness=-1)
    detections: list[tuple[tuple[int, int, int, int], float]] = []
    pts: list[npt.NDArray[np.float32]] = []
    cols: list[npt.NDArray[np.uint8]] = []
    rng = np.random.default_rng(frame_id)
    hanging = [b for b in scene.berries if b.state not in ("picked",)]
    for berry in sorted(hanging, key=lambda b: -b.position_mm[1]):
        u, v, depth = project(berry.position_mm)
        radius_px = max(2, int(FOCAL_PX * berry.diameter_mm / 2 / depth))
        bgr = ripeness_bgr(berry.ripeness)
        cv2.circle(image, (int(u), int(v)), radius_px, bgr, thickness=-1, lineType=cv2.LINE_AA)
        if berry.ripeness >= RIPE_THRESHOLD:
            bbox = (int(u) - radius_px, int(v) - radius_px, int(u) + radius_px, int(v) + radius_px)
            detections.append((bbox, round(0.7 + 0.3 * berry.ripeness, 2)))
        n = 60
        theta = rng.uniform(0, 2 * math.pi, n)
        phi = rng.uniform(0, math.pi / 2, n)  # the half facing the camera
        r = berry.diameter_mm / 2
        c = np.asarray(berry.position_mm, dtype=np.float32)
        offsets = np.stack(
            [r * np.cos(theta) * np.sin(phi), -r * np.cos(phi), r * np.sin(theta) * np.sin(phi)],
            axis=1,
        ).astype(np.float32)
        pts.append(c + offsets)
        cols.append(np.tile(np.asarray(bgr[::-1], dtype=np.uint8), (n, 1)))
    xs = rng.uniform(0, RAIL_LENGTH_MM, 400)
    zs = rng.uniform(TABLE_TOP_Z_MM - TABLE_THICKNESS_MM, TABLE_TOP_Z_MM, 400)
    pts.append(np.stack([xs, np.full(400, TABLE_FRONT_Y_MM), zs], axis=1).astype(np.float32))
    cols.append(np.tile(np.asarray((170, 170, 160), dtype=np.uint8), (400, 1)))
    return FrameView(
        frame_id=frame_id,
        time_s=time_s,
        image_bgr=image,
        scale=1.0,
        detections=tuple(detections),
        points_mm=np.concatenate(pts).astype(np.float32),
        colors_rgb=np.concatenate(cols).astype(np.uint8),
    )
