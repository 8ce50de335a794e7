"""SimCamera: frames at the camera rate on the injected clock, fault injection, close."""

from __future__ import annotations

import asyncio

import pytest

from harvestbot.config import load_config
from harvestbot.core.clock import VirtualClock
from harvestbot.core.errors import DeviceError, DeviceTimeout
from harvestbot.devices import Camera
from harvestbot.sim.render_eval import perception_scene
from harvestbot.sim.sim_camera import RenderInputs, SimCamera

CONFIG = load_config(None)
SCENE = perception_scene(5, 150.0, clusters=3)


def _camera(clock: VirtualClock) -> SimCamera:
    return SimCamera(lambda: RenderInputs(SCENE), CONFIG.camera, clock, seed=1)


async def _capture(camera: SimCamera, clock: VirtualClock, advance_s: float):
    task = asyncio.create_task(camera.capture())
    while not task.done():
        await clock.advance(advance_s)
        await asyncio.sleep(0.001)
    return await task


async def test_implements_the_camera_protocol_and_captures_fresh_frames():
    clock = VirtualClock(start=10.0)
    cam = _camera(clock)
    assert isinstance(cam, Camera)
    assert cam.intrinsics.width == 640
    f1 = await _capture(cam, clock, 0.01)
    f2 = await _capture(cam, clock, 0.01)
    assert f1.timestamp_s > 10.0 and f2.timestamp_s > f1.timestamp_s
    assert f2.frame_id == f1.frame_id + 1
    assert cam.last_rendered is not None and cam.last_rendered.frame is f2
    await cam.close()


async def test_dropped_frames_delay_the_next_one():
    clock = VirtualClock()
    cam = _camera(clock)
    first = await _capture(cam, clock, 0.01)
    cam.drop_frames(3)
    start = clock.now()
    later = await _capture(cam, clock, 0.01)
    # The next exposure after ``start`` and three more are lost: the fourth one arrives.
    assert 3 / 30 < later.timestamp_s - start <= 4 / 30 + 0.01 + 1e-9  # one advance step
    assert later.frame_id == first.frame_id + 1
    await cam.close()


async def test_stalled_camera_times_out_on_the_clock():
    clock = VirtualClock()
    cam = _camera(clock)
    cam.stalled = True
    with pytest.raises(DeviceTimeout):
        await _capture(cam, clock, 0.1)
    assert clock.now() == pytest.approx(CONFIG.camera.frame_timeout_s, abs=0.11)
    await cam.close()


async def test_capture_after_close_fails():
    clock = VirtualClock()
    cam = _camera(clock)
    await cam.close()
    with pytest.raises(DeviceError):
        await cam.capture()
