"""Attaching a recorder to a running robot without the controller knowing.

The composition root (``harvestbot.app``, ``harvestbot.hardware``) hands the controller thin
wrappers instead of the originals: the perception (each frame and what it found), the grippers
(sunlight, IR, fingers, clamps, cut, punnet as the controller reads or commands them, at the
controller's own rates) and the records store (each image-area and attempt row as written,
read back from the database so the message is the row). A sampling task adds the arms' status
and the poses at ``POSE_RATE_HZ`` on the robot's clock (only what changed since the last sample:
an arm standing still keeps its last message), and an event-log listener the log.
Every hook only enqueues (``Recorder.put_*``): encoding and writing happen on the writer thread.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import sqlite3
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

from harvestbot.config.models import RobotConfig
from harvestbot.core.clock import Clock
from harvestbot.core.types import ArmId, Detection, RgbdFrame
from harvestbot.recording import messages, topics
from harvestbot.recording.writer import Recorder, RecordingStats

#: Arm status and frame transforms per second of the robot's clock (the drives report at 40 Hz;
#: 10 Hz keeps the recorder's cost within a tenth of the fastest simulated run's).
POSE_RATE_HZ = 10.0
#: The fixed transforms (base -> arm, arm -> camera) are repeated this often (robot s); the
#: others are sent when they change (a frame left out of a message keeps its last transform).
FIXED_TF_PERIOD_S = 5.0
#: While only the base moves (it drives between image areas, the arms parked), its pose is sent
#: this often (robot s): Foxglove interpolates between transforms, and the drives are straight
#: legs and turns; a quarter of the samples of a tunnel were the base alone.
BASE_ONLY_PERIOD_S = 0.4
#: Status ticks of the simulated robot (40 Hz) per sample.
TICKS_PER_SAMPLE = 4
#: How long a detected berry stays drawn in Foxglove's 3D panel (robot seconds).
BERRY_LIFETIME_S = 30.0


def detection_json(d: Detection) -> dict[str, Any]:
    """One detection as the perception message holds it (what replay compares)."""
    return {
        "bbox_px": list(d.bbox_px),
        "centroid_px": [round(float(v), 3) for v in d.centroid_px],
        "diameter_px": round(float(d.diameter_px), 3),
        "score": round(float(d.score), 4),
        "ripeness": round(float(d.ripeness), 4),
        "xyz_mm": None if d.xyz_mm is None else [round(v, 3) for v in d.xyz_mm.as_tuple()],
        "diameter_mm": None if d.diameter_mm is None else round(float(d.diameter_mm), 3),
        "depth_ok": bool(d.depth_ok),
    }


class RunTap:
    """Feeds one ``Recorder`` from one robot (see the module docstring)."""

    def __init__(self, recorder: Recorder, clock: Clock, config: RobotConfig) -> None:
        self.recorder = recorder
        self.clock = clock
        self.config = config
        self.camera_pose = messages.camera_pose(
            config.camera.extrinsic.arm_from_camera().as_matrix()
        )
        self.area_id: int | None = None
        self.area_seq: int | None = None
        self.stats: RecordingStats | None = None
        self._sampler: asyncio.Task[None] | None = None
        self._last_ir: dict[ArmId, tuple[Any, ...]] = {}
        self._last_arm: dict[int, tuple[Any, ...]] = {}
        self._last_pose: tuple[float, float, float] | None = None
        self._last_grippers: dict[int, tuple[float, float, float]] = {}
        self._fixed_at: float | None = None  # when the fixed transforms were last sent
        self._base_at = -math.inf  # when the base pose was last sent
        self._untick: Callable[[], None] | None = None

    # Wrapping the controller's collaborators ----------------------------------------------------

    def wrap(self, store: Any, perception: Any, grippers: dict[ArmId, Any]) -> tuple[Any, Any, Any]:
        """The records store, perception and grippers to hand the controller instead."""
        return (
            None if store is None else RecordedStore(store, self),
            RecordingPerception(perception, self),
            {arm: RecordingGripper(g, arm, self) for arm, g in grippers.items()},
        )

    def observe(
        self,
        events: Any,
        arms: dict[ArmId, Any],
        platform: Any | None,
        ticks: list[Callable[[], None]] | None = None,
    ) -> None:
        """Record the event log and sample the arms and the base: in the simulated robot's own
        40 Hz status tick when ``ticks`` (its observer list) is given, every ``TICKS_PER_SAMPLE``
        ticks, so the recorder adds no wake-ups to a virtual clock; else with a task of its own."""
        events.add_listener(self.event)
        if ticks is not None:
            count = iter(range(1 << 62))

            def on_tick() -> None:
                if next(count) % TICKS_PER_SAMPLE == 0:
                    self._sample_once(arms, platform)

            ticks.append(on_tick)
            self._untick = lambda: ticks.remove(on_tick)
            return
        self._sampler = asyncio.get_running_loop().create_task(
            self._sample(arms, platform), name="recording-sampler"
        )

    async def close(self) -> RecordingStats:
        """Stop sampling; write what is queued, the index and the summary; close the file."""
        if self._untick is not None:
            self._untick()
            self._untick = None
        if self._sampler is not None:
            self._sampler.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._sampler
        async with self.clock.busy():
            self.stats = await asyncio.to_thread(self.recorder.close)
        return self.stats

    # What the hooks record ----------------------------------------------------------------------

    def frame(self, frame: RgbdFrame, sunlight: float | None, result: Any, perception: Any) -> None:
        """A perceived frame: colour, depth, calibration, annotations, berries, the result."""
        if not self.images(frame):
            return  # the writer is behind: the whole frame is dropped (and counted)
        t = frame.timestamp_s
        put = self.recorder.put_proto
        dets = list(result.detections)
        put(topics.DETECTIONS, t, messages.image_annotations, dets)
        put(topics.BERRIES, t, messages.berries, dets, BERRY_LIFETIME_S)
        i = frame.intrinsics
        self.recorder.put_json(
            topics.PERCEPTION,
            t,
            {
                "frame_id": frame.frame_id,
                "time_s": t,
                "area_id": self.area_id,
                "seq": self.area_seq,
                "sunlight": sunlight,
                "light": result.light,
                "light_source": result.light_source,
                "segmentation": perception.segmentation,
                "threshold_mode": perception.threshold_mode,
                "intrinsics": {
                    "width": i.width,
                    "height": i.height,
                    "fx": i.fx,
                    "fy": i.fy,
                    "cx": i.cx,
                    "cy": i.cy,
                },
                "detections": [detection_json(d) for d in dets],
                "rejected": len(result.rejected),
            },
        )

    def images(self, frame: RgbdFrame) -> bool:
        """A camera frame: colour, depth and calibration. False when the writer is behind and
        the frame was dropped."""
        t = frame.timestamp_s
        put = self.recorder.put_proto
        # The camera may reuse its buffers: the writer thread encodes copies.
        if not put(topics.COLOR, t, messages.color_image, frame.color_bgr.copy(), frame=True):
            return False
        put(topics.DEPTH, t, messages.depth_image, frame.depth_mm.copy(), frame=True)
        put(topics.CALIBRATION, t, messages.calibration, frame.intrinsics)
        return True

    def event(self, event: Any) -> None:
        """An event-log line (an EventLog listener)."""
        self.recorder.put_proto(
            topics.LOG, event.time_s, messages.log, event.level.value, event.source, event.message
        )

    def sunlight(self, arm: ArmId, value: float) -> None:
        """A sunlight reading (IR emitters off)."""
        self.recorder.put_json(
            topics.SUNLIGHT, self.clock.now(), {"arm": int(arm), "sunlight": value}
        )

    def ir(self, arm: ArmId, reading: Any) -> None:
        """An IR reading of a gripper (a repeat of the previous reading is not recorded: during
        a 200 Hz search most readings are "nothing in the mouth")."""
        d = reading.distances_mm
        seen = (d, reading.centroid_mm, reading.diameter_mm)
        if self._last_ir.get(arm) == seen:
            return
        self._last_ir[arm] = seen
        self.recorder.put_json(
            topics.gripper_ir(int(arm)),
            reading.timestamp_s,
            {
                "ir1_mm": d[0],
                "ir2_mm": d[1],
                "ir3_mm": d[2],
                "centroid_mm": None if reading.centroid_mm is None else list(reading.centroid_mm),
                "diameter_mm": reading.diameter_mm,
            },
        )

    def gripper(self, arm: ArmId, action: str, **data: Any) -> None:
        """A gripper command and its result."""
        self.recorder.put_json(
            topics.gripper_status(int(arm)), self.clock.now(), {"action": action, **data}
        )

    def row(self, topic: str, time_s: float, row: sqlite3.Row | None, **extra: Any) -> None:
        """A records row as written (``extra`` says which event it was)."""
        if row is not None:
            self.recorder.put_json(topic, time_s, {**dict(row), **extra})

    async def _sample(self, arms: dict[ArmId, Any], platform: Any | None) -> None:
        while True:
            self._sample_once(arms, platform)
            await self.clock.sleep(1.0 / POSE_RATE_HZ)

    def _sample_once(self, arms: dict[ArmId, Any], platform: Any | None) -> None:
        """The arms' status and the transforms, where they changed since the last sample."""
        t = self.clock.now()
        positions = {}
        for arm_id, arm in arms.items():
            s = arm.status()
            a = int(arm_id)
            positions[a] = s.position.as_tuple()
            state = (positions[a], s.speed_mm_s, s.target_reached, s.homed, s.health)
            if self._last_arm.get(a) == state:
                continue  # an arm standing still: its last status still holds
            self._last_arm[a] = state
            self.recorder.put_json(
                topics.arm_status(a),
                t,
                {
                    "position_mm": list(positions[a]),
                    "speed_mm_s": s.speed_mm_s,
                    "target_reached": s.target_reached,
                    "homed": s.homed,
                    "health": s.health.value,
                    "fault_reason": s.fault_reason,
                },
            )
        pose = None
        if platform is not None:
            p = platform.pose()
            pose = (p.x_m, p.y_m, p.yaw_rad)
        # Only the transforms that changed: a frame that has not moved keeps its last one.
        moved = {a: xyz for a, xyz in positions.items() if self._last_grippers.get(a) != xyz}
        base = pose if pose != self._last_pose else None
        if base is not None and not moved and t - self._base_at < BASE_ONLY_PERIOD_S:
            base = None  # the base alone drives: fewer of its poses
        fixed = self._fixed_at is None or t - self._fixed_at >= FIXED_TF_PERIOD_S
        if fixed:
            self._fixed_at = t
            base, moved = pose, positions  # the whole tree now and then
        if base is None and not moved:
            return
        if base is not None:
            self._last_pose, self._base_at = base, t
        self._last_grippers.update(moved)
        self.recorder.put_proto(
            topics.TF, t, messages.transforms, base, moved, self.camera_pose if fixed else None
        )


class RecordingPerception:
    """The perception, with each processed frame recorded (thread-safe like the original)."""

    def __init__(self, inner: Any, tap: RunTap) -> None:
        self._inner = inner
        self._tap = tap

    def process(self, frame: RgbdFrame, sunlight: float | None) -> Any:
        """The wrapped ``process``; the frame and the result are recorded."""
        result = self._inner.process(frame, sunlight)
        self._tap.frame(frame, sunlight, result, self._inner)
        return result

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class RecordingCamera:
    """A camera whose every captured frame is recorded (``hw camera record --record``)."""

    def __init__(self, inner: Any, tap: RunTap) -> None:
        self._inner = inner
        self._tap = tap

    async def capture(self) -> RgbdFrame:
        """The next frame, recorded."""
        frame: RgbdFrame = await self._inner.capture()
        self._tap.images(frame)
        return frame

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class RecordingGripper:
    """A gripper whose readings and commands are recorded."""

    def __init__(self, inner: Any, arm: ArmId, tap: RunTap) -> None:
        self._inner = inner
        self._arm = arm
        self._tap = tap

    async def sunlight(self) -> float:
        """Sunlight, recorded."""
        value = await self._inner.sunlight()
        self._tap.sunlight(self._arm, value)
        return float(value)

    async def read_ir(self) -> Any:
        """One IR reading, recorded."""
        reading = await self._inner.read_ir()
        self._tap.ir(self._arm, reading)
        return reading

    async def stream_ir(self, rate_hz: float) -> AsyncIterator[Any]:
        """The IR stream, each reading recorded."""
        async for reading in self._inner.stream_ir(rate_hz):
            self._tap.ir(self._arm, reading)
            yield reading

    async def set_fingers(self, open_: bool) -> None:
        """Fingers, recorded."""
        await self._inner.set_fingers(open_)
        self._tap.gripper(self._arm, "fingers", open=open_)

    async def cut(self) -> bool:
        """The cut, recorded with whether it was verified."""
        ok = await self._inner.cut()
        self._tap.gripper(self._arm, "cut", verified=bool(ok))
        return bool(ok)

    async def set_clamps(self, open_: bool) -> None:
        """Clamps, recorded."""
        await self._inner.set_clamps(open_)
        self._tap.gripper(self._arm, "clamps", open=open_)

    async def punnet(self) -> Any:
        """The punnet reading, recorded."""
        r = await self._inner.punnet()
        self._tap.gripper(
            self._arm, "punnet", attached=r.attached, fill_fraction=round(r.fill_fraction, 4)
        )
        return r

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


#: Store calls mirrored into the recording: method name -> (table, key column, topic).
_MIRRORED = {
    "start_area": ("image_areas", "area_id", topics.AREA),
    "end_area": ("image_areas", "area_id", topics.AREA),
    "record_attempt": ("pick_attempts", "attempt_id", topics.ATTEMPT),
}


class RecordedStore:
    """An ``AsyncHarvestStore`` whose image-area and attempt rows are also recorded, read back
    from the database after each write (the message is the row)."""

    def __init__(self, inner: Any, tap: RunTap) -> None:
        self._inner = inner
        self._tap = tap
        self.store = inner.store
        self.clock = inner.clock

    async def call(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        """The wrapped call; image-area and attempt rows are recorded once written (read back
        in the same job on the records thread: one hand-over, not two)."""
        name = getattr(fn, "__name__", "")
        mirrored = _MIRRORED.get(name)
        if mirrored is None:
            return await self._inner.call(fn, *args, **kwargs)
        table, key, topic = mirrored
        query = self.store.query

        def write_and_read() -> tuple[Any, sqlite3.Row | None]:
            result = fn(*args, **kwargs)
            row_id = args[0] if name == "end_area" else result
            rows = query(f"SELECT * FROM {table} WHERE {key} = ?", (row_id,))
            return result, rows[0] if rows else None

        result, row = await self._inner.call(write_and_read)
        if name == "start_area":
            self._tap.area_id, self._tap.area_seq = int(result), int(args[1])
            self._tap.row(topic, float(kwargs["time_s"]), row, event="start")
        elif name == "end_area":
            self._tap.area_id = self._tap.area_seq = None
            self._tap.row(topic, float(kwargs["time_s"]), row, event="end")
        else:
            self._tap.row(topic, float(args[0].ended_s), row)
        return result

    async def close(self) -> None:
        """Close the wrapped store."""
        await self._inner.close()


@contextlib.asynccontextmanager
async def run_recording(
    path: str | Path, clock: Clock, config: RobotConfig
) -> AsyncIterator[RunTap]:
    """A RunTap writing ``path``; the file is finished when the block ends, however it ends."""
    tap = RunTap(Recorder(path), clock, config)
    try:
        yield tap
    finally:
        await tap.close()
