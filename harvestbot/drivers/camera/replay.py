"""Recorded RGB-D frames on disk (docs/protocols/camera.md): the replay folder reader, the
``ReplayCamera`` that plays one in order, and ``ReplayWriter`` that records one from any camera.

A replay folder holds ``intrinsics.json``, ``frames.csv`` (index, timestamp, file names) and per
frame a colour image (PNG or JPEG, 8-bit BGR as OpenCV writes it) and a depth image (16-bit
single-channel PNG in millimetres, 0 = no depth), aligned to the colour image. Every problem with
a folder or a frame is a ConfigurationError naming the file and the frame.
"""

from __future__ import annotations

import asyncio
import csv
import json
import math
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.core.clock import Clock, SystemClock
from harvestbot.core.errors import ConfigurationError, DeviceError
from harvestbot.core.types import CameraIntrinsics, RgbdFrame
from harvestbot.devices import Camera
from harvestbot.drivers.camera.streaming import RawFrame

FORMAT = "harvestbot-rgbd-replay"
FORMAT_VERSION = 1
INTRINSICS_FILE = "intrinsics.json"
FRAMES_FILE = "frames.csv"
FRAMES_HEADER = ("index", "timestamp_s", "color", "depth")
COLOR_SUFFIXES = (".png", ".jpg", ".jpeg")
_COLOR_NAME = re.compile(r"^(\d+)_color\.(png|jpg|jpeg)$", re.IGNORECASE)


@dataclass(frozen=True, slots=True)
class FrameFiles:
    """One recorded frame: its index, recorded timestamp (if known) and image paths."""

    index: int
    timestamp_s: float | None
    color: Path
    depth: Path


def frame_names(index: int, color_ext: str = ".png") -> tuple[str, str]:
    """File names of frame ``index``: ``000042_color.png``, ``000042_depth.png``."""
    return f"{index:06d}_color{color_ext}", f"{index:06d}_depth.png"


def _intrinsics_from_json(path: Path) -> CameraIntrinsics:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigurationError(
            "missing; a replay folder needs intrinsics.json (docs/protocols/camera.md)",
            source=str(path),
        ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ConfigurationError(f"not valid JSON: {e}", source=str(path)) from None
    if not isinstance(data, dict):
        raise ConfigurationError("expected a JSON object", source=str(path))
    fmt = data.get("format", FORMAT)
    if fmt != FORMAT:
        raise ConfigurationError(
            f"expected {FORMAT!r}, got {fmt!r}", source=str(path), key="format"
        )
    version = data.get("version", FORMAT_VERSION)
    if version != FORMAT_VERSION:
        raise ConfigurationError(
            f"format version {version!r} is not supported (expected {FORMAT_VERSION})",
            source=str(path),
            key="version",
        )
    values: dict[str, Any] = {}
    for key, kind in (("width", int), ("height", int), ("fx", float), ("fy", float)):
        values[key] = _number(data, key, kind, path, positive=True)
    for key in ("cx", "cy"):
        values[key] = _number(data, key, float, path, positive=False)
    if not (0 <= values["cx"] < values["width"] and 0 <= values["cy"] < values["height"]):
        raise ConfigurationError(
            "principal point (cx, cy) must lie inside the image", source=str(path), key="cx"
        )
    return CameraIntrinsics(**values)


def _number(data: dict[str, Any], key: str, kind: type, path: Path, *, positive: bool) -> Any:
    if key not in data:
        raise ConfigurationError("missing", source=str(path), key=key)
    v = data[key]
    ok = isinstance(v, int) if kind is int else isinstance(v, int | float)
    if isinstance(v, bool) or not ok or not math.isfinite(float(v)):
        raise ConfigurationError(
            f"expected {'an integer' if kind is int else 'a number'}, got {v!r}",
            source=str(path),
            key=key,
        )
    if positive and v <= 0:
        raise ConfigurationError(f"must be > 0, got {v!r}", source=str(path), key=key)
    return kind(v)


def intrinsics_to_json(intr: CameraIntrinsics) -> dict[str, Any]:
    """The intrinsics.json document for ``intr``."""
    return {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "width": intr.width,
        "height": intr.height,
        "fx": intr.fx,
        "fy": intr.fy,
        "cx": intr.cx,
        "cy": intr.cy,
        "depth_unit": "mm",
        "color_order": "bgr",
    }


class ReplayFolder:
    """A validated replay folder: intrinsics and the list of frames (images are read lazily)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise ConfigurationError(
                "replay folder does not exist or is not a folder", source=str(self.folder)
            )
        self.intrinsics = _intrinsics_from_json(self.folder / INTRINSICS_FILE)
        listed = self.folder / FRAMES_FILE
        self.frames = self._from_csv(listed) if listed.exists() else self._from_names()
        if not self.frames:
            raise ConfigurationError(
                "no frames: expected NNNNNN_color.png (or .jpg) with NNNNNN_depth.png, "
                "or a frames.csv",
                source=str(self.folder),
            )

    def __len__(self) -> int:
        return len(self.frames)

    def _from_names(self) -> list[FrameFiles]:
        out = []
        for p in sorted(self.folder.iterdir()):
            match = _COLOR_NAME.match(p.name)
            if not match:
                continue
            depth = self.folder / f"{match.group(1)}_depth.png"
            if not depth.exists():
                raise ConfigurationError(
                    f"colour image {p.name} has no depth image {depth.name}",
                    source=str(self.folder),
                    key=f"frame {int(match.group(1))}",
                )
            out.append(FrameFiles(int(match.group(1)), None, p, depth))
        return out

    def _from_csv(self, path: Path) -> list[FrameFiles]:
        try:
            with path.open(newline="") as f:
                rows = list(csv.reader(f))
        except (OSError, UnicodeDecodeError, csv.Error) as e:
            raise ConfigurationError(f"cannot read: {e}", source=str(path)) from None
        if not rows or tuple(c.strip() for c in rows[0]) != FRAMES_HEADER:
            raise ConfigurationError(
                f"expected the header {','.join(FRAMES_HEADER)}", source=str(path), key="row 1"
            )
        out = []
        for n, row in enumerate(rows[1:], start=2):
            if not row:
                continue
            if len(row) != 4:
                raise ConfigurationError(
                    f"expected 4 columns, got {len(row)}", source=str(path), key=f"row {n}"
                )
            try:
                index = int(row[0])
                stamp = float(row[1]) if row[1].strip() else None
            except ValueError:
                raise ConfigurationError(
                    "index must be an integer and timestamp_s a number",
                    source=str(path),
                    key=f"row {n}",
                ) from None
            color, depth = self.folder / row[2].strip(), self.folder / row[3].strip()
            if color.suffix.lower() not in COLOR_SUFFIXES:
                raise ConfigurationError(
                    f"colour image {color.name} must be PNG or JPEG",
                    source=str(path),
                    key=f"row {n}",
                )
            for p in (color, depth):
                if not p.is_file():
                    raise ConfigurationError(
                        f"{p.name} is missing", source=str(path), key=f"row {n} (frame {index})"
                    )
            out.append(FrameFiles(index, stamp, color, depth))
        return out

    def read(self, i: int) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint16]]:
        """Colour (HxWx3 uint8 BGR) and depth (HxW uint16 mm) of frame ``i``, checked."""
        f = self.frames[i]
        where = f"frame {f.index}"
        color = cv2.imread(str(f.color), cv2.IMREAD_UNCHANGED)
        if color is None:
            raise ConfigurationError("cannot read the colour image", source=str(f.color), key=where)
        if color.dtype != np.uint8 or color.ndim != 3 or color.shape[2] not in (3, 4):
            raise ConfigurationError(
                f"colour must be 8-bit with 3 channels, got {color.dtype} {_channels(color)}",
                source=str(f.color),
                key=where,
            )
        if color.shape[2] == 4:
            color = np.ascontiguousarray(color[:, :, :3])
        depth = cv2.imread(str(f.depth), cv2.IMREAD_UNCHANGED)
        if depth is None:
            raise ConfigurationError("cannot read the depth image", source=str(f.depth), key=where)
        if depth.dtype != np.uint16 or depth.ndim != 2:
            raise ConfigurationError(
                "depth must be a 16-bit single-channel PNG in mm, got "
                f"{depth.dtype} {_channels(depth)}",
                source=str(f.depth),
                key=where,
            )
        w, h = self.intrinsics.width, self.intrinsics.height
        for name, img, path in (("colour", color, f.color), ("depth", depth, f.depth)):
            if img.shape[:2] != (h, w):
                raise ConfigurationError(
                    f"{name} image is {img.shape[1]}x{img.shape[0]}, intrinsics.json says {w}x{h}",
                    source=str(path),
                    key=where,
                )
        return cast(npt.NDArray[np.uint8], color), cast(npt.NDArray[np.uint16], depth)


def _channels(img: npt.NDArray[Any]) -> str:
    n = 1 if img.ndim == 2 else img.shape[2]
    return f"with {n} channel{'s' if n != 1 else ''}"


class ReplayCamera:
    """A ``devices.Camera`` playing a replay folder in order.

    Each ``capture`` returns the next recorded frame, stamped with the clock's time now (the frame
    is "taken" when asked for, so it is never older than the call). With ``rate_hz`` it waits a
    frame period between frames like a live camera; at the end it starts again (``loop``) or raises
    DeviceError.
    """

    def __init__(
        self,
        folder: str | Path,
        *,
        clock: Clock | None = None,
        loop: bool = True,
        rate_hz: float | None = None,
        device: str = "camera",
    ) -> None:
        self.replay = ReplayFolder(folder)
        self.clock: Clock = clock or SystemClock()
        self.loop = loop
        self.period_s = None if not rate_hz else 1.0 / rate_hz
        self.device = device
        self._next = 0
        self._frame_id = 0
        self._last_t: float | None = None
        self._closed = False

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The recorded intrinsics."""
        return self.replay.intrinsics

    async def capture(self) -> RgbdFrame:
        """The next recorded frame."""
        if self._closed:
            raise DeviceError(self.device, "camera is closed")
        if self._next >= len(self.replay):
            if not self.loop:
                raise DeviceError(
                    self.device,
                    f"replay {self.replay.folder} ended after {len(self.replay)} frames",
                )
            self._next = 0
        if self.period_s is not None and self._last_t is not None:
            await self.clock.sleep(max(0.0, self._last_t + self.period_s - self.clock.now()))
        stamp = self.clock.now()  # the moment of "exposure", before the files are read
        color, depth = await asyncio.to_thread(self.replay.read, self._next)
        self._next += 1
        self._frame_id += 1
        self._last_t = stamp
        return RgbdFrame(color, depth, self.intrinsics, stamp, self._frame_id)

    async def close(self) -> None:
        """Stop playing."""
        self._closed = True


class ReplayWriter:
    """Writes frames into a new replay folder (which must not exist or be empty)."""

    def __init__(self, folder: str | Path, *, color_ext: str = ".png") -> None:
        self.folder = Path(folder)
        if color_ext.lower() not in COLOR_SUFFIXES:
            raise ConfigurationError(f"colour format must be one of {COLOR_SUFFIXES}")
        self.color_ext = color_ext.lower()
        if self.folder.exists() and (not self.folder.is_dir() or any(self.folder.iterdir())):
            raise ConfigurationError(
                "output exists and is not an empty folder; choose a new one", source=str(folder)
            )
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ConfigurationError(f"cannot create: {e}", source=str(folder)) from None
        self.intrinsics: CameraIntrinsics | None = None
        self.count = 0
        self._csv = (self.folder / FRAMES_FILE).open("w", newline="")
        self._writer = csv.writer(self._csv)
        self._writer.writerow(FRAMES_HEADER)

    def write(self, frame: RgbdFrame) -> None:
        """Append one frame (the first fixes the intrinsics; later frames must match)."""
        if self.intrinsics is None:
            self.intrinsics = frame.intrinsics
            (self.folder / INTRINSICS_FILE).write_text(
                json.dumps(intrinsics_to_json(frame.intrinsics), indent=2) + "\n"
            )
        elif frame.intrinsics != self.intrinsics:
            raise ConfigurationError(
                "frame intrinsics changed during the recording", source=str(self.folder)
            )
        color_name, depth_name = frame_names(self.count, self.color_ext)
        ok = cv2.imwrite(str(self.folder / color_name), frame.color_bgr)
        ok &= cv2.imwrite(str(self.folder / depth_name), frame.depth_mm.astype(np.uint16))
        if not ok:
            raise ConfigurationError("cannot write images", source=str(self.folder))
        self._writer.writerow((self.count, f"{frame.timestamp_s:.6f}", color_name, depth_name))
        self._csv.flush()
        self.count += 1

    def close(self) -> None:
        """Finish the folder."""
        self._csv.close()


async def record(camera: Camera, frames: int, folder: str | Path) -> ReplayFolder:
    """Capture ``frames`` frames from ``camera`` into a new replay folder; returns it read back."""
    writer = ReplayWriter(folder)
    try:
        for _ in range(frames):
            frame = await camera.capture()
            await asyncio.to_thread(writer.write, frame)
    finally:
        writer.close()
    return ReplayFolder(folder)


class FolderSource:
    """A replay folder as a live ``FrameSource``: frames at ``fps`` in real time, looping, for
    exercising ``StreamingCamera`` (drops, timestamps, restarts) without a device."""

    def __init__(self, folder: str | Path, *, fps: float = 30.0) -> None:
        self.replay = ReplayFolder(folder)
        self.period_s = 1.0 / fps
        self._next = 0
        self._due = 0.0
        self.starts = 0

    def start(self) -> CameraIntrinsics:
        """Rewind nothing; just start the frame clock."""
        self.starts += 1
        self._due = time.monotonic()
        return self.replay.intrinsics

    def read(self, timeout_s: float) -> RawFrame:
        """The next frame when it is due."""
        wait = self._due - time.monotonic()
        if wait > timeout_s:
            raise TimeoutError(f"no frame within {timeout_s:g} s")
        if wait > 0:
            time.sleep(wait)
        self._due = max(self._due + self.period_s, time.monotonic())
        color, depth = self.replay.read(self._next % len(self.replay))
        self._next += 1
        return RawFrame(color, depth, None)

    def stop(self) -> None:
        """Nothing to release."""
