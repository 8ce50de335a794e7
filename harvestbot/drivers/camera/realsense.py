"""Intel RealSense D400 as a ``FrameSource`` (the paper's R200 is end of life).

pyrealsense2 is an optional extra (``pip install 'harvestbot[realsense]'``); it is imported when a
RealSense camera is started, and its absence is a clear DeviceError. The source streams colour
(BGR8) and depth (Z16) at the configured size, aligns depth to colour with ``rs.align``, reports
the colour stream's intrinsics, converts depth units to millimetres, and lets auto-exposure
settle (``SETTLE_FRAMES``) before the first frame is handed over. After a USB reset the
``StreamingCamera`` restarts it; ``start`` finds the device again by serial number.

Tested only with ``pytest --camera realsense`` on a machine with a D400 attached.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any

import numpy as np

from harvestbot.config import CameraConfig
from harvestbot.core.clock import Clock
from harvestbot.core.errors import DeviceError
from harvestbot.core.types import CameraIntrinsics
from harvestbot.drivers.camera.streaming import RawFrame, StreamingCamera

#: Frames dropped after start so auto-exposure and the depth auto-calibration settle (Intel's
#: examples skip about 30 frames, one second at 30 fps).
SETTLE_FRAMES = 30
#: Frame rate requested from the device.
FPS = 30
#: Waiting for the first frame after start: the D400 takes up to a few seconds to stream.
FIRST_FRAME_TIMEOUT_S = 5.0


def _import_rs() -> Any:
    try:
        import pyrealsense2 as rs  # optional extra, imported on use
    except ImportError:
        raise DeviceError(
            "camera", "pyrealsense2 is not installed: pip install 'harvestbot[realsense]'"
        ) from None
    return rs


class RealSenseSource:
    """A D400 camera (by serial number, or the first found) streaming aligned colour + depth."""

    def __init__(
        self,
        *,
        width: int = 640,
        height: int = 480,
        fps: int = FPS,
        serial_number: str | None = None,
        settle_frames: int = SETTLE_FRAMES,
    ) -> None:
        self.width, self.height, self.fps = width, height, fps
        self.serial_number = serial_number
        self.settle_frames = settle_frames
        self._rs: Any = None
        self._pipeline: Any = None
        self._align: Any = None
        self._depth_to_mm = 1.0

    def start(self) -> CameraIntrinsics:
        """Find the device, start both streams, settle the exposure; the colour intrinsics."""
        rs = self._rs = _import_rs()
        devices = list(rs.context().query_devices())
        serials = [d.get_info(rs.camera_info.serial_number) for d in devices]
        if not devices or (self.serial_number and self.serial_number not in serials):
            want = f" with serial {self.serial_number}" if self.serial_number else ""
            raise DeviceError("camera", f"no RealSense device{want} found (found: {serials})")
        config = rs.config()
        if self.serial_number:
            config.enable_device(self.serial_number)
        config.enable_stream(rs.stream.color, self.width, self.height, rs.format.bgr8, self.fps)
        config.enable_stream(rs.stream.depth, self.width, self.height, rs.format.z16, self.fps)
        pipeline = rs.pipeline()
        profile = pipeline.start(config)
        self._pipeline = pipeline
        device = profile.get_device()
        self._depth_to_mm = device.first_depth_sensor().get_depth_scale() * 1000.0
        for sensor in device.query_sensors():
            if sensor.supports(rs.option.enable_auto_exposure):
                sensor.set_option(rs.option.enable_auto_exposure, 1)
        self._align = rs.align(rs.stream.color)
        intr = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        for _ in range(self.settle_frames):
            pipeline.wait_for_frames(int(FIRST_FRAME_TIMEOUT_S * 1000))
        return CameraIntrinsics(
            int(intr.width), int(intr.height), float(intr.fx), float(intr.fy),
            float(intr.ppx), float(intr.ppy),
        )  # fmt: skip

    def read(self, timeout_s: float) -> RawFrame:
        """One aligned frame; RuntimeError from the SDK on timeout or device loss."""
        rs = self._rs
        frames = self._pipeline.wait_for_frames(max(1, int(timeout_s * 1000)))
        aligned = self._align.process(frames)
        color, depth = aligned.get_color_frame(), aligned.get_depth_frame()
        if not color or not depth:
            raise RuntimeError("incomplete frame set (colour or depth missing)")
        bgr = np.asanyarray(color.get_data()).copy()
        raw = np.asanyarray(depth.get_data())
        if abs(self._depth_to_mm - 1.0) < 1e-9:
            depth_mm = raw.astype(np.uint16, copy=True)
        else:
            depth_mm = np.clip(np.rint(raw * self._depth_to_mm), 0, 65535).astype(np.uint16)
        age: float | None = None
        domain = color.get_frame_timestamp_domain()
        if domain in (rs.timestamp_domain.global_time, rs.timestamp_domain.system_time):
            age = max(0.0, time.time() - color.get_timestamp() / 1000.0)
        return RawFrame(bgr, depth_mm, age)

    def stop(self) -> None:
        """Stop the pipeline (never raises)."""
        pipeline, self._pipeline = self._pipeline, None
        if pipeline is not None:
            # The device may already be gone after a USB reset.
            with contextlib.suppress(Exception):
                pipeline.stop()


async def open_realsense(config: CameraConfig, *, clock: Clock | None = None) -> StreamingCamera:
    """A started RealSense camera from ``[camera]`` (size, serial number, frame timeout)."""
    source = RealSenseSource(
        width=config.width, height=config.height, serial_number=config.serial_number
    )
    camera = StreamingCamera(source, clock=clock, frame_timeout_s=config.frame_timeout_s)
    return await camera.start()
