"""A contact sheet of the frames whose detections changed on replay: each frame with the recorded
boxes (blue) and today's (green), lost ones dashed red, with a caption, a title and a legend."""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.recording.reader import RecordedFrame
from harvestbot.recording.replay import FrameChange

TILE_W, TILE_H, CAPTION_H, HEADER_H = 320, 240, 22, 64
COLUMNS, MAX_TILES = 4, 24
RECORDED, TODAY, LOST, MOVED = (220, 120, 30), (40, 200, 40), (30, 30, 230), (0, 200, 255)
FONT = cv2.FONT_HERSHEY_SIMPLEX


def _box(
    img: npt.NDArray[np.uint8],
    det: dict[str, Any],
    scale: float,
    color: tuple[int, int, int],
    thick: int = 1,
) -> None:
    x0, y0, x1, y1 = (int(v * scale) for v in det["bbox_px"])
    cv2.rectangle(img, (x0, y0), (x1, y1), color, thick)


def _tile(frame: RecordedFrame, change: FrameChange) -> npt.NDArray[np.uint8]:
    img = frame.frame.color_bgr
    scale = TILE_W / img.shape[1]
    small = cv2.resize(img, (TILE_W, int(img.shape[0] * scale)), interpolation=cv2.INTER_AREA)
    tile = np.zeros((max(TILE_H, small.shape[0]), TILE_W, 3), np.uint8)
    tile[: small.shape[0]] = small
    for d in change.recorded:
        _box(tile, d, scale, RECORDED)
    for d in change.today:
        _box(tile, d, scale, TODAY)
    for i in change.lost:
        _box(tile, change.recorded[i], scale, LOST, 2)
    for _, j, _mm in change.moved:
        _box(tile, change.today[j], scale, MOVED, 2)
    caption = np.full((CAPTION_H, TILE_W, 3), 255, np.uint8)
    text = (
        f"frame {change.frame_id} t {change.time_s:.1f} s: {len(change.new)} new, "
        f"{len(change.lost)} lost, {len(change.moved)} moved"
    )
    cv2.putText(caption, text, (4, 15), FONT, 0.4, (20, 20, 20), 1, cv2.LINE_AA)
    return np.vstack([tile[:TILE_H], caption])


def contact_sheet(
    pairs: list[tuple[RecordedFrame, FrameChange]], title: str
) -> npt.NDArray[np.uint8]:
    """The sheet (BGR) of at most ``MAX_TILES`` changed frames."""
    shown = pairs[:MAX_TILES]
    rows = max(1, math.ceil(len(shown) / COLUMNS))
    w = COLUMNS * TILE_W
    sheet = np.full((HEADER_H + rows * (TILE_H + CAPTION_H), w, 3), 255, np.uint8)
    more = f" (first {MAX_TILES} of {len(pairs)})" if len(pairs) > MAX_TILES else ""
    cv2.putText(sheet, title + more, (8, 24), FONT, 0.6, (20, 20, 20), 2, cv2.LINE_AA)
    x = 8
    for label, color in (
        ("recorded detection", RECORDED),
        ("today's detection", TODAY),
        ("lost (recorded, not found today)", LOST),
        ("moved > 5 mm (today's box)", MOVED),
    ):
        cv2.rectangle(sheet, (x, 38), (x + 18, 52), color, 2)
        cv2.putText(sheet, label, (x + 24, 50), FONT, 0.42, (20, 20, 20), 1, cv2.LINE_AA)
        x += 24 + len(label) * 8 + 20
    if not shown:
        cv2.putText(sheet, "no frame changed", (8, HEADER_H + 30), FONT, 0.6, (20, 20, 20), 1)
    for k, (frame, change) in enumerate(shown):
        r, c = divmod(k, COLUMNS)
        y0 = HEADER_H + r * (TILE_H + CAPTION_H)
        sheet[y0 : y0 + TILE_H + CAPTION_H, c * TILE_W : (c + 1) * TILE_W] = _tile(frame, change)
    return sheet
