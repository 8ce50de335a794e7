"""The live-camera machinery: the one-slot hand-over drops stale frames, capture never returns a
frame older than the call, and a failing source (a USB reset) is restarted."""

from __future__ import annotations

import asyncio
import time

import pytest
from camera_frames import INTR, synthetic_frame, write_folder

from harvestbot.core.errors import DeviceError, DeviceTimeout
from harvestbot.drivers.camera import FolderSource, LatestFrameSlot, StreamingCamera
from harvestbot.drivers.camera.realsense import RealSenseSource

FPS = 200.0  # fast frames keep the tests short


async def test_slot_keeps_only_the_newest_and_counts_drops():
    slot = LatestFrameSlot()
    for i in range(3):
        slot.put(synthetic_frame(i))
    frame = await slot.get_after(0.0, 0.1)
    assert frame.frame_id == 2
    assert slot.dropped == 2
    # A frame taken once is not "dropped" when replaced.
    slot.put(synthetic_frame(3))
    assert slot.dropped == 2


async def test_slot_waits_for_a_frame_newer_than_asked():
    slot = LatestFrameSlot()
    slot.put(synthetic_frame(1))  # timestamp 0.033
    waiter = asyncio.create_task(slot.get_after(0.05, 1.0))
    await asyncio.sleep(0)
    assert not waiter.done()
    slot.put(synthetic_frame(2))  # timestamp 0.066
    assert (await waiter).frame_id == 2


async def test_slot_times_out_naming_the_camera():
    slot = LatestFrameSlot("camera")
    with pytest.raises(DeviceTimeout, match=r"camera: no new frame within 0\.05 s"):
        await slot.get_after(0.0, 0.05)


async def test_capture_is_never_older_than_the_call(tmp_path):
    cam = await StreamingCamera(FolderSource(write_folder(tmp_path / "r", 3), fps=FPS)).start()
    try:
        assert cam.intrinsics == INTR
        for _ in range(5):
            t0 = cam.clock.now()
            frame = await cam.capture()
            assert frame.timestamp_s >= t0
        await asyncio.sleep(0.2)  # nobody takes frames: they go stale and are dropped
        assert cam.slot.dropped > 0
        ids = [(await cam.capture()).frame_id for _ in range(3)]
        assert ids == sorted(set(ids))
    finally:
        await cam.close()


class FlakySource(FolderSource):
    """A folder source whose device "resets": reads fail ``read_failures`` times, then the
    restart fails ``start_failures`` times."""

    def __init__(self, folder, *, read_failures=1, start_failures=1, fail_after=3):
        super().__init__(folder, fps=FPS)
        self.read_failures, self.start_failures, self.fail_after = (
            read_failures,
            start_failures,
            fail_after,
        )
        self.reads = 0

    def start(self):
        if self.starts >= 1 and self.start_failures > 0:
            self.start_failures -= 1
            self.starts += 1
            raise RuntimeError("No device connected")
        return super().start()

    def read(self, timeout_s):
        self.reads += 1
        if self.reads > self.fail_after and self.read_failures > 0:
            self.read_failures -= 1
            raise RuntimeError("Frame didn't arrive within 1000")
        return super().read(timeout_s)


async def test_reconnects_after_a_usb_reset(tmp_path):
    source = FlakySource(write_folder(tmp_path / "r", 2))
    cam = StreamingCamera(source, reconnect_interval_s=0.02)
    await cam.start()
    try:
        t0 = time.monotonic()
        while cam.stats.reconnects == 0:
            await cam.capture()
            assert time.monotonic() - t0 < 2.0, "never reconnected"
        assert cam.stats.errors == 1
        assert source.starts == 3  # first start, one failed restart, one good restart
        frame = await cam.capture()
        assert frame.frame_id > 3
    finally:
        await cam.close()


async def test_dead_source_gives_a_clear_timeout(tmp_path):
    source = FlakySource(
        write_folder(tmp_path / "r", 2), read_failures=1, start_failures=10**6, fail_after=0
    )
    cam = await StreamingCamera(source, frame_timeout_s=0.1, reconnect_interval_s=0.01).start()
    try:
        with pytest.raises(
            DeviceTimeout, match=r"camera: no new frame within 0\.1 s \(last error: "
        ):
            await cam.capture()
    finally:
        await cam.close()
    with pytest.raises(DeviceError, match="closed"):
        await cam.capture()


async def test_source_that_cannot_start(tmp_path):
    class Broken(FolderSource):
        def start(self):
            raise RuntimeError("USB error")

    with pytest.raises(DeviceError, match="camera: cannot start: USB error"):
        await StreamingCamera(Broken(write_folder(tmp_path / "r", 1))).start()


def test_realsense_without_the_sdk_is_a_clear_error():
    try:
        import pyrealsense2  # noqa: F401
    except ImportError:
        with pytest.raises(DeviceError, match="pyrealsense2 is not installed"):
            RealSenseSource().start()
    else:
        pytest.skip("pyrealsense2 is installed here")
