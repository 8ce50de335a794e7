"""The simulated RGB-D camera's renderer: a scene -> a 640x480 colour image, an aligned depth image
and the ground truth (per-pixel berry ids, visible fraction of each berry).

Everything is drawn in the camera frame with a z-buffer, nearest surface wins:
- the background (render_background: tunnel, next row, ground, legs, clutter incl. red signs);
- the gutter's front and underside faces;
- leaves as three ovate leaflets on the leaf's plane (ray-plane intersection), veined and shaded;
- peduncles and petioles as sampled curves a few millimetres thick;
- berries as tilted bodies of revolution with the profile of ``scene.berry_radius_at`` (a locally
  orthographic silhouette with perspective depth), Lambert shading, a specular highlight, achene
  texture, the green calyx, and colour by ripeness (turning berries red from the tip up);
- red plant labels stuck in the gutter (red things that are not berries, at berry distance);
- occluders (arm and gripper boxes in the arm frame) so the world can draw the robot.

Colours follow render_materials (the inverse of equations 1-2 plus residuals). The colour image gets
optics blur, vignetting and sensor noise that grows in dim light; the depth image gets noise that
grows with the square of distance, holes at depth edges (stereo shadows), on black low-texture
surfaces and at random with a rate that grows with distance, and the camera's range limits.

What it does not model: shadows cast between objects, interreflection, motion blur, lens
distortion, rolling shutter, and the exact perspective silhouette of a berry seen from the side.
"""

from __future__ import annotations

import math
import threading
import zlib
from collections import OrderedDict
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.config.models import CameraConfig, LightModelConfig
from harvestbot.core.geometry import RigidTransform, Vec3, rotation_from_rpy
from harvestbot.core.types import CameraIntrinsics, RgbdFrame
from harvestbot.sim.render_background import background
from harvestbot.sim.render_materials import (
    BOX_MATERIALS,
    GUTTER_COLOURS,
    RED_FROM,
    RED_SPAN,
    Hsv,
    Illumination,
    object_rng,
)
from harvestbot.sim.scene import BerrySpec, LeafSpec, Scene

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]

#: Direction towards the sun in the row frame (up, from behind the camera, a little from the left).
SUN_DIRECTION_ROW = np.array([0.3, -0.45, 0.84]) / np.linalg.norm([0.3, -0.45, 0.84])
#: Peduncle and petiole diameters (mm).
PEDUNCLE_DIAMETER_MM = 2.5
PETIOLE_DIAMETER_MM = 3.5
#: Samples along each stem curve (enough for a 250 mm peduncle at 1 px spacing at 0.9 m).
STEM_SAMPLES = 160
#: Expected number of red plant labels per metre of gutter.
LABELS_PER_M = 0.6
#: Depth noise: standard deviation at 1 m of the per-pixel and the spatially correlated parts
#: (both grow with distance squared, like any stereo camera; the R200 is worse than a D435).
DEPTH_SIGMA_1M_MM = 1.5
DEPTH_CORRELATED_SIGMA_1M_MM = 1.5
#: A jump in depth larger than this between neighbours is an edge, where stereo leaves holes.
DEPTH_EDGE_MM = 30.0
#: Colour noise standard deviation (8-bit levels) in full sun and in the dark.
NOISE_SD_SUN = 2.0
NOISE_SD_DARK = 5.0
#: Share of frames with motion blur, and its longest extent (horizontal, pixels at 640 px).
MOTION_BLUR_PROBABILITY = 0.35
MOTION_BLUR_MAX_PX = 4.0
#: Leaves drawn round each plant's crown above the gutter (fewest, most).
CROWN_LEAVES = (5, 9)
CROWN_SALT = 0xC20
#: Share of berries that are wet (droplet glints on the lit side).
WET_PROBABILITY = 0.4
#: Salts of the random streams of motion blur and wetness (apart from the noise and colours).
MOTION_SALT = 0x3B1
WET_SALT = 0x3E7


@dataclass(frozen=True, slots=True)
class Box:
    """An axis-aligned box in the arm frame (an arm carriage, a gripper) drawn as an occluder."""

    lo_mm: Vec3
    hi_mm: Vec3
    material: str = "aluminium"


@dataclass(frozen=True, slots=True, eq=False)
class RenderTruth:
    """Ground truth of one rendered frame.

    ``id_image`` holds, per pixel, the index into ``berry_ids`` of the berry flesh seen there
    (-1: none). ``full_pixels`` counts each berry's flesh pixels as if nothing were in front of
    it, ``visible_fraction`` is visible / full. Centres are in the arm frame (mm).
    """

    berry_ids: tuple[str, ...]
    id_image: npt.NDArray[np.int16]
    full_pixels: dict[str, int]
    visible_pixels: dict[str, int]
    visible_fraction: dict[str, float]
    centers_arm_mm: dict[str, Vec3]
    diameters_mm: dict[str, float]
    ripeness: dict[str, float]
    sunlight: float

    def ripe_visible(self, min_fraction: float = 0.5, ripe_threshold: float = 0.8) -> list[str]:
        """Ids of ripe berries with at least ``min_fraction`` of their flesh visible."""
        return [
            b
            for b in self.berry_ids
            if self.ripeness[b] >= ripe_threshold and self.visible_fraction[b] >= min_fraction
        ]


@dataclass(frozen=True, slots=True, eq=False)
class RenderedFrame:
    """A rendered RGB-D frame and its ground truth."""

    frame: RgbdFrame
    truth: RenderTruth


class _Canvas:
    """Z-buffered HSV + depth + berry-id buffers, starting from copies of ``planes`` (hue,
    saturation, value, depth) and no berry anywhere."""

    def __init__(self, intr: CameraIntrinsics, planes: tuple[F32, F32, F32, F32]) -> None:
        self.hue, self.sat, self.val, self.depth = (a.copy() for a in planes)
        self.w, self.h = intr.width, intr.height
        self.intr = intr
        self.rx = ((np.arange(self.w, dtype=np.float32) - intr.cx) / intr.fx).astype(np.float32)
        self.ry = ((np.arange(self.h, dtype=np.float32) - intr.cy) / intr.fy).astype(np.float32)
        self.ids = np.full((self.h, self.w), -1, np.int16)

    def roi(self, u: float, v: float, ru: float, rv: float) -> tuple[int, int, int, int] | None:
        x0, x1 = max(0, int(u - ru) - 1), min(self.w, int(u + ru) + 2)
        y0, y1 = max(0, int(v - rv) - 1), min(self.h, int(v + rv) + 2)
        if x0 >= x1 or y0 >= y1:
            return None
        return x0, y0, x1, y1

    def write(
        self,
        box: tuple[int, int, int, int],
        mask: npt.NDArray[np.bool_],
        z: F32,
        hue: F32 | float,
        sat: F32 | float,
        val: F32 | float,
        berry_index: int | None = None,
    ) -> None:
        """Write where ``mask`` holds and ``z`` is nearer than what is there."""
        x0, y0, x1, y1 = box
        zb = self.depth[y0:y1, x0:x1]
        sel = mask & (z < zb) & (z > 1.0)
        if not sel.any():
            return
        zb[sel] = z[sel]
        for plane, value in ((self.hue, hue), (self.sat, sat), (self.val, val)):
            target = plane[y0:y1, x0:x1]
            target[sel] = value[sel] if isinstance(value, np.ndarray) else value
        ids = self.ids[y0:y1, x0:x1]
        ids[sel] = -1 if berry_index is None else berry_index


def _scene_key(scene: Scene) -> int:
    return zlib.crc32(f"{scene.name}|{scene.seed}".encode())


def render_frame(
    scene: Scene,
    camera: CameraConfig,
    *,
    base_x_mm: float = 0.0,
    seed: int = 0,
    frame_id: int = 0,
    timestamp_s: float = 0.0,
    berry_positions: Mapping[str, Vec3] | None = None,
    hidden: Collection[str] = (),
    occluders: Sequence[Box] = (),
    light: LightModelConfig | None = None,
) -> RenderedFrame:
    """Render one RGB-D frame of ``scene`` seen by ``camera`` with the base at ``base_x_mm``.

    ``berry_positions`` overrides berry centres (row frame, mm) for berries the physics moved;
    ``hidden`` removes berries (picked ones); ``occluders`` are boxes in the arm frame. The image
    content depends only on the scene, the base offset and these overrides; ``seed`` and
    ``frame_id`` draw the sensor noise, so the same arguments always give the same frame.
    ``light`` is the light model the colours follow (default: the paper's equations).
    """
    intr = camera.intrinsics()
    light = light or LightModelConfig()
    illum = Illumination(light, scene.sunlight)
    arm_from_row = RigidTransform(np.eye(3), np.array([-base_x_mm, 0.0, 0.0]))
    camera_from_arm = camera.extrinsic.arm_from_camera().inverse()
    camera_from_row = camera_from_arm @ arm_from_row
    key = _scene_key(scene)
    sun_cam = (camera_from_row.rotation @ SUN_DIRECTION_ROW).astype(np.float32)
    positions = dict(berry_positions or {})
    hidden_set = set(hidden)
    # Row-frame x range that can appear in the image (up to 1.6 m away, with a margin).
    cam_x = float(camera_from_row.inverse().translation[0])
    half_view = camera.view_width_mm(1600.0) / 2 + 150.0
    view_x = (cam_x - half_view, cam_x + half_view)

    layer = _static_layer(scene, camera, light, base_x_mm, intr, key, camera_from_row, illum,
                          sun_cam, view_x)  # fmt: skip
    canvas = _Canvas(intr, layer)
    berries = [b for b in scene.berries() if b.id not in hidden_set]
    centres = {b.id: positions.get(b.id, b.center) for b in berries}
    in_view = [b for b in berries if view_x[0] - 100 <= centres[b.id].x <= view_x[1] + 100]
    _draw_stems(canvas, scene, in_view, centres, key, camera_from_row, illum, view_x)
    full: dict[str, int] = {}
    for index, berry in enumerate(in_view):
        full[berry.id] = _draw_berry(
            canvas, berry, index, centres[berry.id], key, camera_from_row, illum, sun_cam
        )
    for box in occluders:
        _draw_box(canvas, box, camera_from_arm, illum, sun_cam)

    rng = np.random.default_rng([seed, frame_id, key])
    # Motion blur from its own stream, so the sensor noise drawn after it is unchanged.
    blur_px = _motion_blur_px(np.random.default_rng([seed, frame_id, key, MOTION_SALT]))
    color = _finish_colour(canvas, illum, rng, blur_px)
    depth = _finish_depth(canvas, camera, rng)
    ids = tuple(b.id for b in in_view)
    counts = np.bincount(canvas.ids[canvas.ids >= 0].ravel(), minlength=len(ids))
    visible = {b: int(counts[i]) for i, b in enumerate(ids)}
    truth = RenderTruth(
        berry_ids=ids,
        id_image=canvas.ids,
        full_pixels=full,
        visible_pixels=visible,
        visible_fraction={b: (visible[b] / full[b] if full[b] else 0.0) for b in ids},
        centers_arm_mm={b.id: arm_from_row.apply_vec(centres[b.id]) for b in in_view},
        diameters_mm={b.id: b.diameter_mm for b in in_view},
        ripeness={b.id: b.ripeness for b in in_view},
        sunlight=scene.sunlight,
    )
    frame = RgbdFrame(
        color_bgr=color, depth_mm=depth, intrinsics=intr, timestamp_s=timestamp_s, frame_id=frame_id
    )
    return RenderedFrame(frame=frame, truth=truth)


#: Static layers kept (the frames of one image area share one; two cover a change of area).
_LAYER_CACHE_SIZE = 2
_layer_lock = threading.Lock()
_layers: OrderedDict[tuple[object, ...], tuple[Scene, tuple[F32, F32, F32, F32]]] = OrderedDict()


def _static_layer(
    scene: Scene,
    camera: CameraConfig,
    light: LightModelConfig,
    base_x_mm: float,
    intr: CameraIntrinsics,
    key: int,
    camera_from_row: RigidTransform,
    illum: Illumination,
    sun_cam: F32,
    view_x: tuple[float, float],
) -> tuple[F32, F32, F32, F32]:
    """HSV planes and depth of what does not move while the base stands still: the background,
    the gutter, the labels and the leaves (scene leaves are drawn where the scene puts them).

    Drawn into a fresh canvas exactly as ``render_frame`` would draw them first, so a frame drawn
    on a copy of it is the frame drawn from scratch; cached per scene object, base offset, camera
    and light (the arrays are read-only: copy them before drawing).
    """
    cache_key = (id(scene), key, scene.name, base_x_mm, camera, light, scene.sunlight)
    with _layer_lock:
        hit = _layers.get(cache_key)
        if hit is not None:
            _layers.move_to_end(cache_key)
            return hit[1]
    bg = background(scene, key, base_x_mm, intr, camera_from_row, illum)
    layer = _Canvas(intr, (bg.hue, bg.sat, bg.val, bg.depth))
    _draw_gutter(layer, scene, key, camera_from_row, illum)
    _draw_labels(layer, scene, key, camera_from_row, illum, view_x)
    for leaf in [*scene.leaves(), *crown_leaves(scene, key)]:
        if view_x[0] - 200 <= leaf.center_mm[0] <= view_x[1] + 200:
            _draw_leaf(layer, leaf, key, camera_from_row, illum, sun_cam)
    planes = (layer.hue, layer.sat, layer.val, layer.depth)
    for a in planes:
        a.setflags(write=False)
    with _layer_lock:
        # The scene is kept with its layer so that its id cannot be reused while cached.
        _layers[cache_key] = (scene, planes)
        while len(_layers) > _LAYER_CACHE_SIZE:
            _layers.popitem(last=False)
    return planes


def crown_leaves(scene: Scene, key: int) -> list[LeafSpec]:
    """The dense canopy of each plant's crown on the gutter: ``CROWN_LEAVES`` overlapping leaves
    above the gutter top (the scene's own leaves are the few that hang in front). Drawn only:
    they stay above the gutter, out of the berries' way and out of the physics, and follow
    from the scene alone (the same leaves in every frame)."""
    table = scene.table
    out: list[LeafSpec] = []
    for plant in scene.plants:
        rng = object_rng(key, plant.id, CROWN_SALT)
        cx, _, _ = plant.crown_mm
        for k in range(rng.randint(*CROWN_LEAVES)):
            length = rng.uniform(60.0, 110.0)
            pitch = rng.uniform(10.0, 45.0)
            # Lowest edge at least 5 mm above the gutter top.
            lift = 0.5 * length * math.sin(math.radians(pitch)) + rng.uniform(5.0, 60.0)
            out.append(
                LeafSpec(
                    id=f"{plant.id}-crown{k}",
                    center_mm=(
                        cx + rng.uniform(-70.0, 70.0),
                        table.front_y_mm + rng.uniform(0.1, 0.8) * table.depth_mm,
                        table.top_z_mm + lift,
                    ),
                    size_mm=(rng.uniform(45.0, 85.0), length),
                    yaw_deg=rng.uniform(-180.0, 180.0),
                    pitch_deg=pitch,
                )
            )
    return out


def _project(cam: F64, intr: CameraIntrinsics) -> tuple[float, float]:
    z = max(float(cam[2]), 1e-3)
    return intr.fx * float(cam[0]) / z + intr.cx, intr.fy * float(cam[1]) / z + intr.cy


def _draw_quad(
    canvas: _Canvas,
    center: F64,
    e1: F64,
    e2: F64,
    half: tuple[float, float],
    colour: Hsv,
    sun_cam: F32 | None = None,
    texture: float = 0.0,
    rng: np.random.Generator | None = None,
) -> None:
    """A flat rectangle (camera frame): centre, unit axes e1/e2 and half extents in mm."""
    corners = [center + a * half[0] * e1 + b * half[1] * e2 for a in (-1, 1) for b in (-1, 1)]
    if any(c[2] <= 10.0 for c in corners):
        return
    uv = np.array([_project(c, canvas.intr) for c in corners])
    box = canvas.roi(
        (uv[:, 0].min() + uv[:, 0].max()) / 2,
        (uv[:, 1].min() + uv[:, 1].max()) / 2,
        (uv[:, 0].max() - uv[:, 0].min()) / 2,
        (uv[:, 1].max() - uv[:, 1].min()) / 2,
    )
    if box is None:
        return
    x0, y0, x1, y1 = box
    n = np.cross(e1, e2)
    rx = canvas.rx[None, x0:x1]
    ry = canvas.ry[y0:y1, None]
    denom = n[0] * rx + n[1] * ry + n[2]
    ok = np.abs(denom) > 1e-4
    t = np.where(ok, float(n @ center) / np.where(ok, denom, 1.0), -1.0).astype(np.float32)
    px, py, pz = rx * t - center[0], ry * t - center[1], t - center[2]
    a = px * e1[0] + py * e1[1] + pz * e1[2]
    b = px * e2[0] + py * e2[1] + pz * e2[2]
    mask = ok & (t > 0) & (np.abs(a) <= half[0]) & (np.abs(b) <= half[1])
    shade = 1.0
    if sun_cam is not None:
        facing = n if n[2] < 0 else -n
        shade = 0.75 + 0.35 * max(0.0, float(facing @ sun_cam))
    val = np.full(t.shape, colour.v * shade, np.float32)
    if texture > 0 and rng is not None:
        val *= (1.0 + texture * rng.standard_normal(t.shape)).astype(np.float32)
    canvas.write(box, mask, t, colour.h, colour.s, val)


def _draw_gutter(
    canvas: _Canvas, scene: Scene, key: int, camera_from_row: RigidTransform, illum: Illumination
) -> None:
    t = scene.table
    rng = np.random.default_rng([key, 0x6A7])
    ref = GUTTER_COLOURS[int(rng.integers(len(GUTTER_COLOURS)))]
    colour = illum.material(*ref)
    rot = camera_from_row.rotation
    half_len = (t.x_end_mm - t.x_start_mm) / 2
    mid_x = (t.x_start_mm + t.x_end_mm) / 2
    ex, ey, ez = rot[:, 0], rot[:, 1], rot[:, 2]
    faces = [
        # front face (y = front), spanning z
        (np.array([mid_x, t.front_y_mm, t.top_z_mm - t.thickness_mm / 2]), ex, ez,
         (half_len, t.thickness_mm / 2)),
        # underside (z = top - thickness), spanning y
        (np.array([mid_x, t.front_y_mm + t.depth_mm / 2, t.top_z_mm - t.thickness_mm]), ex, ey,
         (half_len, t.depth_mm / 2)),
        # top (z = top), seen when the camera is above it
        (np.array([mid_x, t.front_y_mm + t.depth_mm / 2, t.top_z_mm]), ex, ey,
         (half_len, t.depth_mm / 2)),
    ]  # fmt: skip
    for center_row, e1, e2, half in faces:
        center = camera_from_row.apply(center_row)
        # Long faces: clip to what can be in view to keep the ROI small.
        _draw_quad(canvas, center, e1, e2, half, colour, texture=0.04, rng=rng)


def _draw_labels(
    canvas: _Canvas,
    scene: Scene,
    key: int,
    camera_from_row: RigidTransform,
    illum: Illumination,
    view_x: tuple[float, float],
) -> None:
    """Red plant labels stuck in the gutter's front edge (seeded per metre of row)."""
    t = scene.table
    rot = camera_from_row.rotation
    start_m = max(int(t.x_start_mm // 1000), int(view_x[0] // 1000) - 1)
    end_m = min(int(t.x_end_mm // 1000) + 1, int(view_x[1] // 1000) + 1)
    for metre in range(start_m, end_m):
        rng = np.random.default_rng([key, 0x1AB, metre])
        for _ in range(int(rng.poisson(LABELS_PER_M))):
            x = metre * 1000.0 + rng.uniform(0, 1000)
            if not t.x_start_mm <= x <= t.x_end_mm:
                continue
            w, h = rng.uniform(18, 35), rng.uniform(50, 110)
            z = t.top_z_mm - t.thickness_mm + rng.uniform(-10, 40) + h / 2 - 30
            c = camera_from_row.apply(np.array([x, t.front_y_mm - 4.0, z]))
            _draw_quad(canvas, c, rot[:, 0], rot[:, 2], (w / 2, h / 2), illum.red_prop(rng))


def _leaf_rotation(leaf: LeafSpec) -> F64:
    """Rotation of a leaf's local frame (x across, y along, z normal) in the row frame."""
    return rotation_from_rpy(0.0, 0.0, math.radians(leaf.yaw_deg)) @ rotation_from_rpy(
        math.radians(leaf.pitch_deg), 0.0, 0.0
    )


def _draw_leaf(
    canvas: _Canvas,
    leaf: LeafSpec,
    key: int,
    camera_from_row: RigidTransform,
    illum: Illumination,
    sun_cam: F32,
) -> None:
    """A trifoliate strawberry leaf: three ovate, serrated, veined leaflets on one plane."""
    rng = object_rng(key, leaf.id)
    rot = camera_from_row.rotation @ _leaf_rotation(leaf)
    # Python floats keep the pixel arrays in float32 (numpy scalars would promote them).
    e1, e2, n = (rot[:, k].tolist() for k in range(3))
    c = camera_from_row.apply(np.array(leaf.center_mm)).tolist()
    if c[2] <= 50:
        return
    radius = 0.6 * max(leaf.size_mm)
    u, v = _project(c, canvas.intr)
    r_px = canvas.intr.fx * radius / c[2]
    box = canvas.roi(u, v, r_px, r_px)
    if box is None:
        return
    x0, y0, x1, y1 = box
    rx = canvas.rx[None, x0:x1]
    ry = canvas.ry[y0:y1, None]
    denom = n[0] * rx + n[1] * ry + n[2]
    ok = np.abs(denom) > 0.06  # nearly edge-on leaves are too thin to show
    n_dot_c = n[0] * c[0] + n[1] * c[1] + n[2] * c[2]
    t = np.where(ok, n_dot_c / np.where(ok, denom, 1.0), -1.0).astype(np.float32)
    px, py, pz = rx * t - c[0], ry * t - c[1], t - c[2]
    a = px * e1[0] + py * e1[1] + pz * e1[2]
    b = px * e2[0] + py * e2[1] + pz * e2[2]
    half_w, half_l = leaf.size_mm[0] / 2, leaf.size_mm[1] / 2
    inside = np.zeros(t.shape, bool)
    vein = np.zeros(t.shape, bool)
    for angle in (-0.9, 0.0, 0.9):  # the three leaflets fan out from the leaf centre
        ca, sa = math.cos(angle), math.sin(angle)
        la = ca * a + sa * b
        lb = -sa * a + ca * b
        lw, ll = half_w * 0.45, half_l * 0.5
        lb_c = lb - ll * 0.9
        theta = np.arctan2(lb_c, la)
        edge = 1.0 + 0.06 * np.sin(18 * theta)  # serrated margin
        q = (la / lw) ** 2 + (lb_c / ll) ** 2
        inside |= q <= edge
        vein |= (np.abs(la) < 0.9) & (q <= 1.0)
    mask = ok & (t > 0) & inside
    if not mask.any():
        return
    colour = illum.leaf(rng)
    sign = 1.0 if n_dot_c < 0 else -1.0  # the side we see faces the camera
    underside = n_dot_c > 0  # looking up at the leaf: its paler underside
    diffuse = max(0.0, sign * float(np.dot(n, sun_cam)))
    shade = 0.55 + 0.6 * diffuse * (0.5 + 0.5 * illum.sun)
    s = colour.s * (0.7 if underside else 1.0)
    val = np.full(t.shape, colour.v * shade * (1.15 if underside else 1.0), np.float32)
    val[vein] *= 0.82
    val *= 1.0 + 0.06 * _patch(canvas, t.shape, leaf.id)
    canvas.write(box, mask, t, (colour.h + rng.uniform(-2, 2)) % 180.0, s, val)


def _calyx_point(berry: BerrySpec, center: Vec3) -> F64:
    axis = _berry_axis_row(berry)
    return center.to_array() + axis * 0.4 * berry.length_mm


def _berry_axis_row(berry: BerrySpec) -> F64:
    tilt = math.radians(berry.tilt_deg)
    az = math.radians(berry.tilt_azimuth_deg)
    return np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt)])


def _draw_stems(
    canvas: _Canvas,
    scene: Scene,
    berries: list[BerrySpec],
    centres: Mapping[str, Vec3],
    key: int,
    camera_from_row: RigidTransform,
    illum: Illumination,
    view_x: tuple[float, float],
) -> None:
    """Peduncles (anchor -> calyx, sagging arcs) and petioles (crown -> leaf)."""
    curves: list[tuple[F64, F64, F64, float, Hsv]] = []
    for b in berries:
        start = np.array(b.peduncle.anchor_mm)
        end = _calyx_point(b, centres[b.id])
        mid = (start + end) / 2 + np.array([0.0, -8.0, 0.12 * np.linalg.norm(end - start)])
        curves.append((start, mid, end, PEDUNCLE_DIAMETER_MM, illum.stem(object_rng(key, b.id, 7))))
    for plant in scene.plants:
        if not view_x[0] - 300 <= plant.crown_mm[0] <= view_x[1] + 300:
            continue
        crown = np.array(plant.crown_mm)
        for leaf in plant.leaves:
            end = np.array(leaf.center_mm)
            mid = (crown + end) / 2 + np.array([0.0, 0.0, 25.0])
            curves.append(
                (crown, mid, end, PETIOLE_DIAMETER_MM, illum.stem(object_rng(key, leaf.id, 7)))
            )
    if not curves:
        return
    intr = canvas.intr
    # All curves at once: quadratic Beziers sampled at STEM_SAMPLES points each.
    ctrl = np.array([[c[0], c[1], c[2]] for c in curves])  # (n, 3, 3) row frame
    cam = ctrl @ camera_from_row.rotation.T + camera_from_row.translation
    s = np.linspace(0.0, 1.0, STEM_SAMPLES)[None, :, None]
    pts = (
        (1 - s) ** 2 * cam[:, None, 0] + 2 * (1 - s) * s * cam[:, None, 1] + s * s * cam[:, None, 2]
    )
    z = pts[..., 2]
    ok = z > 50.0
    zs = np.where(ok, z, 1.0)
    u = intr.fx * pts[..., 0] / zs + intr.cx
    v = intr.fy * pts[..., 1] / zs + intr.cy
    colours = np.array([[c[4].h, c[4].s, c[4].v * (0.8 + 0.2 * illum.sun)] for c in curves])
    width_px = np.array([c[3] for c in curves])[:, None] * intr.fx / zs
    col = np.broadcast_to(colours[:, None, :], (*z.shape, 3))
    # Thick enough stems cover two pixel columns.
    u_all = np.concatenate([u - 0.5 * (width_px > 1.2), u + 0.5 * (width_px > 1.2)], axis=None)
    v_all = np.concatenate([v, v], axis=None)
    z_all = np.concatenate([z, z], axis=None).astype(np.float32)
    ok_all = np.concatenate([ok, ok], axis=None)
    col_all = np.concatenate([col.reshape(-1, 3), col.reshape(-1, 3)]).astype(np.float32)
    ui = np.rint(u_all).astype(np.int64)
    vi = np.rint(v_all).astype(np.int64)
    keep = ok_all & (ui >= 0) & (ui < canvas.w) & (vi >= 0) & (vi < canvas.h)
    idx = (vi * canvas.w + ui)[keep]
    zk, ck = z_all[keep], col_all[keep]
    order = np.lexsort((zk, idx))  # nearest first within each pixel
    idx, zk, ck = idx[order], zk[order], ck[order]
    first = np.unique(idx, return_index=True)[1]
    idx, zk, ck = idx[first], zk[first], ck[first]
    flat_depth = canvas.depth.reshape(-1)
    near = zk < flat_depth[idx]
    idx, zk, ck = idx[near], zk[near], ck[near]
    flat_depth[idx] = zk
    canvas.hue.reshape(-1)[idx] = ck[:, 0]
    canvas.sat.reshape(-1)[idx] = ck[:, 1]
    canvas.val.reshape(-1)[idx] = ck[:, 2]
    canvas.ids.reshape(-1)[idx] = -1


def _radius_profile(h: F32, radius: float, length: float) -> F32:
    """Vectorised ``berry_radius_at``: radius of the section ``h`` mm above the centre."""
    up = np.clip(h / (0.4 * length), 0.0, 1.0)
    down = np.clip(-h / (0.6 * length), 0.0, 1.0)
    r_up = radius * np.sqrt(np.clip(1.0 - up * up, 0.0, 1.0))
    r_down = radius * np.clip(1.0 - down**1.6, 0.0, 1.0) ** 0.6
    out: F32 = np.where(h >= 0, r_up, r_down).astype(np.float32)
    return out


def _draw_berry(
    canvas: _Canvas,
    berry: BerrySpec,
    index: int,
    center_row: Vec3,
    key: int,
    camera_from_row: RigidTransform,
    illum: Illumination,
    sun_cam: F32,
) -> int:
    """Draw one berry; returns its flesh pixel count without occlusion."""
    c = camera_from_row.apply(center_row.to_array()).tolist()
    if c[2] <= 50:
        return 0
    axis = (camera_from_row.rotation @ _berry_axis_row(berry)).tolist()
    radius, length = berry.diameter_mm / 2, berry.length_mm
    reach = max(radius, 0.6 * length) + 1.0
    u, v = _project(c, canvas.intr)
    r_px = canvas.intr.fx * reach / c[2] + 1
    box = canvas.roi(u, v, r_px, r_px)
    if box is None:
        return 0
    x0, y0, x1, y1 = box
    qx = canvas.rx[None, x0:x1] * c[2] - c[0]
    qy = canvas.ry[y0:y1, None] * c[2] - c[1]
    fa = math.hypot(axis[0], axis[1])
    ax, ay = (axis[0] / fa, axis[1] / fa) if fa > 1e-3 else (0.0, -1.0)
    along = qx * ax + qy * ay
    lat = (-qx * ay + qy * ax).astype(np.float32)
    hh = (along / max(fa, 0.5)).astype(np.float32)  # approximate axial coordinate (mm)
    r = _radius_profile(hh, radius, length)
    inside = np.abs(lat) < r
    if not inside.any():
        return 0
    front = np.sqrt(np.clip(r * r - lat * lat, 0.0, None))
    z = (c[2] + hh * axis[2] - front).astype(np.float32)
    # Surface normal of the body of revolution: radial part plus the profile's slope along the axis.
    dr = _radius_profile(hh + 0.5, radius, length) - _radius_profile(hh - 0.5, radius, length)
    perp = (-ay, ax, 0.0)
    nx = lat * perp[0] - r * dr * axis[0]
    ny = lat * perp[1] - r * dr * axis[1]
    nz = -front - r * dr * axis[2]
    norm = np.sqrt(nx * nx + ny * ny + nz * nz) + 1e-6
    nx, ny, nz = nx / norm, ny / norm, nz / norm
    sx, sy, sz = (float(v) for v in sun_cam)
    diffuse = np.clip(nx * sx + ny * sy + nz * sz, 0.0, 1.0)
    contrast = 0.45 + 0.55 * illum.sun
    shade = (1.0 - contrast * 0.5) + contrast * diffuse
    rng = object_rng(key, berry.id)
    # Achenes: a jittered grid of seeds on the surface (angle around the axis x height).
    ang = np.arctan2(lat, front + 1e-3) * radius
    cell_a, cell_h = np.floor(ang / 3.2), np.floor(hh / 3.2)
    hsh = np.sin(cell_a * 12.9898 + cell_h * 78.233 + float(rng.uniform(0, 100))) * 43758.5453
    seeds = (hsh - np.floor(hsh)) > 0.7
    t_axis = (hh + 0.6 * length) / length  # 0 at the tip, 1 at the calyx
    calyx_edge = 1.0 - 0.13 * (0.55 + 0.45 * np.abs(np.cos(5 * np.arctan2(lat, front + 1e-3))))
    calyx = t_axis > calyx_edge
    flesh = inside & ~calyx
    # Colour by ripeness: ripe red; turning red from the tip up to a blend into pale shoulders.
    red = illum.ripe_berry(rng) if berry.ripeness >= 0.8 else illum.turning_red(rng)
    pale = illum.unripe_part(berry.ripeness, rng)
    red_extent = float(np.clip((berry.ripeness - RED_FROM) / RED_SPAN, 0.0, 1.0)) ** 2
    mix = np.clip((t_axis - red_extent) / 0.12 + 0.5, 0.0, 1.0) if red_extent < 1.0 else 0.0
    hue_red = red.h if red.h < 90 else red.h - 180.0
    hue = (1 - mix) * hue_red + mix * pale.h + 1.5 * (t_axis - 0.5)
    sat = (1 - mix) * red.s + mix * pale.s
    val = (1 - mix) * red.v + mix * pale.v
    # Keep the berry's mean value where the light model puts it: normalise the shading.
    shade_mean = float(shade[flesh].mean()) if flesh.any() else 1.0
    shade = shade / shade_mean
    val = val * shade
    sat = sat * (1.0 + 0.15 * (1.0 - shade))
    hue = np.where(seeds, hue + 5.0, hue)
    sat = np.where(seeds, sat * 0.9, sat)
    val = np.where(seeds, val * 0.92, val)
    texture = 1.0 + 0.05 * _patch(canvas, hh.shape, berry.id)
    val = val * texture
    # Specular highlight (wet, waxy skin): desaturates and brightens; stronger in sun.
    half = (sun_cam + np.array([0.0, 0.0, -1.0], np.float32)).astype(np.float64)
    half = (half / np.linalg.norm(half)).tolist()
    spec = np.clip(nx * half[0] + ny * half[1] + nz * half[2], 0.0, 1.0) ** 30
    spec *= (0.35 + 0.55 * illum.sun) * float(rng.uniform(0.6, 1.2))
    sat = sat * (1.0 - 0.85 * spec)
    val = val + (255.0 - val) * spec
    # Wet fruit (dew, irrigation): small sharp glints of droplets on the lit side, which cut
    # holes into the red a thresholded mask sees.
    wet = object_rng(key, berry.id, WET_SALT)
    if wet.random() < WET_PROBABILITY:
        drop = np.sin(cell_a * 39.3467 + cell_h * 11.135 + wet.uniform(0, 100)) * 24634.6345
        glint = ((drop - np.floor(drop)) > 0.96) & (diffuse > 0.35) & ~seeds
        sat = np.where(glint, sat * 0.2, sat)
        val = np.where(glint, 250.0, val)
    if berry.ripeness >= 0.8 and flesh.any():
        # The light model describes the mean S and V measured over the berry in the image, with
        # its shading, seeds and highlights: rescale so the measured mean is the model's.
        sat = sat * (red.s / max(float(sat[flesh].mean()), 1.0))
        val = val * (red.v / max(float(val[flesh].mean()), 1.0))
    green = illum.calyx(rng)
    hue = np.where(calyx, green.h, hue) % 180.0
    sat = np.where(calyx, green.s, sat)
    val = np.where(calyx, green.v * shade, val)
    f32 = np.float32
    canvas.write(box, flesh, z, hue.astype(f32), np.clip(sat, 0, 255).astype(f32),
                 np.clip(val, 0, 255).astype(f32), berry_index=index)  # fmt: skip
    canvas.write(box, inside & calyx, z, hue.astype(f32), sat.astype(f32),
                 np.clip(val, 0, 255).astype(f32))  # fmt: skip
    return int(flesh.sum())


def _draw_box(
    canvas: _Canvas,
    box: Box,
    camera_from_arm: RigidTransform,
    illum: Illumination,
    sun_cam: F32,
) -> None:
    """The faces of an arm-frame box that face the camera."""
    lo, hi = box.lo_mm.to_array(), box.hi_mm.to_array()
    colour = illum.material(*BOX_MATERIALS.get(box.material, BOX_MATERIALS["aluminium"]))
    center = (lo + hi) / 2
    half = (hi - lo) / 2
    cam_pos = camera_from_arm.inverse().translation
    rot = camera_from_arm.rotation
    for axis in range(3):
        for sign in (-1.0, 1.0):
            normal = np.zeros(3)
            normal[axis] = sign
            face_c = center + normal * half[axis]
            if float(normal @ (cam_pos - face_c)) <= 0:
                continue  # facing away from the camera
            a1, a2 = [k for k in range(3) if k != axis]
            e1, e2 = np.zeros(3), np.zeros(3)
            e1[a1], e2[a2] = 1.0, 1.0
            _draw_quad(canvas, camera_from_arm.apply(face_c), rot @ e1, rot @ e2,
                       (half[a1], half[a2]), colour, sun_cam)  # fmt: skip


_noise_lock = threading.Lock()
_noise_tiles: dict[tuple[int, int], F32] = {}
_NOISE_MARGIN = 64


def _noise_tile(h: int, w: int) -> F32:
    """A fixed standard-normal tile a little larger than the frame; frames take random crops."""
    with _noise_lock:
        tile = _noise_tiles.get((h, w))
        if tile is None:
            rng = np.random.default_rng(0x5EED)
            tile = rng.standard_normal((h + _NOISE_MARGIN, w + _NOISE_MARGIN, 3)).astype(np.float32)
            tile.setflags(write=False)
            _noise_tiles[(h, w)] = tile
        return tile


def _patch(canvas: _Canvas, shape: tuple[int, ...], object_id: str) -> F32:
    """Standard-normal texture for one object: a crop of the noise tile at a place fixed by the
    object's id, so an object keeps its texture from frame to frame."""
    tile = _noise_tile(canvas.h, canvas.w)
    code = zlib.crc32(object_id.encode())
    oy, ox, ch = code % _NOISE_MARGIN, (code >> 8) % _NOISE_MARGIN, (code >> 16) % 3
    return tile[oy : oy + shape[0], ox : ox + shape[1], ch]


def _motion_blur_px(rng: np.random.Generator) -> float:
    """Length of this frame's motion blur (the arm or the camera still moving, wind): none in
    ``1 - MOTION_BLUR_PROBABILITY`` of the frames, else up to ``MOTION_BLUR_MAX_PX``."""
    if rng.random() >= MOTION_BLUR_PROBABILITY:
        return 0.0
    return float(rng.uniform(1.5, MOTION_BLUR_MAX_PX))


def _motion_kernel(length_px: float) -> npt.NDArray[np.float32]:
    """A horizontal line kernel ``length_px`` long (fractional ends), normalised."""
    n = math.ceil(length_px) | 1
    k = np.zeros((1, n), np.float32)
    k[0, :] = 1.0
    edge = (length_px - (n - 2)) / 2 if n > 2 else 1.0
    k[0, 0] = k[0, -1] = max(0.0, min(1.0, edge))
    return k / k.sum()


def _finish_colour(
    canvas: _Canvas, illum: Illumination, rng: np.random.Generator, blur_px: float = 0.0
) -> npt.NDArray[np.uint8]:
    """HSV planes -> BGR with optics blur, motion blur (``blur_px`` long, horizontal) and
    sensor noise (stronger in dim light)."""
    np.clip(canvas.sat, 0.0, 255.0, out=canvas.sat)
    # OpenCV's float HSV: H in degrees, S and V in [0, 1].
    hsv = cv2.merge([canvas.hue * 2.0, canvas.sat * (1 / 255), canvas.val * (1 / 255)])
    bgr = cv2.GaussianBlur(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR), (3, 3), 0.6)
    if blur_px > 1.0:
        bgr = cv2.filter2D(bgr, -1, _motion_kernel(blur_px))
    tile = _noise_tile(canvas.h, canvas.w)
    oy, ox = (int(v) for v in rng.integers(0, _NOISE_MARGIN, size=2))
    sd = NOISE_SD_DARK + (NOISE_SD_SUN - NOISE_SD_DARK) * illum.sun
    # A crop of the tile is a view with a row stride, which OpenCV takes without a copy.
    noise = tile[oy : oy + canvas.h, ox : ox + canvas.w]
    bgr = cv2.scaleAdd(noise, sd / 255.0, bgr)
    out: npt.NDArray[np.uint8] = cv2.convertScaleAbs(bgr, alpha=255.0)
    return out


#: Standard-normal thresholds for depth holes: edges lose 60 %, black surfaces 35 %.
_EDGE_HOLE_Z = 0.253
_BLACK_HOLE_Z = -0.385


def _finish_depth(
    canvas: _Canvas, camera: CameraConfig, rng: np.random.Generator
) -> npt.NDArray[np.uint16]:
    """Camera z -> a 16-bit depth image with noise, holes and range limits (0 = no depth)."""
    z = canvas.depth
    finite = z < 1e9
    zf = np.where(finite, z, np.float32(0.0))
    metres2 = cv2.multiply(zf, zf, scale=1e-6)
    tile = _noise_tile(canvas.h, canvas.w)
    oy, ox = (int(v) for v in rng.integers(0, _NOISE_MARGIN, size=2))
    c_noise = int(rng.integers(3))
    c_hole = (c_noise + 1 + int(rng.integers(2))) % 3
    white = np.ascontiguousarray(tile[oy : oy + canvas.h, ox : ox + canvas.w, c_noise])
    holes_n = tile[oy : oy + canvas.h, ox : ox + canvas.w, c_hole]
    coarse = rng.standard_normal((canvas.h // 40 + 2, canvas.w // 40 + 2)).astype(np.float32)
    smooth = cv2.resize(coarse, (canvas.w, canvas.h), interpolation=cv2.INTER_CUBIC)
    sigma = cv2.addWeighted(white, DEPTH_SIGMA_1M_MM, smooth, DEPTH_CORRELATED_SIGMA_1M_MM, 0.0)
    noisy = cv2.add(zf, cv2.multiply(metres2, sigma))
    # Holes: stereo shadows at depth edges, black low-texture surfaces, random drop-outs whose
    # rate grows with distance.
    grad = cv2.morphologyEx(zf, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8))
    holes = (grad > DEPTH_EDGE_MM) & (holes_n < _EDGE_HOLE_Z)
    holes |= (canvas.val < 40) & (holes_n < _BLACK_HOLE_Z)
    holes |= holes_n < -3.2 + 0.6 * np.sqrt(metres2)
    valid = finite & ~holes & (noisy >= camera.depth_min_mm) & (noisy <= camera.depth_max_mm)
    noisy += 0.5
    noisy[~valid] = 0.0
    out: npt.NDArray[np.uint16] = noisy.astype(np.uint16)
    return out
