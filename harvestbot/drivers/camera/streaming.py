"""A live camera: a blocking frame source (the RealSense SDK, or a folder played at a frame rate)
read by its own capture task, frames handed over through a ``LatestFrameSlot``.

The capture task ``camera-capture`` runs the source's blocking loop in a worker thread: it starts
the source (which settles the exposure before the first frame), reads frames and puts each into
the slot from the event loop. When the source fails (USB reset, cable pulled, frame timeout) it
stops it, waits ``RECONNECT_INTERVAL_S`` and starts it again until it comes back or the camera is
closed; meanwhile ``capture`` raises DeviceTimeout after the frame timeout, naming the camera.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from harvestbot.core.clock import Clock, SystemClock
from harvestbot.core.errors import DeviceError, HarvestbotError
from harvestbot.core.types import CameraIntrinsics, RgbdFrame
from harvestbot.drivers.camera.slot import LatestFrameSlot

log = logging.getLogger(__name__)

#: Between attempts to restart a failed source: a D400 re-enumerates within about 2-5 s after a
#: USB reset; retrying every half second finds it soon after it is back.
RECONNECT_INTERVAL_S = 0.5
#: One blocking read waits at most this long, so closing the camera never waits longer.
READ_TIMEOUT_S = 1.0
#: Joining the capture thread on close: one read plus the source's stop.
CLOSE_TIMEOUT_S = 5.0


@dataclass(frozen=True, slots=True)
class RawFrame:
    """What a source delivers: colour, aligned depth in mm, and how long ago it was exposed."""

    color_bgr: npt.NDArray[np.uint8]
    depth_mm: npt.NDArray[np.uint16]
    age_s: float | None = None  # None: unknown, stamp on arrival


class FrameSource(Protocol):
    """A blocking RGB-D device API (all calls run in the capture thread)."""

    def start(self) -> CameraIntrinsics:
        """Open the device and start streaming; returns the colour intrinsics after the exposure
        has settled. Raises on failure."""
        ...

    def read(self, timeout_s: float) -> RawFrame:
        """The next frame; raises on timeout or device loss."""
        ...

    def stop(self) -> None:
        """Stop streaming and release the device (never raises)."""
        ...


@dataclass
class CaptureStats:
    """What the capture task has done."""

    frames: int = 0
    errors: int = 0
    reconnects: int = 0
    last_error: str | None = None


class StreamingCamera:
    """``devices.Camera`` over a ``FrameSource``; ``await StreamingCamera(...).start()``."""

    def __init__(
        self,
        source: FrameSource,
        *,
        clock: Clock | None = None,
        frame_timeout_s: float = 2.0,
        device: str = "camera",
        reconnect_interval_s: float = RECONNECT_INTERVAL_S,
    ) -> None:
        self.source = source
        self.clock: Clock = clock or SystemClock()
        self.frame_timeout_s = frame_timeout_s
        self.device = device
        self.reconnect_interval_s = reconnect_interval_s
        self.slot = LatestFrameSlot(device)
        self.stats = CaptureStats()
        self._intrinsics: CameraIntrinsics | None = None
        self._stop = threading.Event()
        self._task: asyncio.Task[None] | None = None
        self._frame_id = 0

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Colour intrinsics reported by the device."""
        if self._intrinsics is None:
            raise DeviceError(self.device, "camera not started")
        return self._intrinsics

    async def start(self) -> StreamingCamera:
        """Start the device (DeviceError if that fails) and the capture task."""
        try:
            self._intrinsics = await asyncio.to_thread(self.source.start)
        except HarvestbotError:
            raise
        except Exception as e:
            await asyncio.to_thread(self.source.stop)
            raise DeviceError(self.device, f"cannot start: {e}") from None
        loop = asyncio.get_running_loop()
        self._task = loop.create_task(
            asyncio.to_thread(self._capture_loop, loop), name=f"{self.device}-capture"
        )
        return self

    def _capture_loop(self, loop: asyncio.AbstractEventLoop) -> None:
        """The blocking side (capture thread): read, hand over, restart on failure."""
        running = True
        while not self._stop.is_set():
            if not running:
                if self._stop.wait(self.reconnect_interval_s):
                    break
                try:
                    self._intrinsics = self.source.start()
                except Exception as e:
                    self.stats.last_error = str(e)
                    self.source.stop()
                    continue
                running = True
                self.stats.reconnects += 1
                log.warning("%s: back after %s", self.device, self.stats.last_error)
            try:
                raw = self.source.read(READ_TIMEOUT_S)
            except Exception as e:
                self.stats.errors += 1
                self.stats.last_error = str(e)
                log.warning("%s: capture failed (%s); restarting", self.device, e)
                self.source.stop()
                running = False
                continue
            now = self.clock.now()
            stamp = now if raw.age_s is None else now - max(0.0, raw.age_s)
            self._frame_id += 1
            self.stats.frames += 1
            intr = self._intrinsics
            assert intr is not None
            frame = RgbdFrame(raw.color_bgr, raw.depth_mm, intr, stamp, self._frame_id)
            with contextlib.suppress(RuntimeError):  # loop closed during shutdown
                loop.call_soon_threadsafe(self.slot.put, frame)
        self.source.stop()

    async def capture(self) -> RgbdFrame:
        """The first frame exposed after this call; DeviceTimeout after the frame timeout."""
        if self._task is None or self._stop.is_set():
            raise DeviceError(
                self.device, "camera is closed" if self._stop.is_set() else "not started"
            )
        if self._task.done():
            exc = self._task.exception()
            raise DeviceError(self.device, f"capture task ended: {exc}")
        t0 = self.clock.now()
        try:
            return await self.slot.get_after(t0, self.frame_timeout_s)
        except DeviceError as e:
            why = f" (last error: {self.stats.last_error})" if self.stats.last_error else ""
            raise type(e)(self.device, e.reason + why) from None

    async def close(self) -> None:
        """Stop the capture thread and the device (idempotent)."""
        self._stop.set()
        task, self._task = self._task, None
        if task is not None:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(asyncio.shield(task), CLOSE_TIMEOUT_S)
