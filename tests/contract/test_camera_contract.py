"""The Camera contract: one suite over every implementation of ``devices.Camera``.

- ``replay``: ReplayCamera on a recorded folder;
- ``streaming``: StreamingCamera (the live capture task + one-slot queue) on a folder source;
- ``sim``: the simulated camera, when ``harvestbot.sim.sim_camera`` exists;
- ``realsense``: a D400, only with ``pytest --camera realsense``.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from harvestbot.core.clock import SystemClock
from harvestbot.core.errors import DeviceError
from harvestbot.core.types import CameraIntrinsics, RgbdFrame
from harvestbot.devices import Camera
from harvestbot.drivers.camera import FolderSource, ReplayCamera, ReplayWriter, StreamingCamera


def write_folder(folder: Path, n: int) -> Path:
    """A replay folder of ``n`` small synthetic frames (colour ramp, depth plane with a hole)."""
    intr = CameraIntrinsics(64, 48, 46.2, 46.2, 32.0, 24.0)
    writer = ReplayWriter(folder)
    for i in range(n):
        color = np.zeros((48, 64, 3), np.uint8)
        color[:, :, 2] = 40 * i
        depth = np.full((48, 64), 800 + i, np.uint16)
        depth[:4, :4] = 0
        writer.write(RgbdFrame(color, depth, intr, 0.033 * i, i))
    writer.close()
    return folder


HAVE_SIM = importlib.util.find_spec("harvestbot.sim.sim_camera") is not None
FRAMES = 4

IMPLEMENTATIONS = [
    "replay",
    "streaming",
    pytest.param(
        "sim", marks=pytest.mark.skipif(not HAVE_SIM, reason="harvestbot.sim.sim_camera not there")
    ),
    pytest.param("realsense", marks=pytest.mark.hardware),
]


async def _sim_camera(clock):
    from harvestbot.cli.hw_camera import make_sim_camera
    from harvestbot.config import CameraConfig, RobotConfig

    # A quarter-size image keeps the renderer quick; the camera logic is the same.
    small = CameraConfig(width=160, height=120, fx=115.5, fy=115.5, cx=80.0, cy=60.0)
    return await make_sim_camera(RobotConfig(), scene=None, seed=1, clock=clock, camera=small)


@pytest.fixture(params=IMPLEMENTATIONS)
async def rig(request, tmp_path):
    """(camera, the clock its timestamps are on)."""
    kind = request.param
    clock = SystemClock()
    if kind == "replay":
        cam = ReplayCamera(write_folder(tmp_path / "rec", FRAMES), clock=clock)
    elif kind == "streaming":
        source = FolderSource(write_folder(tmp_path / "rec", FRAMES))
        cam = await StreamingCamera(source, clock=clock).start()
    elif kind == "sim":
        cam = await _sim_camera(clock)
    else:
        if request.config.getoption("--camera") != "realsense":
            pytest.skip("needs --camera realsense")
        from harvestbot.config import CameraConfig
        from harvestbot.drivers.camera.realsense import open_realsense

        cam = await open_realsense(CameraConfig(), clock=clock)
    try:
        yield cam, clock
    finally:
        await cam.close()


@pytest.fixture
def camera(rig):
    return rig[0]


async def test_is_a_camera(camera):
    assert isinstance(camera, Camera)


async def test_frames_match_the_intrinsics(camera):
    intr = camera.intrinsics
    frame = await camera.capture()
    assert isinstance(frame, RgbdFrame)
    assert frame.intrinsics == intr
    assert frame.color_bgr.shape == (intr.height, intr.width, 3)
    assert frame.color_bgr.dtype == np.uint8
    assert frame.depth_mm.shape == (intr.height, intr.width)
    assert frame.depth_mm.dtype == np.uint16
    assert 0 <= intr.cx < intr.width and 0 <= intr.cy < intr.height


async def test_frames_are_new_and_in_order(rig):
    camera, clock = rig
    last_id, last_t = None, None
    for _ in range(FRAMES + 2):  # past the end of a replay: it loops
        t0 = clock.now()
        frame = await camera.capture()
        assert frame.timestamp_s >= t0, "capture returned a frame older than the call"
        if last_id is not None:
            assert frame.frame_id > last_id
            assert frame.timestamp_s >= last_t
        last_id, last_t = frame.frame_id, frame.timestamp_s


async def test_has_depth(camera):
    frame = await camera.capture()
    assert np.count_nonzero(frame.depth_mm) > 0


async def test_closed_camera_refuses_to_capture(camera):
    await camera.close()
    await camera.close()
    with pytest.raises(DeviceError, match="camera"):
        await camera.capture()
