"""RGB-D cameras: the replay folder (``replay``), the live capture machinery (``streaming``,
``slot``) and the RealSense D400 source (``realsense``, optional pyrealsense2).
Folder format: docs/protocols/camera.md."""

from harvestbot.drivers.camera.replay import (
    FolderSource,
    ReplayCamera,
    ReplayFolder,
    ReplayWriter,
    record,
)
from harvestbot.drivers.camera.slot import LatestFrameSlot
from harvestbot.drivers.camera.streaming import FrameSource, RawFrame, StreamingCamera

__all__ = [
    "FolderSource",
    "FrameSource",
    "LatestFrameSlot",
    "RawFrame",
    "ReplayCamera",
    "ReplayFolder",
    "ReplayWriter",
    "StreamingCamera",
    "record",
]
