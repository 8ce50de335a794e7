"""Synthetic RGB-D frames and replay folders for the camera tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from harvestbot.core.types import CameraIntrinsics, RgbdFrame
from harvestbot.drivers.camera import ReplayWriter

INTR = CameraIntrinsics(64, 48, 46.2, 46.2, 32.0, 24.0)


def synthetic_frame(i: int, intr: CameraIntrinsics = INTR) -> RgbdFrame:
    """A frame whose content encodes ``i``: colour ramps and a depth plane with a hole."""
    h, w = intr.height, intr.width
    color = np.zeros((h, w, 3), np.uint8)
    color[:, :, 0] = (np.arange(w)[None, :] * 4 + i) % 256
    color[:, :, 1] = (np.arange(h)[:, None] * 5) % 256
    color[:, :, 2] = i % 256
    depth = np.full((h, w), 800 + 10 * i, np.uint16)
    depth[:4, :4] = 0  # no depth
    depth[-1, -1] = 65535
    return RgbdFrame(color, depth, intr, float(i) * 0.033, i)


def write_folder(folder: Path, n: int = 3, color_ext: str = ".png") -> Path:
    """A replay folder of ``n`` synthetic frames."""
    writer = ReplayWriter(folder, color_ext=color_ext)
    for i in range(n):
        writer.write(synthetic_frame(i))
    writer.close()
    return folder
