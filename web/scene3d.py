"""The live 3D view: tunnel, plants, berries, point cloud, targets, arms, rail zone, map.

Drawn in the arm frame (docs/conventions.md) converted to metres for viser. The row (table,
plants, berries: row frame) hangs off one node the base offset moves, so the robot stays in the
middle of the view and the row goes by; the map of the farm is a panel (web.farm_map). All calls
go to the server-scoped scene, so every browser sees the same view. Called only from the
console's render thread; it remembers what it last sent and only sends changes: the plants once
per row, the berries' changed arrays, the arms at the status rate, the point cloud at a few Hz.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
import viser

from harvestbot.state import (
    ArmView,
    BerryView,
    BoxView,
    FrameView,
    PlantView,
    SceneView,
    Snapshot,
    TargetState,
    TargetView,
)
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
#: The mobile base under the rail (arm frame, mm): it stays put, the row moves past it.
BASE_SIZE_MM = (1300.0, 260.0, 40.0)
BASE_RGB = (150, 125, 40)
TABLE_RGB = (150, 120, 90)
#: The following camera (metres, arm frame): behind and above the robot, looking at the plants
#: in front of the arms. The row moves under the robot, so this view follows the base.
FOLLOW_CAMERA = ((0.6, -1.25, 0.62), (0.6, 0.3, 0.25))
CROWN_RGB = (60, 120, 40)
LEAF_RGB = (70, 150, 60)
STALK_RGB = (80, 130, 50)
STATION_RGB = (170, 170, 190)
#: Gripper colour while it cuts (the operator sees the cut happen).
CUT_RGB = (230, 40, 40)
GRIPPER_RGB = (230, 230, 230)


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
#: A unit cube centred on its origin (the arms' parts, scaled per instance).
_CUBE_V = np.array(
    [[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)], np.float32
)
_CUBE_F = np.array(
    [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
     [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]],
    np.uint32,
)  # fmt: skip


#: The parts of an arm, in the order of the batched arm mesh's instances.
ARM_PARTS = ("carriage", "mast", "boom", "gripper")
_Part = tuple[tuple[float, float, float], tuple[float, float, float], tuple[int, int, int]]


def _arm_parts(arm: int, p: tuple[float, float, float], cutting: bool) -> list[_Part]:
    """(centre m, size m, colour) of an arm's carriage on the rail, mast, boom and gripper."""
    rgb = ARM_RGB.get(arm, (120, 120, 120))
    x, y, z = p
    height = max(z - RAIL_Z_MM, 1.0)
    reach = max(y - RAIL_Y_MM, 1.0)
    gz = z - GRIPPER_MM[2] / 2
    return [
        (_m((x, RAIL_Y_MM, RAIL_Z_MM)), (0.12, 0.08, 0.05), rgb),
        (_m((x, RAIL_Y_MM, RAIL_Z_MM + height / 2)), (0.03, 0.03, height * MM), rgb),
        (_m((x, RAIL_Y_MM + reach / 2, gz)), (0.03, reach * MM, 0.03), rgb),
        (_m((x, y, gz)), _m(GRIPPER_MM), CUT_RGB if cutting else GRIPPER_RGB),
    ]


class Scene3D:
    """Keeps the server's 3D scene in step with the newest SceneView, Snapshot and FrameView."""

    def __init__(self, server: viser.ViserServer) -> None:
        self._s = server.scene
        self._scene_version: int | None = None
        self._frame_id: int | None = None
        self._target_keys: dict[int, tuple[str, str, int] | None] = {}
        self._target_nodes: dict[int, list[Any]] = {}
        self._violation: bool | None = None
        self._arm_ids: tuple[int, ...] = ()
        self._arm_mesh: Any = None
        self._arm_frames: dict[int, Any] = {}
        # What was last sent of the scene view (compared to send only changes).
        self._offset_mm: float | None = None
        self._boxes: tuple[BoxView, ...] = ()
        self._box_handles: list[Any] = []
        self._plants: tuple[PlantView, ...] | None = None
        self._berries: tuple[BerryView, ...] = ()
        self._berry_handles: tuple[Any, ...] = ()
        self._berry_pos: npt.NDArray[np.float32] = np.zeros((0, 3), np.float32)
        self._build_static()
        # The row (table, plants, berries) hangs off one frame that the base offset moves.
        self._row = self._s.add_frame("/row", show_axes=False)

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
        # One scaled cube instance: the zone's length changes with every arm move, and resizing
        # a box would make the browser rebuild its geometry each time.
        self._zone = s.add_batched_meshes_simple(
            "/rail/zone", _CUBE_V, _CUBE_F, lod="off",
            batched_wxyzs=np.float32([[1.0, 0, 0, 0]]),
            batched_positions=np.zeros((1, 3), np.float32),
            batched_scales=np.float32([[0.3, 0.07, ZONE_HEIGHT_MM * MM]]),
            batched_colors=np.uint8([ZONE_OK_RGB]), opacity=0.3,
            position=_m((600.0, RAIL_Y_MM, RAIL_Z_MM + ZONE_HEIGHT_MM / 2)),
        )  # fmt: skip
        self._zone_shown = True
        s.add_box(
            "/base/platform",
            color=BASE_RGB,
            dimensions=_m(BASE_SIZE_MM),
            position=_m((600.0, RAIL_Y_MM - 40.0, RAIL_Z_MM - 50.0 - BASE_SIZE_MM[2] / 2)),
        )

    # ------------------------------------------------------------------ scene view
    def draw_scene(self, view: SceneView) -> bool:
        """Send what changed since the last ``view``: the row's offset (one pose), the boxes and
        plants (only when the row itself changes), the berries (only the properties that changed:
        positions, colours, halos). Returns whether anything was sent."""
        if view.version == self._scene_version:
            return False
        self._scene_version = view.version
        sent = False
        if view.base_offset_mm != self._offset_mm:
            self._offset_mm = view.base_offset_mm
            self._row.position = (-view.base_offset_mm * MM, 0.0, 0.0)
            sent = True
        if view.boxes != self._boxes:
            self._draw_boxes(view.boxes)
            sent = True
        if view.plants != self._plants:
            self._draw_plants(view.plants)
            sent = True
        if view.berries != self._berries:
            self._draw_berries(view.berries)
            sent = True
        return sent

    def row_extent_mm(self) -> tuple[float, float] | None:
        """x range (arm frame, mm) of the row drawn now: what the whole-row view frames."""
        if not self._boxes:
            return None
        lo = min(b.center_mm[0] - b.size_mm[0] / 2 for b in self._boxes)
        hi = max(b.center_mm[0] + b.size_mm[0] / 2 for b in self._boxes)
        return (lo - self._offset_mm, hi - self._offset_mm)

    def whole_row_camera(
        self,
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]] | None:
        """(position, look_at) of a camera that sees the whole row (metres), None before the
        row is known."""
        extent = self.row_extent_mm()
        if extent is None:
            return None
        lo, hi = extent[0] * MM, extent[1] * MM
        centre, length = (lo + hi) / 2, max(hi - lo, 1.0)
        # Far enough back for a narrow canvas (between the side panels: ~35 degrees across).
        back = 1.5 * length + 0.5
        return ((centre, -back, 0.25 * back), (centre, 0.45, 0.3))

    def _draw_boxes(self, boxes: tuple[BoxView, ...]) -> None:
        for handle in self._box_handles:
            handle.remove()
        self._boxes = boxes
        self._box_handles = [
            self._s.add_box(
                f"/row/boxes/{box.name}",
                color=TABLE_RGB
                if box.name in ("table", "gutter") or "gutter" in box.name
                else (170, 170, 190),
                dimensions=_m(box.size_mm),
                position=_m(box.center_mm),
                opacity=0.9,
            )
            for box in boxes
        ]

    def _draw_plants(self, plants: tuple[PlantView, ...]) -> None:
        self._plants = plants
        s = self._s
        crowns = np.array([_m(p.crown_mm) for p in plants], dtype=np.float32).reshape(-1, 3)
        leaves = np.array([_m(c) for p in plants for c in p.leaves_mm], dtype=np.float32).reshape(
            -1, 3
        )
        for name, pts, scale, rgb in (
            ("crowns", crowns, np.full(len(crowns), 0.03, np.float32), CROWN_RGB),
            (
                "leaves",
                leaves,
                np.tile(np.float32([0.06, 0.045, 0.008]), (len(leaves), 1)),
                LEAF_RGB,
            ),
        ):
            if len(pts) == 0:
                s.add_frame(f"/row/{name}", show_axes=False)  # none: clear the node
                continue
            s.add_batched_meshes_simple(
                f"/row/{name}",
                _SPHERE_V,
                _SPHERE_F,
                lod="off",
                batched_wxyzs=np.tile(np.float32([1.0, 0, 0, 0]), (len(pts), 1)),
                batched_positions=pts,
                batched_scales=scale,
                batched_colors=rgb,
            )

    def _draw_berries(self, berries: tuple[BerryView, ...]) -> None:
        """The same berries as before: update the arrays that changed; others: send anew."""
        old = self._berries
        self._berries = berries
        pos = np.array([_m(b.position_mm) for b in berries], dtype=np.float32).reshape(-1, 3)
        ripe = np.array([ripeness_rgb(b.ripeness) for b in berries], dtype=np.uint8).reshape(-1, 3)
        faded = np.array([0.35 if b.state == "picked" else 1.0 for b in berries], np.float32)
        halo_rgb = np.array(
            [STATE_RGB.get(b.state, (255, 255, 255)) for b in berries], dtype=np.uint8
        ).reshape(-1, 3)
        # A hanging berry has no halo: a vanishing scale keeps one node with one row per berry.
        halo_scale = np.array(
            [b.diameter_mm / 2 * MM * 1.45 if b.state != "hanging" else 1e-6 for b in berries],
            dtype=np.float32,
        )
        seg = np.array(
            [[_m(b.anchor_mm or b.position_mm), _m(b.position_mm)] for b in berries], np.float32
        ).reshape(-1, 2, 3)
        same_set = [b.berry_id for b in old] == [b.berry_id for b in berries]
        if same_set and self._berry_handles:
            body, halo, stalks = self._berry_handles
            if not np.array_equal(pos, self._berry_pos):
                body.batched_positions = pos
                halo.batched_positions = pos
                stalks.points = seg
                self._berry_pos = pos
            if not np.array_equal(faded, body.batched_opacities):
                body.batched_opacities = faded
            if not np.array_equal(halo_rgb, halo.batched_colors):
                halo.batched_colors = halo_rgb
                halo.batched_scales = halo_scale
            return
        for handle in self._berry_handles:
            handle.remove()
        self._berry_handles = ()
        self._berry_pos = pos
        if not berries:
            return
        s = self._s
        quat = np.tile(np.float32([1.0, 0, 0, 0]), (len(pos), 1))
        radius = np.array([b.diameter_mm / 2 * MM for b in berries], dtype=np.float32)
        body = s.add_batched_meshes_simple(
            "/row/berries/body", _SPHERE_V, _SPHERE_F, lod="off", batched_wxyzs=quat,
            batched_positions=pos, batched_scales=radius, batched_colors=ripe,
            batched_opacities=faded, opacity=1.0,
        )  # fmt: skip
        halo = s.add_batched_meshes_simple(
            "/row/berries/state", _SPHERE_V, _SPHERE_F, lod="off", batched_wxyzs=quat,
            batched_positions=pos, batched_scales=halo_scale, batched_colors=halo_rgb,
            wireframe=True,
        )  # fmt: skip
        stalks = s.add_line_segments(
            "/row/berries/peduncles", seg, colors=STALK_RGB, thickness=1.5,
            thickness_units="screen",
        )  # fmt: skip
        self._berry_handles = (body, halo, stalks)

    # ------------------------------------------------------------------ snapshot
    def draw_snapshot(self, snap: Snapshot) -> None:
        """Move the arms, the rail zone and the targets to ``snap`` (the base is where the arm
        frame is: the row moves under it, ``draw_scene``)."""
        self._draw_arms(snap.arms)
        self._draw_zone(snap)
        self._draw_targets(snap.targets, {int(a.arm): a.target_key for a in snap.arms})

    def _draw_arms(self, arms: tuple[ArmView, ...]) -> None:
        """Every arm's carriage, mast, boom and gripper as instances of one batched cube: a move
        updates two small arrays (resizing a box would make the browser rebuild its geometry),
        and each arm's label rides on a frame at its carriage."""
        parts = [_arm_parts(int(a.arm), a.position_mm, a.activity == "cut") for a in arms]
        ids = tuple(int(a.arm) for a in arms)
        pos = np.array([p for arm in parts for p, _, _ in arm], np.float32).reshape(-1, 3)
        size = np.array([d for arm in parts for _, d, _ in arm], np.float32).reshape(-1, 3)
        rgb = np.array([c for arm in parts for _, _, c in arm], np.uint8).reshape(-1, 3)
        if ids != self._arm_ids:
            if self._arm_mesh is not None:
                self._arm_mesh.remove()
            for frame in self._arm_frames.values():
                frame.remove()
            self._arm_ids = ids
            self._arm_mesh = self._s.add_batched_meshes_simple(
                "/arms/links", _CUBE_V, _CUBE_F, lod="off",
                batched_wxyzs=np.tile(np.float32([1.0, 0, 0, 0]), (len(pos), 1)),
                batched_positions=pos, batched_scales=size, batched_colors=rgb,
            )  # fmt: skip
            self._arm_frames = {}
            for arm in ids:
                self._arm_frames[arm] = self._s.add_frame(f"/arms/arm{arm}", show_axes=False)
                self._s.add_label(f"/arms/arm{arm}/label", f"arm {arm}", position=(0, 0, -0.04))
        else:
            mesh = self._arm_mesh
            if not np.array_equal(pos, mesh.batched_positions):
                mesh.batched_positions = pos
            if not np.array_equal(size, mesh.batched_scales):
                mesh.batched_scales = size
            if not np.array_equal(rgb, mesh.batched_colors):
                mesh.batched_colors = rgb
        for arm, a in zip(ids, arms, strict=True):
            self._arm_frames[arm].position = _m((a.position_mm[0], RAIL_Y_MM, RAIL_Z_MM))

    def arm_part_m(self, arm: int, part: str) -> tuple[float, ...]:
        """Where one part of an arm is drawn (metres): for tests."""
        i = self._arm_ids.index(arm) * len(ARM_PARTS) + ARM_PARTS.index(part)
        assert self._arm_mesh is not None
        return tuple(float(v) for v in self._arm_mesh.batched_positions[i])

    def _draw_zone(self, snap: Snapshot) -> None:
        shown = len(snap.arms) >= 2
        if shown != self._zone_shown:
            self._zone.visible = self._zone_shown = shown
        if not shown:
            return
        x1, x2 = snap.arms[0].position_mm[0], snap.arms[1].position_mm[0]
        lo, hi = min(x1, x2), max(x1, x2)
        self._zone.position = _m(((lo + hi) / 2, RAIL_Y_MM, RAIL_Z_MM + ZONE_HEIGHT_MM / 2))
        size = np.float32([[max(hi - lo - 120.0, 1.0) * MM, 0.07, ZONE_HEIGHT_MM * MM]])
        if not np.array_equal(size, self._zone.batched_scales):
            self._zone.batched_scales = size
        if snap.rail_violation != self._violation:
            rgb = ZONE_BAD_RGB if snap.rail_violation else ZONE_OK_RGB
            self._zone.batched_colors = np.uint8([rgb])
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
