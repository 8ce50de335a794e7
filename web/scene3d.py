"""The live 3D view: tunnel, plants, berries, point cloud, targets, arms, rail zone, map.

Drawn in the arm frame (docs/conventions.md) converted to metres for viser; the topological map
(world frame, m) is drawn as a scaled inset in front of the robot. All calls go to the
server-scoped scene, so every browser sees the same view. Called only from the console's render
thread; it remembers what it last sent and only sends changes.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
import viser

from harvestbot.state import FrameView, SceneView, Snapshot, TargetState, TargetView
from web.geometry import BLOCK_ORDER, STATE_RGB, block_bounds, ripeness_rgb

MM = 0.001  # viser units are metres
#: The rail and carriages sit below the arm frame's origin (arm frame z = 0 is the lowest tool z).
RAIL_Z_MM = -60.0
RAIL_Y_MM = -40.0
GRIPPER_MM = (60.0, 60.0, 90.0)
ARM_RGB = {1: (40, 90, 200), 2: (200, 120, 30)}
#: The rail's safety zone: a translucent slab between the carriages, red when violated.
ZONE_HEIGHT_MM = 150.0
ZONE_OK_RGB = (60, 200, 90)
ZONE_BAD_RGB = (230, 30, 30)
#: The map inset is a vertical "wall map" behind the table: world x along arm x, world y up.
#: Where world (0, 0) sits (arm frame, mm) and how many mm one world metre becomes.
MAP_ORIGIN_MM = (-150.0, 750.0, 640.0)
MAP_MM_PER_M = 120.0
#: Gripper colour while it cuts (the operator sees the cut happen).
CUT_RGB = (230, 40, 40)


def _m(p: tuple[float, float, float]) -> tuple[float, float, float]:
    return (p[0] * MM, p[1] * MM, p[2] * MM)


def _icosphere(subdivisions: int = 1) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint32]]:
    """A unit sphere mesh (for the batched berries)."""
    t = (1 + math.sqrt(5)) / 2
    verts = [
        (-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
        (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1),
    ]  # fmt: skip
    faces = [
        (0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
        (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
        (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1),
    ]  # fmt: skip
    v = [np.array(p, dtype=np.float64) / np.linalg.norm(p) for p in verts]
    for _ in range(subdivisions):
        cache: dict[tuple[int, int], int] = {}

        def mid(a: int, b: int, cache: dict[tuple[int, int], int] = cache) -> int:
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = (v[a] + v[b]) / 2
                v.append(m / np.linalg.norm(m))
                cache[key] = len(v) - 1
            return cache[key]

        new = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new
    return np.array(v, dtype=np.float32), np.array(faces, dtype=np.uint32)


_SPHERE_V, _SPHERE_F = _icosphere(2)


def yaw_wxyz(yaw_rad: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z: viser's order) of a world yaw drawn on the wall map: world +z
    (up out of the map) is arm -y there, so the rotation is about -y."""
    return (math.cos(yaw_rad / 2), 0.0, -math.sin(yaw_rad / 2), 0.0)


def map_point_mm(x_m: float, y_m: float) -> tuple[float, float, float]:
    """Where a world-frame map point is drawn (arm frame, mm) on the wall map."""
    ox, oy, oz = MAP_ORIGIN_MM
    return (ox + x_m * MAP_MM_PER_M, oy, oz + y_m * MAP_MM_PER_M)


class Scene3D:
    """Keeps the server's 3D scene in step with the newest SceneView, Snapshot and FrameView."""

    def __init__(self, server: viser.ViserServer) -> None:
        self._s = server.scene
        self._scene_version: int | None = None
        self._frame_id: int | None = None
        self._target_keys: dict[int, tuple[str, str, int] | None] = {}
        self._target_nodes: dict[int, list[Any]] = {}
        self._map: Any = None
        self._violation: bool | None = None
        self._tour: tuple[str | None, tuple[str, ...]] | None = None
        self._nodes: dict[str, tuple[float, float]] = {}
        self._arm_handles: dict[int, dict[str, Any]] = {}
        self._base: Any = None
        self._build_static()

    # ------------------------------------------------------------------ static parts
    def _build_static(self) -> None:
        s = self._s
        # Shadows and the HDRI environment map cost seconds in software WebGL (a tablet or laptop
        # without a GPU, headless CI): the page froze ~16 s after load with the default map.
        s.configure_default_lights(enabled=True, cast_shadow=False)
        s.configure_environment_map(hdri=None)
        # Without the map's light the default lights leave the sides black: fill in softly.
        s.add_light_hemisphere(
            "/lights/sky", sky_color=(255, 255, 255), ground_color=(120, 110, 100), intensity=1.6
        )
        s.add_light_ambient("/lights/ambient", intensity=0.6)
        s.add_grid(
            "/ground",
            width=4.0,
            height=4.0,
            cell_size=0.1,
            section_size=0.5,
            position=(0.6, -0.4, -0.32),
        )
        s.add_box(
            "/rail/beam",
            color=(110, 110, 120),
            dimensions=(1.25, 0.05, 0.04),
            position=_m((600.0, RAIL_Y_MM, RAIL_Z_MM - 30.0)),
        )
        self._zone = s.add_box(
            "/rail/zone",
            color=(60, 200, 90),
            dimensions=(0.3, 0.07, ZONE_HEIGHT_MM * MM),
            opacity=0.3,
            position=_m((600.0, RAIL_Y_MM, RAIL_Z_MM + ZONE_HEIGHT_MM / 2)),
        )
        s.add_label("/map/title", "topological map", position=_m(map_point_mm(1.0, 2.3)))

    def _arm(self, arm: int) -> dict[str, Any]:
        if arm not in self._arm_handles:
            s, rgb, base = self._s, ARM_RGB.get(arm, (120, 120, 120)), f"/arms/arm{arm}"
            self._arm_handles[arm] = {
                "carriage": s.add_box(f"{base}/carriage", color=rgb, dimensions=(0.12, 0.08, 0.05)),
                "mast": s.add_box(f"{base}/mast", color=rgb, dimensions=(0.03, 0.03, 0.1)),
                "boom": s.add_box(f"{base}/boom", color=rgb, dimensions=(0.03, 0.1, 0.03)),
                "gripper": s.add_box(
                    f"{base}/gripper", color=(230, 230, 230), dimensions=_m(GRIPPER_MM)
                ),
                "label": s.add_label(f"{base}/label", f"arm {arm}"),
                "state": None,
            }
        return self._arm_handles[arm]

    # ------------------------------------------------------------------ scene view
    def draw_scene(self, view: SceneView) -> bool:
        """Redraw the slow parts when ``view.version`` changed; returns whether it did."""
        if view.version == self._scene_version:
            return False
        self._scene_version = view.version
        s = self._s
        for box in view.boxes:
            colour = (150, 120, 90) if box.name == "table" else (170, 170, 190)
            s.add_box(
                f"/tunnel/{box.name}",
                color=colour,
                dimensions=_m(box.size_mm),
                position=_m(box.center_mm),
                opacity=0.9,
            )
        if view.plants:
            crowns = np.array([_m(p.crown_mm) for p in view.plants], dtype=np.float32)
            s.add_batched_meshes_simple(
                "/tunnel/crowns",
                _SPHERE_V,
                _SPHERE_F,
                lod="off",
                batched_wxyzs=np.tile([1.0, 0, 0, 0], (len(crowns), 1)),
                batched_positions=crowns,
                batched_scales=np.full(len(crowns), 0.03),
                batched_colors=(60, 120, 40),
            )
            leaves = [_m(c) for p in view.plants for c in p.leaves_mm]
            if leaves:
                s.add_batched_meshes_simple(
                    "/tunnel/leaves",
                    _SPHERE_V,
                    _SPHERE_F,
                    lod="off",
                    batched_wxyzs=np.tile([1.0, 0, 0, 0], (len(leaves), 1)),
                    batched_positions=np.array(leaves, dtype=np.float32),
                    batched_scales=np.tile([0.06, 0.045, 0.008], (len(leaves), 1)),
                    batched_colors=(70, 150, 60),
                    opacity=0.85,
                )
        if view.berries:
            pos = np.array([_m(b.position_mm) for b in view.berries], dtype=np.float32)
            radius = np.array([b.diameter_mm / 2 * MM for b in view.berries], dtype=np.float32)
            ripe = np.array([ripeness_rgb(b.ripeness) for b in view.berries], dtype=np.uint8)
            faded = np.array([0.35 if b.state == "picked" else 1.0 for b in view.berries])
            quat = np.tile([1.0, 0, 0, 0], (len(pos), 1))
            s.add_batched_meshes_simple(
                "/berries/body",
                _SPHERE_V,
                _SPHERE_F,
                lod="off",
                batched_wxyzs=quat,
                batched_positions=pos,
                batched_scales=radius,
                batched_colors=ripe,
                batched_opacities=faded.astype(np.float32),
                opacity=1.0,
            )
            marked = [i for i, b in enumerate(view.berries) if b.state != "hanging"]
            if marked:
                state_rgb = np.array(
                    [STATE_RGB.get(view.berries[i].state, (255, 255, 255)) for i in marked],
                    dtype=np.uint8,
                )
                s.add_batched_meshes_simple(
                    "/berries/state",
                    _SPHERE_V,
                    _SPHERE_F,
                    lod="off",
                    batched_wxyzs=quat[marked],
                    batched_positions=pos[marked],
                    batched_scales=radius[marked] * 1.45,
                    batched_colors=state_rgb,
                    wireframe=True,
                )
            else:
                s.add_frame("/berries/state", show_axes=False)  # nothing marked: clear the node
            anchored = [b for b in view.berries if b.anchor_mm is not None]
            if anchored:
                seg = np.array(
                    [[_m(b.anchor_mm), _m(b.position_mm)] for b in anchored if b.anchor_mm],
                    dtype=np.float32,
                )
                s.add_line_segments(
                    "/tunnel/peduncles",
                    seg,
                    colors=(80, 130, 50),
                    thickness=1.5,
                    thickness_units="screen",
                )
        self._draw_map(view)
        return True

    def _draw_map(self, view: SceneView) -> None:
        if view.map == self._map:
            return  # berries change with every pick; the map hardly ever
        self._map = view.map
        s = self._s
        self._nodes = {n: (x, y) for n, x, y, _ in view.map.nodes}
        if not self._nodes:
            return
        pts = np.array([_m(map_point_mm(x, y)) for x, y in self._nodes.values()], np.float32)
        s.add_batched_meshes_simple(
            "/map/nodes",
            _SPHERE_V,
            _SPHERE_F,
            lod="off",
            batched_wxyzs=np.tile([1.0, 0, 0, 0], (len(pts), 1)),
            batched_positions=pts,
            batched_scales=np.full(len(pts), 0.018),
            batched_colors=(90, 90, 110),
        )
        segs = [
            [_m(map_point_mm(*self._nodes[a])), _m(map_point_mm(*self._nodes[b]))]
            for a, b, _ in view.map.edges
            if a in self._nodes and b in self._nodes
        ]
        if segs:
            s.add_line_segments(
                "/map/edges",
                np.array(segs, np.float32),
                colors=(130, 130, 150),
                thickness=2.0,
                thickness_units="screen",
            )
        self._tour = None  # redraw the tour on the new map

    # ------------------------------------------------------------------ snapshot
    def draw_snapshot(self, snap: Snapshot) -> None:
        """Move the arms, the rail zone, the targets and the base to ``snap``."""
        for a in snap.arms:
            self._draw_arm(int(a.arm), a.position_mm, a.activity)
        self._draw_zone(snap)
        self._draw_targets(snap.targets, {int(a.arm): a.target_key for a in snap.arms})
        self._draw_base(snap)

    def _draw_arm(self, arm: int, p: tuple[float, float, float], activity: str) -> None:
        h = self._arm(arm)
        x, y, z = p
        height = max(z - RAIL_Z_MM, 1.0)
        h["carriage"].position = _m((x, RAIL_Y_MM, RAIL_Z_MM))
        h["mast"].position = _m((x, RAIL_Y_MM, RAIL_Z_MM + height / 2))
        h["mast"].dimensions = (0.03, 0.03, height * MM)
        reach = max(y - RAIL_Y_MM, 1.0)
        h["boom"].position = _m((x, RAIL_Y_MM + reach / 2, z - GRIPPER_MM[2] / 2))
        h["boom"].dimensions = (0.03, reach * MM, 0.03)
        h["gripper"].position = _m((x, y, z - GRIPPER_MM[2] / 2))
        h["label"].position = _m((x, RAIL_Y_MM, RAIL_Z_MM - 40.0))
        state = "cut" if activity == "cut" else "other"
        if state != h["state"]:
            h["gripper"].color = CUT_RGB if state == "cut" else (230, 230, 230)
            h["state"] = state

    def _draw_zone(self, snap: Snapshot) -> None:
        if len(snap.arms) < 2:
            self._zone.visible = False
            return
        x1, x2 = snap.arms[0].position_mm[0], snap.arms[1].position_mm[0]
        lo, hi = min(x1, x2), max(x1, x2)
        self._zone.visible = True
        self._zone.position = _m(((lo + hi) / 2, RAIL_Y_MM, RAIL_Z_MM + ZONE_HEIGHT_MM / 2))
        self._zone.dimensions = (max(hi - lo - 120.0, 1.0) * MM, 0.07, ZONE_HEIGHT_MM * MM)
        if snap.rail_violation != self._violation:
            self._zone.color = ZONE_BAD_RGB if snap.rail_violation else ZONE_OK_RGB
            self._zone.opacity = 0.6 if snap.rail_violation else 0.3
            self._violation = snap.rail_violation

    def _draw_targets(
        self, targets: tuple[TargetView, ...], current: dict[int, str | None]
    ) -> None:
        by_key = {t.key: t for t in targets}
        for arm, key in current.items():
            t = by_key.get(key) if key else None
            ident = (t.key, t.state.value, len(t.path_mm)) if t is not None else None
            if ident == self._target_keys.get(arm):
                continue
            self._target_keys[arm] = ident
            base = f"/targets/arm{arm}"
            # Replacing a parent node keeps its children: remove the previous target's nodes.
            for handle in self._target_nodes.pop(arm, []):
                handle.remove()
            if t is None or t.state is not TargetState.ACTIVE:
                continue
            nodes = self._target_nodes.setdefault(arm, [])
            bounds = block_bounds(t.position_mm, t.diameter_mm, t.diameter_mm)
            for layer, occ in (("top", t.blocks_top), ("bottom", t.blocks_bottom)):
                for name, busy in zip(BLOCK_ORDER, occ, strict=False):
                    (x0, x1), (y0, y1), (z0, z1) = bounds[(layer, name)]
                    box = self._s.add_box(
                        f"{base}/{layer}_{name.value}",
                        color=(230, 50, 50) if busy else (80, 200, 120),
                        dimensions=((x1 - x0) * MM, (y1 - y0) * MM, (z1 - z0) * MM),
                        position=_m(((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2)),
                        opacity=0.35 if busy else None,
                        wireframe=not busy,
                    )
                    nodes.append(box)
            if len(t.path_mm) >= 2:
                pts = np.array([_m(p) for p in t.path_mm], dtype=np.float32)
                path = self._s.add_spline_catmull_rom(
                    f"{base}/path",
                    pts,
                    color=ARM_RGB.get(arm, (255, 255, 0)),
                    thickness=3.0,
                    thickness_units="screen",
                )
                nodes.append(path)

    def _draw_base(self, snap: Snapshot) -> None:
        x, y, yaw = snap.base_pose
        tour = (snap.base_node, snap.tour_ahead)
        if tour != self._tour:
            self._tour = tour
            names = [n for n in (snap.base_node, *snap.tour_ahead) if n in self._nodes]
            if len(names) >= 2:
                pts = [_m(map_point_mm(*self._nodes[n])) for n in names]
                segs = np.array([[pts[i], pts[i + 1]] for i in range(len(pts) - 1)], np.float32)
                self._s.add_line_segments(
                    "/map/tour",
                    segs,
                    colors=(240, 140, 20),
                    thickness=4.0,
                    thickness_units="screen",
                )
            else:
                self._s.add_frame("/map/tour", show_axes=False)
        if self._base is None:
            self._base = self._s.add_box(
                "/map/base", color=(230, 180, 20), dimensions=(0.06, 0.02, 0.04)
            )
        self._base.position = _m(map_point_mm(x, y))
        self._base.wxyz = yaw_wxyz(yaw)

    # ------------------------------------------------------------------ frame
    def draw_frame(self, frame: FrameView | None) -> bool:
        """Show the frame's decimated point cloud (call at a few Hz); returns whether it did."""
        if frame is None or frame.frame_id == self._frame_id:
            return False
        self._frame_id = frame.frame_id
        pts = (np.asarray(frame.points_mm, dtype=np.float32) * MM).reshape(-1, 3)
        cols = np.asarray(frame.colors_rgb, dtype=np.uint8).reshape(-1, 3)
        if len(pts) == 0:
            return True
        self._s.add_point_cloud("/frame/cloud", pts, cols, point_size=0.004)
        return True
