"""Reading a recording back: the perceived frames with what was found in them (for replay).

Reads with the ``mcap`` library's streaming reader, so a file a killed process left (no summary
section) reads up to its last complete chunk just as a finished one does.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.exceptions import McapError
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import CameraIntrinsics, RgbdFrame
from harvestbot.recording import topics

_WANTED = {topics.COLOR, topics.DEPTH, topics.PERCEPTION}


@dataclass(frozen=True, slots=True, eq=False)
class RecordedFrame:
    """One perceived frame: the frame itself and the perception message recorded with it."""

    frame: RgbdFrame
    perception: dict[str, Any]


@dataclass
class Recording:
    """The perceived frames of a recording; ``unpaired`` counts perception messages whose colour
    or depth frame the recorder dropped (or the cut file lost); ``truncated`` says the file ends
    without its summary (a killed process)."""

    frames: list[RecordedFrame]
    unpaired: int
    truncated: bool


def messages(path: Path, wanted: set[str]) -> Iterator[tuple[str, Message]]:
    """(topic, message) of the ``wanted`` topics in file order, read with the streaming reader
    (a cut file raises ``McapError`` after its last complete chunk)."""
    channels: dict[int, Channel] = {}
    with open(path, "rb") as f:
        for record in StreamReader(f).records:
            if isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                ch = channels.get(record.channel_id)
                if ch is not None and ch.topic in wanted:
                    yield ch.topic, record


def read_recording(path: str | Path) -> Recording:
    """Every perceived frame of an MCAP recording, in order."""
    p = Path(path)
    if not p.is_file():
        raise ConfigurationError("file not found (expected an MCAP recording)", source=str(p))
    colour: dict[int, bytes] = {}
    depth: dict[int, RawImage] = {}
    results: list[tuple[int, dict[str, Any]]] = []
    truncated = False
    try:
        for topic, m in messages(p, _WANTED):
            if topic == topics.COLOR:
                colour[m.log_time] = CompressedImage.FromString(m.data).data
            elif topic == topics.DEPTH:
                depth[m.log_time] = RawImage.FromString(m.data)
            else:
                results.append((m.log_time, json.loads(m.data)))
    except McapError as e:
        if not results and not colour:
            raise ConfigurationError(f"not a readable MCAP recording: {e}", source=str(p)) from None
        truncated = True  # a killed recorder: everything up to the last complete chunk
    frames, unpaired = [], 0
    for t, result in results:
        if t not in colour or t not in depth:
            unpaired += 1
            continue
        frames.append(RecordedFrame(_frame(colour[t], depth[t], result), result))
    return Recording(frames, unpaired, truncated)


def _frame(png: bytes, raw: RawImage, result: dict[str, Any]) -> RgbdFrame:
    decoded = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    if decoded is None:
        raise ConfigurationError(
            "a colour frame is not a readable PNG", key=f"frame {result['frame_id']}"
        )
    bgr = np.asarray(decoded, dtype=np.uint8)
    d = np.frombuffer(raw.data, dtype="<u2").reshape(raw.height, raw.width).astype(np.uint16)
    i = result["intrinsics"]
    intr = CameraIntrinsics(i["width"], i["height"], i["fx"], i["fy"], i["cx"], i["cy"])
    return RgbdFrame(bgr, d, intr, float(result["time_s"]), int(result["frame_id"]))
