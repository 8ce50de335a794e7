"""The RobotLink the console uses: snapshots, scene and frames refreshed by a task in the
controller's loop, commands handed over with ``call_soon_threadsafe`` (viser calls from its own
threads; docs/console.md). Observers only ever see frozen objects."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Protocol

import cv2
import numpy as np

from harvestbot.control.coordinator import Coordinator
from harvestbot.core.clock import Clock, achieved_speed
from harvestbot.navigation.model import TopoMap
from harvestbot.state import (
    BerryView,
    BoxView,
    Command,
    FrameView,
    MapView,
    PlantView,
    SceneView,
    Snapshot,
    TargetState,
)

#: Snapshots are refreshed at the arms' status rate.
SNAPSHOT_PERIOD_S = 0.025
#: The scene (plants, berries, the base offset) is looked at this often (real seconds: a sped-up
#: simulation must not cost the browser more); a new SceneView (a new version) is made only when
#: something in it changed.
SCENE_PERIOD_S = 0.2
#: Camera image scale for the console and the point-cloud decimation (every n-th pixel).
FRAME_SCALE = 0.5
CLOUD_STRIDE = 8


class RowSource(Protocol):
    """The row as the simulator shows it (``harvestbot.sim.scene_view.RowView``)."""

    @property
    def boxes(self) -> tuple[BoxView, ...]: ...
    @property
    def plants(self) -> tuple[PlantView, ...]: ...
    @property
    def berries(self) -> tuple[BerryView, ...]: ...
    @property
    def base_offset_mm(self) -> float: ...


SceneSource = Callable[[], RowSource]


def map_view(tmap: TopoMap) -> MapView:
    """The map as the console draws it."""
    return MapView(
        tuple((n.name, n.x_m, n.y_m, n.kind.value) for n in tmap.nodes()),
        tuple((e.source, e.target, e.action.value) for e in tmap.edges()),
        tuple((r.row_id, r.start, r.end) for r in tmap.rows.values()),
    )


class ControllerLink:
    """RobotLink over a running Coordinator (see the module docstring)."""

    def __init__(
        self,
        coordinator: Coordinator,
        clock: Clock,
        tmap: TopoMap,
        scene_source: SceneSource | None = None,
    ) -> None:
        self.coordinator = coordinator
        self.clock = clock
        self._map = map_view(tmap)
        self._scene_source = scene_source
        self._loop: asyncio.AbstractEventLoop | None = None
        self._snapshot: Snapshot = coordinator.snapshot()
        self._scene = SceneView(0, (), (), self._map)
        self._frame: FrameView | None = None
        self._frame_id: int | None = None

    # RobotLink ----------------------------------------------------------------------------------

    def snapshot(self) -> Snapshot:
        """The newest snapshot."""
        return self._snapshot

    def scene(self) -> SceneView:
        """The newest scene view."""
        return self._scene

    def frame(self) -> FrameView | None:
        """The newest camera frame with its detections."""
        return self._frame

    def send(self, command: Command) -> None:
        """Hand a command to the controller's loop (safe from any thread): an emergency stop
        starts at once there, anything else is queued."""
        if self._loop is None:
            raise RuntimeError("the link is not running")
        self._loop.call_soon_threadsafe(self.coordinator.submit, command)

    # The refresh task ---------------------------------------------------------------------------

    async def run(self) -> None:
        """Refresh snapshot, scene and frame until cancelled."""
        self._loop = asyncio.get_running_loop()
        next_scene = 0.0
        while True:
            self._snapshot = dataclasses.replace(
                self.coordinator.snapshot(), speed=achieved_speed(self.clock, recent=True)
            )
            now = time.monotonic()
            if now >= next_scene:
                self._refresh_scene()
                next_scene = now + SCENE_PERIOD_S
            self._refresh_frame()
            await self.clock.sleep(SNAPSHOT_PERIOD_S)

    def _refresh_scene(self) -> None:
        """A new SceneView only when its content changed (observers redraw on a new version)."""
        old = self._scene
        if self._scene_source is not None:
            row = self._scene_source()
            new = replace(
                old, boxes=row.boxes, plants=row.plants, berries=row.berries,
                base_offset_mm=row.base_offset_mm,
            )  # fmt: skip
        else:  # the real robot: only what it perceived, in the arm frame (offset 0)
            berries = tuple(
                BerryView(t.key, t.position_mm, t.diameter_mm, 1.0, _state_name(t.state))
                for t in self._snapshot.targets
            )
            new = replace(old, berries=berries)
        if new != old:
            self._scene = replace(new, version=old.version + 1)

    def _refresh_frame(self) -> None:
        perceiver = self.coordinator.perceiver
        frame, result = perceiver.last_frame, perceiver.last
        if frame is None or result is None or frame.frame_id == self._frame_id:
            return
        self._frame_id = frame.frame_id
        small = cv2.resize(
            frame.color_bgr, None, fx=FRAME_SCALE, fy=FRAME_SCALE, interpolation=cv2.INTER_AREA
        )
        points, colours = _cloud(frame, self.coordinator.config.camera.extrinsic.arm_from_camera())
        self._frame = FrameView(
            frame.frame_id,
            frame.timestamp_s,
            small,
            FRAME_SCALE,
            tuple((d.bbox_px, d.score) for d in result.detections),
            points,
            colours,
        )


def _state_name(state: TargetState) -> str:
    return {
        TargetState.PICKED: "picked",
        TargetState.FAILED: "failed",
        TargetState.SKIPPED: "skipped",
    }.get(state, "target")


def _cloud(frame, arm_from_camera):  # type: ignore[no-untyped-def]
    """A decimated point cloud of the frame in the arm frame (mm) with RGB colours."""
    k = frame.intrinsics
    depth = frame.depth_mm[::CLOUD_STRIDE, ::CLOUD_STRIDE].astype(np.float32)
    vs, us = np.nonzero(depth > 0)
    z = depth[vs, us]
    u = us * CLOUD_STRIDE
    v = vs * CLOUD_STRIDE
    cam = np.stack([(u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z], axis=1)
    pts = arm_from_camera.apply(cam).astype(np.float32)
    bgr = frame.color_bgr[v, u]
    return pts, bgr[:, ::-1].copy()


@contextlib.asynccontextmanager
async def running(link: ControllerLink):  # type: ignore[no-untyped-def]
    """Run the link's refresh task for the duration of the block."""
    task = asyncio.create_task(link.run(), name="console-link")
    try:
        yield link
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
