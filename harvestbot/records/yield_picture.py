"""The yield map as a picture: for each row two strips along it, berries picked and ripe berries
left, one cell per metre coloured by its count (numbers written in), with a title, the metre axis,
a legend for each colour ramp and the totals."""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.records.yield_map import YieldMap

CELL_W, LANE_H, ROW_GAP = 56, 30, 26
LEFT_MARGIN, TOP, RIGHT_MARGIN = 170, 64, 40
FONT = cv2.FONT_HERSHEY_SIMPLEX
WHITE, BLACK, GREY = (255, 255, 255), (20, 20, 20), (140, 140, 140)
#: Colour ramps (BGR) from a count of 0 to the largest count: picked green, left red.
RAMPS = {"picked": ((235, 245, 235), (40, 140, 30)), "left": ((235, 235, 250), (30, 40, 200))}


def _ramp(kind: str, value: int, top: int) -> tuple[int, int, int]:
    lo, hi = RAMPS[kind]
    f = 0.0 if top <= 0 else min(1.0, value / top)
    return (
        int(lo[0] + f * (hi[0] - lo[0])),
        int(lo[1] + f * (hi[1] - lo[1])),
        int(lo[2] + f * (hi[2] - lo[2])),
    )


def _text(
    img: npt.NDArray[np.uint8],
    s: str,
    xy: tuple[int, int],
    scale: float = 0.45,
    color: tuple[int, int, int] = BLACK,
    thick: int = 1,
) -> None:
    cv2.putText(img, s, xy, FONT, scale, color, thick, cv2.LINE_AA)


def draw(ymap: YieldMap, title: str) -> npt.NDArray[np.uint8]:
    """The picture (BGR)."""
    bins = ymap.bins()
    rows = sorted({b["row"] for b in bins})
    metres = max((b["metre"] for b in bins), default=0) + 1
    top = {k: max((b[k] for b in bins), default=0) for k in RAMPS}
    width = LEFT_MARGIN + metres * CELL_W + RIGHT_MARGIN
    strip_h = 2 * LANE_H + ROW_GAP
    height = TOP + len(rows) * strip_h + 150
    img = np.full((height, max(width, 900), 3), 255, np.uint8)
    _text(img, title, (16, 28), 0.65, BLACK, 2)
    _text(img, "metres along the row (m); cell = berries in that metre", (16, 50), 0.45, GREY)
    by_cell = {(b["row"], b["metre"]): b for b in bins}
    for r, row in enumerate(rows):
        y0 = TOP + r * strip_h
        _text(img, row, (16, y0 + LANE_H + 6), 0.55, BLACK, 2)
        for lane, kind in enumerate(("picked", "left")):
            y = y0 + lane * LANE_H
            _text(img, kind, (100, y + 20), 0.42, GREY)
            for m in range(metres):
                cell = by_cell.get((row, m))
                x = LEFT_MARGIN + m * CELL_W
                if cell is None:
                    cv2.rectangle(img, (x, y), (x + CELL_W, y + LANE_H), (250, 250, 250), -1)
                    continue
                v = int(cell[kind])
                cv2.rectangle(img, (x, y), (x + CELL_W, y + LANE_H), _ramp(kind, v, top[kind]), -1)
                if v:
                    dark = top[kind] and v / top[kind] > 0.55
                    _text(
                        img, str(v), (x + CELL_W // 2 - 6, y + 20), 0.45, WHITE if dark else BLACK
                    )
            cv2.rectangle(
                img, (LEFT_MARGIN, y), (LEFT_MARGIN + metres * CELL_W, y + LANE_H), GREY, 1
            )
    # The metre axis under the last row.
    ya = TOP + len(rows) * strip_h - ROW_GAP + 4
    step = max(1, math.ceil(metres / 16))
    for m in range(0, metres + 1, step):
        x = LEFT_MARGIN + m * CELL_W
        cv2.line(img, (x, ya), (x, ya + 6), BLACK, 1)
        _text(img, f"{m} m", (x - 10, ya + 20), 0.4)
    _legend(img, ya + 40, top)
    _totals(img, ya + 100, ymap.totals())
    return img


def _legend(img: npt.NDArray[np.uint8], y: int, top: dict[str, int]) -> None:
    x = 16
    for kind in ("picked", "left"):
        _text(img, f"{kind}:", (x, y + 14), 0.45)
        for i in range(6):
            v = round(top[kind] * i / 5)
            cv2.rectangle(
                img, (x + 60 + i * 28, y), (x + 88 + i * 28, y + 20), _ramp(kind, v, top[kind]), -1
            )
        _text(img, f"0 .. {top[kind]} berries per metre", (x + 60 + 6 * 28 + 8, y + 14), 0.4)
        x += 460


def _totals(img: npt.NDArray[np.uint8], y: int, t: dict[str, Any]) -> None:
    reasons = ", ".join(f"{k} {v}" for k, v in t["left_by_reason"].items()) or "none"
    _text(img, f"total: picked {t['picked']}, left {t['left']} ({reasons})", (16, y), 0.5, BLACK, 1)
    _text(
        img,
        f"unripe swallowed {t['unripe_swallowed']}, punnets filled {t['punnets_filled']}; "
        + (
            "every ripe berry of the world (simulation truth)"
            if t["with_truth"]
            else "targets the camera saw (no ground truth)"
        ),
        (16, y + 22),
        0.45,
        GREY,
    )


def save_png(ymap: YieldMap, title: str, path: str) -> None:
    """Write the picture as PNG."""
    if not cv2.imwrite(path, draw(ymap, title)):
        raise OSError(f"could not write {path}")
