"""The background's culling test (``render_background.sees_in``) is conservative: whatever it
says the camera cannot see projects wholly outside the image, so skipping it changes no pixel
(the renderer's output stays the same frame for frame)."""

from __future__ import annotations

import numpy as np

from harvestbot.config import load_config
from harvestbot.sim.render_background import sees_in


def test_a_box_the_test_rejects_projects_wholly_outside_the_image():
    camera = load_config(None).camera
    intr = camera.intrinsics()
    camera_from_row = camera.extrinsic.arm_from_camera().inverse()
    sees = sees_in(camera_from_row, intr)
    rng = np.random.default_rng(7)
    rejected = 0
    for _ in range(2000):
        centre = rng.uniform([-6000.0, -500.0, -500.0], [6000.0, 3000.0, 1500.0])
        r = float(rng.uniform(2.0, 200.0))
        if sees(*centre.tolist(), r):
            continue
        rejected += 1
        pts = centre + rng.uniform(-r, r, size=(64, 3))
        cam = pts @ camera_from_row.rotation.T + camera_from_row.translation
        z = cam[:, 2]
        assert (z > 1.0).all()
        u = intr.fx * cam[:, 0] / z + intr.cx
        v = intr.fy * cam[:, 1] / z + intr.cy
        inside = (u >= -0.5) & (u < intr.width + 0.5) & (v >= -0.5) & (v < intr.height + 0.5)
        assert not inside.any(), (centre, r)
    assert rejected > 500  # most of the 12 m span round the camera is out of its view
