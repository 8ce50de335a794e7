"""What the renderer learnt from the real photos: crown canopy above the gutter, LED strips and
lamps behind the row, wet glints, motion blur; and that the detector still copes."""

from __future__ import annotations

import numpy as np
import pytest

from harvestbot.config import load_config
from harvestbot.sim import render
from harvestbot.sim.render import crown_leaves, render_frame
from harvestbot.sim.render_eval import perception_scene

CONFIG = load_config(None)


def test_crown_leaves_stay_above_the_gutter_and_do_not_change_between_frames():
    scene = perception_scene(2001, 200.0)
    leaves = crown_leaves(scene, 17)
    assert len(leaves) >= 5 * len(scene.plants)
    top = scene.table.top_z_mm
    for leaf in leaves:
        half_drop = 0.5 * leaf.size_mm[1] * np.sin(np.radians(leaf.pitch_deg))
        assert leaf.center_mm[2] - half_drop >= top + 5.0 - 1e-9
    assert crown_leaves(scene, 17) == leaves


@pytest.mark.parametrize("length", [1.5, 2.5, 3.0, 4.0])
def test_motion_kernel_has_its_length_and_keeps_brightness(length):
    k = render._motion_kernel(length)
    assert k.sum() == pytest.approx(1.0)
    assert float((k / k.max()).sum()) == pytest.approx(length)


def test_some_frames_are_motion_blurred_and_the_rest_of_the_frame_is_unchanged():
    blurred = [
        render._motion_blur_px(np.random.default_rng([s, 0, 1, render.MOTION_SALT]))
        for s in range(200)
    ]
    share = sum(b > 0 for b in blurred) / len(blurred)
    assert 0.2 < share < 0.5 and max(blurred) <= render.MOTION_BLUR_MAX_PX
    scene = perception_scene(2002, 300.0)
    key = render._scene_key(scene)

    def length(s: int) -> float:
        return render._motion_blur_px(np.random.default_rng([s, s, key, render.MOTION_SALT]))

    def detail(s: int) -> float:
        image = render_frame(scene, CONFIG.camera, seed=s, frame_id=s).frame.color_bgr
        return float(np.abs(np.diff(image.astype(np.int16), axis=1)).mean())

    # Horizontal detail drops in blurred frames (same scene, only blur and noise differ).
    sharp = [s for s in range(30) if length(s) == 0][:2]
    blurred = [s for s in range(30) if length(s) > 2.5][:2]
    assert len(sharp) == len(blurred) == 2
    assert max(map(detail, blurred)) < 0.9 * min(map(detail, sharp))


def test_led_strips_draw_red_specks_behind_the_row():
    # Some scenes have a strip: many small, saturated, self-lit red dots far behind the table.
    found = 0
    for seed in range(2000, 2010):
        frame = render_frame(perception_scene(seed, 0.0), CONFIG.camera, seed=0).frame
        b, g, r = (frame.color_bgr[..., i].astype(int) for i in range(3))
        led = (r > 200) & (r - g > 60) & (b > g)  # pink-red, bright even at sunlight 0
        far = frame.depth_mm == 0
        found += int(np.count_nonzero(led & far) > 40)
    assert 3 <= found <= 9
