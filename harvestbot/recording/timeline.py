"""A recording as series of messages on the robot's clock, to look up what held at any time
(``harvestbot replay --console`` plays it into the operator console).

``load_timeline(path)`` reads the topics the console shows: the transforms (the base pose, each
gripper's position in the arm frame; a message holds only those that changed), the arms' and
grippers' status, the event log, the attempt and image-area records, each perceived frame's
result and its colour image (kept as JPEG, so a whole tunnel's frames fit in memory: the
recording holds them as lossless PNG), the sunlight.
``Series.last(t)`` is the newest message at or before ``t``. A file a killed process left reads to
its last complete chunk (``truncated``), as ``harvestbot replay`` reads it.
"""

from __future__ import annotations

import bisect
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.exceptions import McapError

from harvestbot.core.errors import ConfigurationError
from harvestbot.recording import topics
from harvestbot.recording.reader import messages

T = TypeVar("T")
#: JPEG quality of the colour frames kept for the console (it shows them at 640 px).
JPEG_QUALITY = 88
#: Foxglove's log levels as the event log's.
LOG_LEVELS = {Log.Level.WARNING: "warning", Log.Level.ERROR: "error", Log.Level.FATAL: "error"}
ARMS = (1, 2)


@dataclass
class Series(Generic[T]):
    """Messages of one topic in time order (robot seconds)."""

    times: list[float] = field(default_factory=list)
    values: list[T] = field(default_factory=list)

    def add(self, time_s: float, value: T) -> None:
        """Append a message (the writer keeps each channel's log times monotonic)."""
        self.times.append(time_s)
        self.values.append(value)

    def index(self, time_s: float) -> int:
        """Index of the newest message at or before ``time_s`` (-1: none yet)."""
        return bisect.bisect_right(self.times, time_s) - 1

    def last(self, time_s: float) -> T | None:
        """The newest message at or before ``time_s``."""
        i = self.index(time_s)
        return self.values[i] if i >= 0 else None

    def until(self, time_s: float) -> list[T]:
        """Every message up to ``time_s``."""
        return self.values[: self.index(time_s) + 1]

    def __len__(self) -> int:
        return len(self.times)


@dataclass(frozen=True, slots=True)
class Pose:
    """One ``/tf`` message: the base pose (world frame: x m, y m, yaw rad; None when the robot
    has no base) and each gripper's position in the arm frame (mm)."""

    base: tuple[float, float, float] | None
    grippers_mm: dict[int, tuple[float, float, float]]


@dataclass(frozen=True, slots=True)
class LogLine:
    """One ``/log`` message."""

    time_s: float
    level: str  # info / warning / error
    source: str
    message: str


@dataclass
class Timeline:
    """What a recording holds, by topic (see the module docstring)."""

    path: Path
    poses: Series[Pose] = field(default_factory=Series)
    arm_status: dict[int, Series[dict[str, Any]]] = field(
        default_factory=lambda: {a: Series() for a in ARMS}
    )
    gripper_status: dict[int, Series[dict[str, Any]]] = field(
        default_factory=lambda: {a: Series() for a in ARMS}
    )
    log: Series[LogLine] = field(default_factory=Series)
    attempts: Series[dict[str, Any]] = field(default_factory=Series)
    areas: Series[dict[str, Any]] = field(default_factory=Series)
    perception: Series[dict[str, Any]] = field(default_factory=Series)
    images: dict[float, bytes] = field(default_factory=dict)  # JPEG per perceived frame's time
    sunlight: Series[dict[str, Any]] = field(default_factory=Series)
    truncated: bool = False

    @property
    def start_s(self) -> float:
        """The first message's time (robot seconds)."""
        firsts = [s.times[0] for s in self._all() if len(s)]
        return min(firsts, default=0.0)

    @property
    def end_s(self) -> float:
        """The last message's time (robot seconds)."""
        lasts = [s.times[-1] for s in self._all() if len(s)]
        return max(lasts, default=0.0)

    def arms(self) -> tuple[int, ...]:
        """The arms the recording moved (or reported)."""
        seen = {a for a, s in self.arm_status.items() if len(s)}
        for pose in self.poses.values[:1]:
            seen |= set(pose.grippers_mm)
        return tuple(sorted(seen))

    def _all(self) -> list[Series[Any]]:
        return [
            self.poses, *self.arm_status.values(), *self.gripper_status.values(), self.log,
            self.attempts, self.areas, self.perception, self.sunlight,
        ]  # fmt: skip


def _pose(data: bytes, before: Pose | None) -> Pose:
    """The poses after one ``/tf`` message: a frame it leaves out keeps its transform ``before``."""
    msg = FrameTransforms.FromString(data)
    base = None if before is None else before.base
    grippers = {} if before is None else dict(before.grippers_mm)
    for tf in msg.transforms:
        t = tf.translation
        if tf.parent_frame_id == topics.WORLD_FRAME and tf.child_frame_id == topics.BASE_FRAME:
            q = tf.rotation
            yaw = float(2.0 * np.arctan2(q.z, q.w))
            base = (t.x, t.y, yaw)
        elif tf.parent_frame_id == topics.ARM_FRAME and tf.child_frame_id.startswith("gripper"):
            arm = int(tf.child_frame_id.removeprefix("gripper"))
            grippers[arm] = (t.x * 1000.0, t.y * 1000.0, t.z * 1000.0)
    return Pose(base, grippers)


def _jpeg(data: bytes, time_s: float) -> bytes:
    png = CompressedImage.FromString(data).data
    bgr = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ConfigurationError("a colour frame is not a readable PNG", key=f"t = {time_s:.3f} s")
    ok, jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise ConfigurationError("could not re-encode a colour frame", key=f"t = {time_s:.3f} s")
    return bytes(jpeg)


def load_timeline(path: str | Path) -> Timeline:
    """Read the console's topics of an MCAP recording (see the module docstring)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigurationError("file not found (expected an MCAP recording)", source=str(p))
    tl = Timeline(p)
    json_series: dict[str, Series[dict[str, Any]]] = {
        topics.ATTEMPT: tl.attempts, topics.AREA: tl.areas, topics.PERCEPTION: tl.perception,
        topics.SUNLIGHT: tl.sunlight,
        **{topics.arm_status(a): tl.arm_status[a] for a in ARMS},
        **{topics.gripper_status(a): tl.gripper_status[a] for a in ARMS},
    }  # fmt: skip
    others: dict[str, Callable[[float, bytes], None]] = {
        topics.TF: lambda t, d: tl.poses.add(t, _pose(d, tl.poses.last(t))),
        topics.LOG: lambda t, d: tl.log.add(t, _log_line(t, d)),
        topics.COLOR: lambda t, d: tl.images.__setitem__(t, _jpeg(d, t)),
    }
    wanted = set(json_series) | set(others)
    try:
        for topic, m in messages(p, wanted):
            t = m.log_time / 1e9
            if topic in json_series:
                json_series[topic].add(t, json.loads(m.data))
            else:
                others[topic](t, m.data)
    except McapError as e:
        if not len(tl.log) and not len(tl.poses) and not tl.images:
            raise ConfigurationError(f"not a readable MCAP recording: {e}", source=str(p)) from None
        tl.truncated = True  # a killed recorder: everything up to the last complete chunk
    return tl


def _log_line(time_s: float, data: bytes) -> LogLine:
    msg = Log.FromString(data)
    return LogLine(time_s, LOG_LEVELS.get(msg.level, "info"), msg.name, msg.message)
