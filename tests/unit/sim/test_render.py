"""The renderer: determinism, ground truth, overrides, colour per the light model, depth."""

from __future__ import annotations

from collections import OrderedDict

import cv2
import numpy as np
import pytest

from harvestbot.config import load_config
from harvestbot.core.geometry import Vec3
from harvestbot.sim import render, render_background
from harvestbot.sim.render import Box, render_frame
from harvestbot.sim.render_eval import perception_scene
from harvestbot.sim.scene import load_scene
from harvestbot.vision.light import expected_sv

CONFIG = load_config(None)
CAMERA = CONFIG.camera


@pytest.fixture(scope="module")
def scene():
    return perception_scene(42, 200.0)


def test_same_arguments_same_frame_and_noise_follows_the_seed(scene):
    a = render_frame(scene, CAMERA, seed=3, frame_id=1)
    b = render_frame(scene, CAMERA, seed=3, frame_id=1)
    c = render_frame(scene, CAMERA, seed=4, frame_id=1)
    assert np.array_equal(a.frame.color_bgr, b.frame.color_bgr)
    assert np.array_equal(a.frame.depth_mm, b.frame.depth_mm)
    assert not np.array_equal(a.frame.color_bgr, c.frame.color_bgr)
    # Only the noise differs: the scene content is the same.
    assert np.array_equal(a.truth.id_image, c.truth.id_image)
    assert a.frame.color_bgr.shape == (480, 640, 3) and a.frame.depth_mm.dtype == np.uint16


def test_a_frame_on_the_cached_static_layer_is_the_frame_drawn_from_scratch(scene, monkeypatch):
    """Background, gutter, labels and leaves are cached per scene, base offset, camera and light:
    a frame drawn on a cached layer is the frame drawn with every cache empty, and a layer drawn
    under another light model is not reused."""
    monkeypatch.setattr(render, "_layers", OrderedDict())
    monkeypatch.setattr(render_background, "_cache", OrderedDict())
    first, last = scene.targets()[0], scene.targets()[-1]
    kwargs = {
        "base_x_mm": 40.0,
        "seed": 5,
        "frame_id": 2,
        "berry_positions": {first.id: first.center + Vec3(20.0, 0.0, 10.0)},
        "hidden": [last.id],
    }
    dim = CONFIG.vision.light.model_copy(update={"v0": 90.0})
    render_frame(scene, CAMERA, base_x_mm=40.0, light=dim)  # fills the caches for this base
    render_frame(scene, CAMERA, base_x_mm=40.0)
    cached = render_frame(scene, CAMERA, **kwargs)
    assert len(render._layers) == 2
    monkeypatch.setattr(render, "_layers", OrderedDict())
    monkeypatch.setattr(render_background, "_cache", OrderedDict())
    fresh = render_frame(scene, CAMERA, **kwargs)
    assert np.array_equal(cached.frame.color_bgr, fresh.frame.color_bgr)
    assert np.array_equal(cached.frame.depth_mm, fresh.frame.depth_mm)
    assert np.array_equal(cached.truth.id_image, fresh.truth.id_image)
    assert cached.truth.full_pixels == fresh.truth.full_pixels
    assert cached.truth.visible_pixels == fresh.truth.visible_pixels


def test_truth_ids_and_visible_fractions(scene):
    r = render_frame(scene, CAMERA)
    assert len(r.truth.berry_ids) == len(scene.berries())
    assert all(0.0 <= f <= 1.0 for f in r.truth.visible_fraction.values())
    assert any(f < 0.9 for f in r.truth.visible_fraction.values())  # something is occluded
    for i, b in enumerate(r.truth.berry_ids):
        assert int((r.truth.id_image == i).sum()) == r.truth.visible_pixels[b]


def test_hidden_and_moved_berries(scene):
    target = scene.targets()[0]
    base = render_frame(scene, CAMERA)
    gone = render_frame(scene, CAMERA, hidden=[target.id])
    assert target.id not in gone.truth.berry_ids
    moved_to = target.center + Vec3(60.0, 0.0, -40.0)
    moved = render_frame(scene, CAMERA, berry_positions={target.id: moved_to})
    assert moved.truth.centers_arm_mm[target.id].distance_to(moved_to) < 1e-6
    i0 = base.truth.berry_ids.index(target.id)
    i1 = moved.truth.berry_ids.index(target.id)
    u0 = np.nonzero(base.truth.id_image == i0)[1].mean()
    u1 = np.nonzero(moved.truth.id_image == i1)[1].mean()
    assert u1 - u0 == pytest.approx(60.0 * CAMERA.fx / 866.0, rel=0.25)


def test_base_offset_shifts_the_view(scene):
    target = scene.targets()[0]
    a = render_frame(scene, CAMERA, base_x_mm=0.0)
    b = render_frame(scene, CAMERA, base_x_mm=100.0)
    assert b.truth.centers_arm_mm[target.id].x == pytest.approx(target.center.x - 100.0)
    ua = np.nonzero(a.truth.id_image == a.truth.berry_ids.index(target.id))[1].mean()
    ub = np.nonzero(b.truth.id_image == b.truth.berry_ids.index(target.id))[1].mean()
    assert ua - ub == pytest.approx(100.0 * CAMERA.fx / 866.0, rel=0.25)


def test_occluder_box_hides_berries(scene):
    target = scene.targets()[0]
    cam = Vec3(*CAMERA.extrinsic.translation_mm)
    # A gripper-sized box on the line of sight, 100 mm in front of the berry.
    f = (target.center.y - 100.0 - cam.y) / (target.center.y - cam.y)
    c = cam + (target.center - cam) * f
    box = Box(Vec3(c.x - 40, c.y - 20, c.z - 40), Vec3(c.x + 40, c.y + 20, c.z + 40), "black")
    r = render_frame(scene, CAMERA, occluders=[box])
    assert r.truth.visible_fraction[target.id] == 0.0


@pytest.mark.parametrize("light", [0.0, 400.0])
def test_ripe_berry_colour_follows_the_light_model(light):
    """Mean S and V over ripe berry flesh track equations (1)-(2) within the residual spread."""
    scene = perception_scene(7, light)
    r = render_frame(scene, CAMERA, seed=1)
    hsv = cv2.cvtColor(r.frame.color_bgr, cv2.COLOR_BGR2HSV)
    s_exp, v_exp = expected_sv(CONFIG.vision.light, light)
    means_s, means_v = [], []
    for b in r.truth.ripe_visible(0.8):
        sel = r.truth.id_image == r.truth.berry_ids.index(b)
        sel = cv2.erode(sel.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        if sel.sum() > 30:
            means_s.append(hsv[..., 1][sel].mean())
            means_v.append(hsv[..., 2][sel].mean())
    assert len(means_s) >= 5
    assert np.median(means_s) == pytest.approx(s_exp, abs=12)
    assert np.median(means_v) == pytest.approx(v_exp, abs=12)
    assert np.std(means_s) > 1.0  # a residual spread, not one exact colour


def test_depth_matches_geometry_with_noise_and_holes(scene):
    r = render_frame(scene, CAMERA, seed=2)
    target = scene.targets()[0]
    sel = r.truth.id_image == r.truth.berry_ids.index(target.id)
    d = r.frame.depth_mm[sel]
    d = d[d > 0]
    centre_z = 300.0 + 566.0  # berry plane y=300 seen from y=-566
    assert (
        abs(np.median(d) - (centre_z + target.center.y - 300.0 - 0.6 * target.diameter_mm / 2)) < 10
    )
    assert (r.frame.depth_mm == 0).any()  # holes and out-of-range
    assert r.frame.depth_mm.max() <= CAMERA.depth_max_mm


def test_row_scene_renders_only_what_is_in_view():
    row = load_scene("fixtures/scenes/row_12m_seed1.yaml")
    r = render_frame(row, CAMERA, base_x_mm=3000.0)
    xs = [r.truth.centers_arm_mm[b].x for b in r.truth.berry_ids]
    assert xs and min(xs) > -800 and max(xs) < 2000  # the 12 m row has berries far beyond
