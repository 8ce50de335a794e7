"""What lies behind the table in the simulated camera's view: the polytunnel plastic, the next row
(its gutter, foliage and a few distant berries) with a dense canopy behind it, the ground, table
legs, LED grow-light strips and lamp tubes, and clutter including red things that are not berries
(signs, crates, hoses).

Objects live in the row frame so they move with the base; the layer is cached per scene and base
position because it does not change while the arms work (frames then differ by noise only).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.core.geometry import RigidTransform
from harvestbot.core.types import CameraIntrinsics
from harvestbot.sim.render_materials import Illumination
from harvestbot.sim.scene import Scene, TableSpec

F32 = npt.NDArray[np.float32]

#: The next row's gutter front is this far behind ours (a 1.5 m path between tables).
NEXT_ROW_OFFSET_MM = 1500.0
#: Ground level in the arm frame (table tops stand about 1.2 m high).
GROUND_Z_MM = -700.0
#: Table legs every this many mm along the row.
LEG_SPACING_MM = 1250.0
#: Leaves of the dense canopy behind the next row: one every this many mm along the row.
CANOPY_SPACING_MM = 45.0
#: Share of scenes with an LED grow-light strip in view, and its LED pitch.
LED_STRIP_PROBABILITY = 0.6
LED_PITCH_MM = 33.0
#: Cache this many background layers (one per image area in use).
_CACHE_SIZE = 8


@dataclass(frozen=True, slots=True, eq=False)
class Background:
    """HSV planes (float32) and depth (float32 mm, inf = no return) of the background."""

    hue: F32
    sat: F32
    val: F32
    depth: F32


_cache: OrderedDict[tuple[object, ...], Background] = OrderedDict()
_lock = threading.Lock()


def background(
    scene: Scene,
    scene_key: int,
    base_x_mm: float,
    intr: CameraIntrinsics,
    camera_from_row: RigidTransform,
    illum: Illumination,
) -> Background:
    """The background layer (cached; the arrays must be copied before writing into them)."""
    key = (
        scene_key,
        scene.name,
        round(base_x_mm, 1),
        intr,
        tuple(np.round(camera_from_row.as_matrix().ravel(), 4)),
        round(illum.sunlight, 2),
        illum.light,  # the light model's colours, not only the sunlight level
    )
    with _lock:
        hit = _cache.get(key)
        if hit is not None:
            _cache.move_to_end(key)
            return hit
    bg = _draw(scene, scene_key, intr, camera_from_row, illum)
    with _lock:
        _cache[key] = bg
        while len(_cache) > _CACHE_SIZE:
            _cache.popitem(last=False)
    return bg


def _project(
    points_row: npt.NDArray[np.float64], camera_from_row: RigidTransform, intr: CameraIntrinsics
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    cam = camera_from_row.apply(points_row)
    z = np.maximum(cam[:, 2], 1.0)
    uv = np.stack([intr.fx * cam[:, 0] / z + intr.cx, intr.fy * cam[:, 1] / z + intr.cy], axis=1)
    return uv, cam[:, 2]


Fill = Callable[[npt.NDArray[np.float64], tuple[float, float, float], float], None]
#: Whether anything within ``r`` mm of the row-frame point (x, y, z) can reach the image.
Sees = Callable[[float, float, float, float], bool]
#: Pixels of slack in ``sees`` (the fill rounds its vertices to whole pixels).
SEES_MARGIN_PX = 3.0


def sees_in(camera_from_row: RigidTransform, intr: CameraIntrinsics) -> Sees:
    """A cheap, conservative test that skips a polygon the image cannot show (most of the 8 m of
    background drawn round the camera is outside its view): True unless every point within the
    box of half-size ``r`` round the point projects outside the image (or the box is not
    wholly in front of the camera, when it cannot tell). Plain floats: a few microseconds."""
    rot = camera_from_row.rotation.tolist()
    tx, ty, tz = camera_from_row.translation.tolist()
    w, h = intr.width + SEES_MARGIN_PX, intr.height + SEES_MARGIN_PX

    def sees(x: float, y: float, z: float, r: float) -> bool:
        cx = rot[0][0] * x + rot[0][1] * y + rot[0][2] * z + tx
        cy = rot[1][0] * x + rot[1][1] * y + rot[1][2] * z + ty
        cz = rot[2][0] * x + rot[2][1] * y + rot[2][2] * z + tz
        z_near = cz - r
        if z_near <= 1.0:
            return True
        # u = fx X / Z + cx is monotonic in X and in Z: its extremes are at the box's corners.
        us = [intr.fx * a / b + intr.cx for a in (cx - r, cx + r) for b in (z_near, cz + r)]
        vs = [intr.fy * a / b + intr.cy for a in (cy - r, cy + r) for b in (z_near, cz + r)]
        return (
            max(us) >= -SEES_MARGIN_PX
            and min(us) <= w
            and max(vs) >= -SEES_MARGIN_PX
            and min(vs) <= h
        )

    return sees


def _lights_and_canopy(
    fill: Fill,
    sees: Sees,
    scene_key: int,
    table: TableSpec,
    illum: Illumination,
    x_range: tuple[float, float],
    far_y: float,
    cam_origin: npt.NDArray[np.float64],
) -> None:
    """What real table-top tunnels show behind the row and the renderer used to leave out: a dense
    second canopy behind the next row's foliage, LED grow-light strips (rows of small
    self-lit pink-red dots: red specks that are no berries) and white lamp tubes hung between
    the rows. Own random stream, so the rest of the background is drawn as before."""
    rng = np.random.default_rng([scene_key, 0xB7])
    x0, x1 = x_range
    # Dense canopy: overlapping leaves, darker where they shade each other.
    canopy_y = far_y + 70.0
    for k in range(int((x1 - x0) // CANOPY_SPACING_MM)):
        fx = x0 + k * CANOPY_SPACING_MM + rng.uniform(-30, 30)
        fz = rng.uniform(table.top_z_mm - 300.0, table.top_z_mm + 260.0)
        size = rng.uniform(50, 130)
        leaf = illum.leaf(rng)
        turn = rng.uniform(0, np.pi)
        shade = rng.uniform(0.45, 0.9)  # drawn whether or not the leaf is seen: the same stream
        if not sees(fx, canopy_y, fz, size):
            continue
        ell = np.array([[fx + size * np.cos(a + turn) * 0.9,
                         canopy_y,
                         fz + 0.55 * size * np.sin(a)]
                        for a in np.linspace(0, 2 * np.pi, 10, endpoint=False)])  # fmt: skip
        fill(ell, (leaf.h, leaf.s, leaf.v * shade), float(canopy_y - cam_origin[1]))
    # LED strips: dots every LED_PITCH_MM, self-lit (the sunlight does not scale them).
    for _ in range(int(rng.random() < LED_STRIP_PROBABILITY) + int(rng.random() < 0.3)):
        y = far_y - rng.uniform(200.0, 900.0)
        z = table.top_z_mm + rng.uniform(450.0, 900.0)
        hue, sat = rng.uniform(168.0, 179.0), rng.uniform(110.0, 210.0)
        r = rng.uniform(3.0, 5.0)
        for lx in np.arange(x0 + rng.uniform(0, LED_PITCH_MM), x1, LED_PITCH_MM):
            if not sees(float(lx), y, z, r):
                continue
            dot = np.array([[lx + r * np.cos(a), y, z + r * np.sin(a)]
                            for a in np.linspace(0, 2 * np.pi, 6, endpoint=False)])  # fmt: skip
            fill(dot, (hue, sat, 255.0), float(y - cam_origin[1]))
    # Lamp tubes: bright, nearly white bars.
    for _ in range(int(rng.integers(0, 3))):
        y = far_y - rng.uniform(100.0, 800.0)
        z = table.top_z_mm + rng.uniform(500.0, 1000.0)
        cx, half = rng.uniform(x0 + 2500.0, x1 - 2500.0), rng.uniform(300.0, 600.0)
        tube = np.array([[cx - half, y, z - 15], [cx + half, y, z - 15], [cx + half, y, z + 15],
                         [cx - half, y, z + 15]])  # fmt: skip
        fill(
            tube, (rng.uniform(20.0, 40.0), rng.uniform(5.0, 25.0), 252.0), float(y - cam_origin[1])
        )


def _draw(
    scene: Scene,
    scene_key: int,
    intr: CameraIntrinsics,
    camera_from_row: RigidTransform,
    illum: Illumination,
) -> Background:
    rng = np.random.default_rng([scene_key, 0xB6])
    w, h = intr.width, intr.height
    hue = np.zeros((h, w), np.float32)
    sat = np.zeros((h, w), np.float32)
    val = np.zeros((h, w), np.float32)
    depth = np.full((h, w), np.inf, np.float32)
    table = scene.table
    cam_origin = camera_from_row.inverse().translation
    far_y = table.front_y_mm + NEXT_ROW_OFFSET_MM

    # One mask for every polygon; each fill clears what it drew.
    m = np.zeros((h, w), np.uint8)
    sees = sees_in(camera_from_row, intr)

    def fill(poly: npt.NDArray[np.float64], colour: tuple[float, float, float], z: float) -> None:
        uv, zs = _project(poly, camera_from_row, intr)
        if np.all(zs <= 1.0):
            return
        pts = np.round(uv).astype(np.int32)
        # fillPoly sets no pixel outside the vertices' bounding box: work only inside it.
        x0, y0 = max(0, int(pts[:, 0].min())), max(0, int(pts[:, 1].min()))
        x1, y1 = min(w, int(pts[:, 0].max()) + 1), min(h, int(pts[:, 1].max()) + 1)
        if x0 >= x1 or y0 >= y1:
            return
        cv2.fillPoly(m, [pts], 1)
        win = np.s_[y0:y1, x0:x1]
        sel = m[win].astype(bool) & (z < depth[win])
        m[win] = 0
        hue[win][sel], sat[win][sel], val[win][sel] = colour
        depth[win][sel] = z

    # Tunnel plastic: bright, nearly colourless, with folds; no depth return (too far).
    cols = np.arange(w, dtype=np.float32)
    folds = 1.0 + 0.06 * np.sin(cols / (w / 7.0) + rng.uniform(0, 6.28))
    plastic = illum.material(rng.uniform(15, 30), rng.uniform(8, 25), rng.uniform(205, 240))
    hue[:] = plastic.h
    sat[:] = plastic.s
    val[:] = np.clip(plastic.v * folds[None, :], 0, 255)
    rows = np.arange(h, dtype=np.float32)[:, None]
    val *= (1.0 - 0.15 * rows / h).astype(np.float32)  # darker towards the ground
    # Ground (black woven ground cover or soil) below the horizon, with its depth per row.
    ground = illum.material(*(rng.choice([(100.0, 10.0, 40.0), (15.0, 60.0, 90.0)])))
    x0 = cam_origin[0] - 4000.0
    x1 = cam_origin[0] + 4000.0
    for y_near, y_far in ((cam_origin[1] + 600.0, far_y + 300.0),):
        poly = np.array(
            [[x0, y_near, GROUND_Z_MM], [x1, y_near, GROUND_Z_MM], [x1, y_far, GROUND_Z_MM],
             [x0, y_far, GROUND_Z_MM]]
        )  # fmt: skip
        fill(poly, (ground.h, ground.s, ground.v), float(far_y - cam_origin[1]))
    # The next row: gutter band, foliage above and below it, a few distant berries.
    gutter = illum.material(100, 12, 38)
    foliage_z = (table.top_z_mm - 260.0, table.top_z_mm + 180.0)
    for k in range(int((x1 - x0) // 120)):
        fx = x0 + k * 120 + rng.uniform(-40, 40)
        fz = rng.uniform(*foliage_z)
        size = rng.uniform(60, 160)
        leaf = illum.leaf(rng)
        shade = rng.uniform(0.6, 1.0)  # drawn whether or not the leaf is seen: the same stream
        if not sees(fx, far_y + 40, fz, size):
            continue
        ell = np.array([[fx + size * np.cos(a), far_y + 40, fz + 0.6 * size * np.sin(a)]
                        for a in np.linspace(0, 2 * np.pi, 12, endpoint=False)])  # fmt: skip
        fill(ell, (leaf.h, leaf.s, leaf.v * shade), float(far_y + 40 - cam_origin[1]))
    under = table.top_z_mm - table.thickness_mm
    band = np.array(
        [[x0, far_y, table.top_z_mm], [x1, far_y, table.top_z_mm], [x1, far_y, under],
         [x0, far_y, under]]
    )  # fmt: skip
    fill(band, (gutter.h, gutter.s, gutter.v), float(far_y - cam_origin[1]))
    for _ in range(int(rng.integers(0, 6))):
        bx = rng.uniform(x0 + 2000, x1 - 2000)
        bz = rng.uniform(table.top_z_mm - 250, table.top_z_mm - 60)
        berry = illum.ripe_berry(rng)
        r = rng.uniform(12, 20)
        disc = np.array([[bx + r * np.cos(a), far_y + 20, bz + r * 1.2 * np.sin(a)]
                         for a in np.linspace(0, 2 * np.pi, 10, endpoint=False)])  # fmt: skip
        fill(disc, (berry.h, berry.s, berry.v), float(far_y + 20 - cam_origin[1]))
    # Our table's legs (galvanised posts), from the ground to the gutter's underside.
    steel = illum.material(105, 18, 120)
    leg_y = table.front_y_mm + table.depth_mm / 2
    start = np.floor((x0 - table.x_start_mm) / LEG_SPACING_MM) * LEG_SPACING_MM + table.x_start_mm
    for lx in np.arange(start, x1, LEG_SPACING_MM):
        if not table.x_start_mm - 50 <= lx <= table.x_end_mm + 50:
            continue
        bottom = table.top_z_mm - table.thickness_mm
        post = np.array([[lx - 20, leg_y, GROUND_Z_MM], [lx + 20, leg_y, GROUND_Z_MM],
                         [lx + 20, leg_y, bottom], [lx - 20, leg_y, bottom]])  # fmt: skip
        fill(post, (steel.h, steel.s, steel.v), float(leg_y - cam_origin[1]))
    # Clutter: a red sign on a tunnel hoop, a red crate on the path, a hose, a white label board.
    for _ in range(int(rng.integers(0, 3))):
        colour = illum.red_prop(rng)
        kind = rng.choice(["sign", "crate", "hose"])
        cx = rng.uniform(cam_origin[0] - 900, cam_origin[0] + 900)
        if kind == "sign":
            y, z, sw, sh = far_y + 600, rng.uniform(table.top_z_mm, table.top_z_mm + 500), 300, 200
        elif kind == "crate":
            y, z, sw, sh = far_y - 700, GROUND_Z_MM + 150, 400, 300
        else:
            y, z, sw, sh = far_y - 200, GROUND_Z_MM + rng.uniform(20, 300), 1500, 25
        rect = np.array([[cx - sw / 2, y, z - sh / 2], [cx + sw / 2, y, z - sh / 2],
                         [cx + sw / 2, y, z + sh / 2], [cx - sw / 2, y, z + sh / 2]])  # fmt: skip
        fill(rect, (colour.h, colour.s, colour.v), float(y - cam_origin[1]))
    _lights_and_canopy(fill, sees, scene_key, table, illum, (x0, x1), far_y, cam_origin)
    # Low-frequency mottling so no background region is one flat colour.
    small = rng.normal(1.0, 0.08, size=(max(2, h // 24), max(2, w // 24))).astype(np.float32)
    val *= cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    np.clip(val, 0, 255, out=val)
    for a in (hue, sat, val, depth):
        a.setflags(write=False)
    return Background(hue, sat, val, depth)
