"""Replay folders: the writer's output reads back exactly, and every bad folder or frame is a
ConfigurationError naming the file and the frame."""

from __future__ import annotations

import asyncio
import json

import cv2
import numpy as np
import pytest
from camera_frames import INTR, synthetic_frame, write_folder

from harvestbot.core.clock import VirtualClock
from harvestbot.core.errors import ConfigurationError, DeviceError
from harvestbot.drivers.camera import ReplayCamera, ReplayFolder, ReplayWriter


def test_round_trip_is_exact(tmp_path):
    folder = write_folder(tmp_path / "rec", 3)
    replay = ReplayFolder(folder)
    assert replay.intrinsics == INTR
    assert len(replay) == 3
    assert [f.timestamp_s for f in replay.frames] == pytest.approx([0.0, 0.033, 0.066])
    for i in range(3):
        color, depth = replay.read(i)
        want = synthetic_frame(i)
        assert np.array_equal(color, want.color_bgr)
        assert np.array_equal(depth, want.depth_mm)
        assert depth.dtype == np.uint16


def test_jpeg_colour_is_accepted(tmp_path):
    folder = write_folder(tmp_path / "rec", 2, color_ext=".jpg")
    color, depth = ReplayFolder(folder).read(1)
    assert color.shape == (48, 64, 3)
    assert np.array_equal(depth, synthetic_frame(1).depth_mm)


def test_folder_without_frames_csv_pairs_by_name(tmp_path):
    folder = write_folder(tmp_path / "rec", 3)
    (folder / "frames.csv").unlink()
    replay = ReplayFolder(folder)
    assert [f.index for f in replay.frames] == [0, 1, 2]
    assert replay.frames[0].timestamp_s is None


async def test_replay_camera_plays_in_order_and_loops(tmp_path):
    cam = ReplayCamera(write_folder(tmp_path / "rec", 2))
    frames = [await cam.capture() for _ in range(3)]
    assert [int(f.color_bgr[0, 0, 2]) for f in frames] == [0, 1, 0]
    assert [f.frame_id for f in frames] == [1, 2, 3]
    await cam.close()
    with pytest.raises(DeviceError, match="camera: camera is closed"):
        await cam.capture()


async def test_replay_camera_without_loop_ends_clearly(tmp_path):
    cam = ReplayCamera(write_folder(tmp_path / "rec", 1), loop=False)
    await cam.capture()
    with pytest.raises(DeviceError, match="ended after 1 frames"):
        await cam.capture()


async def test_replay_camera_paces_on_its_clock(tmp_path):
    clock = VirtualClock()
    cam = ReplayCamera(write_folder(tmp_path / "rec", 2), clock=clock, rate_hz=10.0)
    first = await cam.capture()
    task = asyncio.create_task(cam.capture())
    await clock.advance(0.05)
    assert not task.done()
    await clock.advance(0.06)
    second = await task
    assert second.timestamp_s - first.timestamp_s == pytest.approx(0.1)


def test_writer_refuses_a_used_folder(tmp_path):
    (tmp_path / "used").mkdir()
    (tmp_path / "used" / "x").write_text("")
    with pytest.raises(ConfigurationError, match="not an empty folder"):
        ReplayWriter(tmp_path / "used")


def test_writer_refuses_changing_intrinsics(tmp_path):
    w = ReplayWriter(tmp_path / "rec")
    w.write(synthetic_frame(0))
    with pytest.raises(ConfigurationError, match="intrinsics changed"):
        w.write(synthetic_frame(1, INTR.scaled(32, 24)))
    w.close()


def _bad(tmp_path, mutate):
    folder = write_folder(tmp_path / "rec", 3)
    mutate(folder)
    return folder


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda f: (f / "intrinsics.json").unlink(), r"intrinsics\.json: missing"),
        (lambda f: (f / "intrinsics.json").write_text("{"), "not valid JSON"),
        (
            lambda f: (f / "intrinsics.json").write_text(json.dumps({"width": 64, "height": 48})),
            "intrinsics.json: fx: missing",
        ),
        (
            lambda f: (f / "intrinsics.json").write_text(
                json.dumps({"width": 64, "height": 48, "fx": "a", "fy": 1, "cx": 1, "cy": 1})
            ),
            "fx: expected a number",
        ),
        (
            lambda f: (f / "intrinsics.json").write_text(
                json.dumps({"width": 64, "height": 48, "fx": 1, "fy": 1, "cx": 99, "cy": 1})
            ),
            "principal point",
        ),
        (
            lambda f: (f / "frames.csv").write_text("a,b\n"),
            r"frames\.csv: row 1: expected the header",
        ),
        (
            lambda f: (f / "000001_depth.png").unlink(),
            r"row 3 \(frame 1\): 000001_depth.png is missing",
        ),
        (
            lambda f: (f / "frames.csv").write_text("index,timestamp_s,color,depth\nx,0,a,b\n"),
            "row 2: index must be an integer",
        ),
    ],
)
def test_bad_folders(tmp_path, mutate, match):
    with pytest.raises(ConfigurationError, match=match):
        ReplayFolder(_bad(tmp_path, mutate))


def test_missing_folder(tmp_path):
    with pytest.raises(ConfigurationError, match="does not exist"):
        ReplayFolder(tmp_path / "nope")


def test_empty_folder_says_what_it_expects(tmp_path):
    folder = write_folder(tmp_path / "rec", 1)
    for p in folder.iterdir():
        if p.name != "intrinsics.json":
            p.unlink()
    with pytest.raises(ConfigurationError, match=r"no frames: expected NNNNNN_color\.png"):
        ReplayFolder(folder)


def test_colour_without_depth_by_name(tmp_path):
    folder = write_folder(tmp_path / "rec", 2)
    (folder / "frames.csv").unlink()
    (folder / "000001_depth.png").unlink()
    with pytest.raises(ConfigurationError, match=r"frame 1: colour image 000001_color.png has no"):
        ReplayFolder(folder)


@pytest.mark.parametrize(
    ("name", "image", "match"),
    [
        (
            "000002_depth.png",
            np.zeros((48, 64), np.uint8),
            "16-bit single-channel PNG in mm, got uint8",
        ),
        ("000002_depth.png", np.zeros((48, 64, 3), np.uint16), "got uint16 with 3 channels"),
        (
            "000002_depth.png",
            np.zeros((24, 32), np.uint16),
            "depth image is 32x24, intrinsics.json says 64x48",
        ),
        ("000002_color.png", np.zeros((48, 64), np.uint8), "colour must be 8-bit with 3 channels"),
        ("000002_color.png", np.zeros((40, 64, 3), np.uint8), "colour image is 64x40"),
    ],
)
def test_bad_frames_name_the_file_and_frame(tmp_path, name, image, match):
    folder = write_folder(tmp_path / "rec", 3)
    cv2.imwrite(str(folder / name), image)
    replay = ReplayFolder(folder)
    replay.read(1)  # the good frames still play
    with pytest.raises(ConfigurationError, match=match) as e:
        replay.read(2)
    assert name in str(e.value)
    assert "frame 2" in str(e.value)


def test_unreadable_image(tmp_path):
    folder = write_folder(tmp_path / "rec", 1)
    (folder / "000000_color.png").write_bytes(b"not a png")
    with pytest.raises(ConfigurationError, match="cannot read the colour image"):
        ReplayFolder(folder).read(0)
