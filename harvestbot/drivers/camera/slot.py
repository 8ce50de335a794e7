"""The one-slot hand-over between a camera's capture task and its consumers.

The producer overwrites the slot with every new frame (a frame nobody took is stale and is
dropped, counted); a consumer asks for the first frame taken at or after a given time, so it never
gets a frame older than its request.
"""

from __future__ import annotations

import asyncio

from harvestbot.core.errors import DeviceTimeout
from harvestbot.core.types import RgbdFrame


class LatestFrameSlot:
    """Holds the newest frame. ``put`` never blocks; ``get_after`` waits (bounded)."""

    def __init__(self, device: str = "camera") -> None:
        self.device = device
        self._frame: RgbdFrame | None = None
        self._taken = True
        self._changed = asyncio.Event()
        self.dropped = 0
        self.delivered = 0

    @property
    def latest(self) -> RgbdFrame | None:
        """The frame in the slot (None before the first)."""
        return self._frame

    def put(self, frame: RgbdFrame) -> None:
        """Replace the frame; the one it replaces is dropped if nobody took it. Call from the loop
        (a capture thread uses ``loop.call_soon_threadsafe(slot.put, frame)``)."""
        if not self._taken:
            self.dropped += 1
        self._frame = frame
        self._taken = False
        self._changed.set()
        self._changed = asyncio.Event()

    async def get_after(self, t_s: float, timeout_s: float) -> RgbdFrame:
        """The newest frame with ``timestamp_s >= t_s``; DeviceTimeout after ``timeout_s``."""

        async def wait() -> RgbdFrame:
            while True:
                frame = self._frame
                if frame is not None and frame.timestamp_s >= t_s:
                    self._taken = True
                    self.delivered += 1
                    return frame
                await self._changed.wait()

        try:
            return await asyncio.wait_for(wait(), timeout_s)
        except TimeoutError:
            raise DeviceTimeout(self.device, f"no new frame within {timeout_s:g} s") from None
