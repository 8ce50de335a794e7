"""What the console shows: panel text from a snapshot, the annotated image, the 3D scene."""

from __future__ import annotations

import dataclasses

import numpy as np

from harvestbot.state import Event, EventLevel, FrameView, RunState
from web import panels
from web.fake_link import FakeRobotLink
from web.scene3d import ZONE_BAD_RGB, ZONE_OK_RGB


def _snapshot(**changes):
    return dataclasses.replace(FakeRobotLink(clock=lambda: 0.0).snapshot(), **changes)


def test_state_badge_names_the_state_and_escapes_messages():
    html = panels.state_html(_snapshot(run_state=RunState.ESTOPPED, message="<b>x</b> & y"))
    assert 'data-state="estopped"' in html and "RUN: ESTOPPED" in html
    assert "&lt;b&gt;x&lt;/b&gt; &amp; y" in html


def test_counters_and_devices_show_the_numbers():
    snap = _snapshot(devices={"gripper1": "faulted: no reply", "camera": "normal"})
    c = dataclasses.replace(snap.counters, picked=17, targets=20, first_attempt_rate=0.75)
    html = panels.counters_html(dataclasses.replace(snap, counters=c))
    assert '<b id="hb-picked">17</b> of 20' in html and "75 %" in html
    dev = panels.devices_html(dataclasses.replace(snap, rail_violation=True))
    assert "faulted: no reply" in dev and "VIOLATION" in dev


def test_event_log_is_newest_first_and_escaped():
    events = (
        Event(1.0, EventLevel.INFO, "arm1", "first"),
        Event(2.0, EventLevel.ERROR, "gripper_2", "<b>x</b> & y"),
    )
    html = panels.events_html(_snapshot(events=events))
    assert "&lt;b&gt;x&lt;/b&gt; &amp; y" in html and "<b>x</b>" not in html
    assert html.index("gripper 2") < html.index("first")  # newest first


def test_cycle_series_are_aligned_per_arm_on_run_time_in_minutes():
    t, a1, a2 = panels.cycle_series(
        _snapshot(
            cycle_times=((70.0, 1, 5.0), (130.0, 2, 6.0), (190.0, 1, 4.0)), run_started_s=10.0
        )
    )
    assert t.tolist() == [1.0, 2.0, 3.0]
    assert a1.tolist() == [5.0, 5.0, 4.0] and a2.tolist() == [0.0, 6.0, 6.0]


def test_detections_are_drawn_scaled_on_the_image():
    """Boxes are core.Detection.bbox_px corners (x0, y0, x1, y1) in original pixels."""
    img = np.zeros((100, 100, 3), np.uint8)
    frame = FrameView(
        frame_id=1, time_s=0.0, image_bgr=img, scale=0.5, detections=(((40, 40, 120, 120), 0.9),),
        points_mm=np.zeros((0, 3), np.float32), colors_rgb=np.zeros((0, 3), np.uint8),
    )  # fmt: skip
    out = panels.annotate(frame, width_px=100)
    assert out.shape == (100, 100, 3)
    assert out[19:23, 40:50].any() and out[55:65, 19:23].any()  # box edges, scaled
    assert not out[40, 40].any()  # inside the box stays untouched
    assert not img.any()  # the link's frame is not modified


def test_detection_labels_do_not_overlap_and_images_are_drawn_wide():
    """Three detections side by side: their labels are stacked apart, the image is 640 px."""
    img = np.zeros((120, 160, 3), np.uint8)
    dets = tuple(((20 + 4 * i, 60, 40 + 4 * i, 80), 0.9) for i in range(3))
    frame = FrameView(
        frame_id=1, time_s=0.0, image_bgr=img, scale=1.0, detections=dets,
        points_mm=np.zeros((0, 3), np.float32), colors_rgb=np.zeros((0, 3), np.uint8),
    )  # fmt: skip
    out = panels.annotate(frame)
    assert out.shape == (480, 640, 3)
    placed: list[tuple[int, int, int, int]] = []
    for (x0, y0, _x1, y1), _ in dets:
        spot = panels._free_spot(placed, x0 * 4, y0 * 4 - 20, y1 * 4 + 2, 60, 18, 640, 480)
        assert not any(panels._overlap(spot, p) for p in placed)
        placed.append(spot)
    assert len({p[1] for p in placed}) == 3  # three different rows of labels


def test_render_of_a_snapshot_moves_arms_and_colours_the_rail_zone(make_console, link):
    console = make_console(token=None)
    scene3d = console._scene3d
    snap = link.snapshot()
    moved = dataclasses.replace(
        snap,
        time_s=snap.time_s + 1.0,
        arms=(dataclasses.replace(snap.arms[0], position_mm=(100.0, 200.0, 300.0)), snap.arms[1]),
        rail_violation=True,
    )
    scene3d.draw_snapshot(moved)
    assert np.allclose(scene3d.arm_part_m(1, "gripper"), (0.1, 0.2, 0.3 - 0.045))
    assert tuple(scene3d._zone.batched_colors[0]) == ZONE_BAD_RGB
    scene3d.draw_snapshot(dataclasses.replace(moved, rail_violation=False))
    assert tuple(scene3d._zone.batched_colors[0]) == ZONE_OK_RGB
    # The slow parts are redrawn only when the scene version changes.
    assert not scene3d.draw_scene(link.scene())


def test_a_finished_target_leaves_no_blocks_behind(make_console, link):
    from harvestbot.state import TargetState, TargetView

    console = make_console(token=None)
    scene3d = console._scene3d
    snap = link.snapshot()
    target = TargetView(
        key="b1", arm=snap.arms[0].arm, position_mm=(300.0, 350.0, 300.0), diameter_mm=30.0,
        state=TargetState.ACTIVE, blocks_top=(True,) * 6, blocks_bottom=(False,) * 6,
        path_mm=((300.0, 200.0, 200.0), (300.0, 350.0, 295.0)),
    )  # fmt: skip
    arm = dataclasses.replace(snap.arms[0], target_key="b1")
    scene3d.draw_snapshot(dataclasses.replace(snap, arms=(arm, snap.arms[1]), targets=(target,)))
    assert len(scene3d._target_nodes[1]) == 13  # twelve blocks and the path
    scene3d.draw_snapshot(snap)  # the arm has no target any more
    assert scene3d._target_nodes.get(1, []) == []


def test_a_device_that_rode_out_incidents_is_green_and_one_still_limping_amber():
    devices = {
        "camera": "normal (1 incident this run)",
        "gripper1": "normal (2 incidents this run; now: firmware reset x1)",
    }
    dev = panels.devices_html(_snapshot(devices=devices))
    camera, gripper = dev.split("<tr>")[1:3]
    assert "#16a34a" in camera and "1 incident this run" in camera
    assert "#d97706" in gripper and "now: firmware reset x1" in gripper
