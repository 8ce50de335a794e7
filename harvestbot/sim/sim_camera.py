"""A simulated RGB-D camera implementing ``harvestbot.devices.Camera`` with the renderer.

It exposes frames at a fixed rate on the injected Clock (30 fps like the R200's colour stream):
``capture()`` waits for the next exposure after the call started (never a stale frame), asks the
``source`` callable for the current world state and renders it in a worker thread so the event
loop keeps running. Fault injection for the Camera contract suite:

- ``drop_frames(n)``: the next ``n`` exposures are lost (capture waits for the one after);
- ``stalled = True``: no frames at all; ``capture()`` raises ``DeviceTimeout`` after the camera's
  ``frame_timeout_s``;
- after ``close()`` every ``capture()`` raises ``DeviceError``.

What it does not model: exposure time, USB bandwidth, frames arriving out of order.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass

from harvestbot.config.models import CameraConfig, LightModelConfig
from harvestbot.core.clock import Clock
from harvestbot.core.errors import DeviceError, DeviceTimeout
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import CameraIntrinsics, RgbdFrame
from harvestbot.sim.render import Box, RenderedFrame, render_frame
from harvestbot.sim.scene import Scene

#: The R200's colour stream runs at 30 frames per second.
DEFAULT_FPS = 30.0
DEVICE = "camera"


@dataclass(frozen=True, slots=True)
class RenderInputs:
    """What the world looks like now: the scene, the base offset along the row, berries the
    physics moved (row frame), picked berries, and boxes of the arms (arm frame)."""

    scene: Scene
    base_x_mm: float = 0.0
    berry_positions: Mapping[str, Vec3] | None = None
    hidden: Collection[str] = ()
    occluders: Sequence[Box] = ()


class SimCamera:
    """The simulated camera (see the module docstring)."""

    def __init__(
        self,
        source: Callable[[], RenderInputs],
        camera: CameraConfig,
        clock: Clock,
        seed: int = 0,
        *,
        fps: float = DEFAULT_FPS,
        light: LightModelConfig | None = None,
    ) -> None:
        if fps <= 0:
            raise ValueError("fps must be positive")
        self._source = source
        self._camera = camera
        self._clock = clock
        self._seed = seed
        self._fps = fps
        self._light = light
        self._frame_id = 0
        self._dropping = 0
        self._closed = False
        #: Fault injection: while True no frame is ever delivered.
        self.stalled = False
        #: The last rendered frame with its ground truth (for tests and evaluation).
        self.last_rendered: RenderedFrame | None = None

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Intrinsics of the colour image (depth is aligned to it)."""
        return self._camera.intrinsics()

    def drop_frames(self, count: int) -> None:
        """Fault injection: lose the next ``count`` exposures."""
        self._dropping += max(0, int(count))

    async def capture(self) -> RgbdFrame:
        """The first frame exposed after this call started.

        Raises DeviceTimeout when none arrives within ``camera.frame_timeout_s`` (stalled, or
        too many frames dropped) and DeviceError once the camera is closed.
        """
        if self._closed:
            raise DeviceError(DEVICE, "capture after close")
        start = self._clock.now()
        deadline = start + self._camera.frame_timeout_s
        k = math.floor(start * self._fps) + 1
        while True:
            exposure = k / self._fps
            if exposure > deadline:
                await self._clock.sleep(deadline - self._clock.now())
                raise DeviceTimeout(DEVICE, f"no frame within {self._camera.frame_timeout_s:g} s")
            await self._clock.sleep(exposure - self._clock.now())
            if self._closed:
                raise DeviceError(DEVICE, "closed while waiting for a frame")
            if self.stalled:
                k += 1
                continue
            if self._dropping > 0:
                self._dropping -= 1
                k += 1
                continue
            break
        inputs = self._source()
        self._frame_id += 1
        async with self._clock.busy():  # a virtual clock must not jump while we render
            rendered = await asyncio.to_thread(
                render_frame,
                inputs.scene,
                self._camera,
                base_x_mm=inputs.base_x_mm,
                seed=self._seed,
                frame_id=self._frame_id,
                timestamp_s=exposure,
                berry_positions=inputs.berry_positions,
                hidden=inputs.hidden,
                occluders=inputs.occluders,
                light=self._light,
            )
        self.last_rendered = rendered
        return rendered.frame

    async def close(self) -> None:
        """Stop delivering frames."""
        self._closed = True
