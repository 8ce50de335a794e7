"""The yield map as a picture: for each row two strips along it, berries picked and ripe berries
left, one cell per metre coloured by its count (numbers written in), with a title, the metre axis,
a legend for each colour ramp and the totals."""

from __future__ import annotations

import math
from dataclasses import dataclass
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


@dataclass(frozen=True, slots=True)
class Layout:
    """Sizes of the strips (px, OpenCV font scales): the report's, or the console panel's."""

    cell_w: int = CELL_W
    lane_h: int = LANE_H
    row_gap: int = ROW_GAP
    left: int = LEFT_MARGIN  # the row names (and lane names) are written left of the strips
    right: int = RIGHT_MARGIN
    row_font: float = 0.55
    cell_font: float = 0.45
    lane_names: bool = True  # "picked" / "left" before each lane
    min_number_w: int = 18  # cells narrower than this are coloured without their count


REPORT = Layout()


def fitted(metres: int, width_px: int) -> Layout:
    """The compact layout (the console's panel): cells as wide as ``width_px`` allows."""
    left, right = 50, 10
    cell = max(2, (width_px - left - right) // max(1, metres))
    return Layout(
        cell_w=cell, lane_h=18, row_gap=14, left=left, right=right, row_font=0.42,
        cell_font=0.36, lane_names=False,
    )  # fmt: skip


def strips_height(rows: int, layout: Layout) -> int:
    """Height of ``rows`` strips and the metre axis under them (px)."""
    return rows * (2 * layout.lane_h + layout.row_gap) - layout.row_gap + 28


def draw_strips(
    img: npt.NDArray[np.uint8], ymap: YieldMap, top_y: int, layout: Layout = REPORT
) -> int:
    """The strips of every row of ``ymap`` and the metre axis from ``top_y`` down, into ``img``
    (BGR, wide enough); returns the y of the axis."""
    bins = ymap.bins()
    rows = sorted({b["row"] for b in bins})
    metres = max((b["metre"] for b in bins), default=0) + 1
    top = peak_counts(ymap)
    cw, lh = layout.cell_w, layout.lane_h
    strip_h = 2 * lh + layout.row_gap
    by_cell = {(b["row"], b["metre"]): b for b in bins}
    for r, row in enumerate(rows):
        y0 = top_y + r * strip_h
        _text(
            img, row, (6 if not layout.lane_names else 16, y0 + lh + 6), layout.row_font, BLACK, 2
        )
        for lane, kind in enumerate(("picked", "left")):
            y = y0 + lane * lh
            if layout.lane_names:
                _text(img, kind, (100, y + 20), 0.42, GREY)
            for m in range(metres):
                cell = by_cell.get((row, m))
                x = layout.left + m * cw
                if cell is None:
                    cv2.rectangle(img, (x, y), (x + cw, y + lh), (250, 250, 250), -1)
                    continue
                v = int(cell[kind])
                cv2.rectangle(img, (x, y), (x + cw, y + lh), _ramp(kind, v, top[kind]), -1)
                if v and cw >= layout.min_number_w:
                    dark = top[kind] and v / top[kind] > 0.55
                    at = (x + cw // 2 - 6, y + lh // 2 + 5)
                    _text(img, str(v), at, layout.cell_font, WHITE if dark else BLACK)
            cv2.rectangle(img, (layout.left, y), (layout.left + metres * cw, y + lh), GREY, 1)
    # The metre axis under the last row.
    ya = top_y + len(rows) * strip_h - layout.row_gap + 4
    step = max(1, math.ceil(metres / (16 if layout.lane_names else 6)))
    for m in range(0, metres + 1, step):
        x = layout.left + m * cw
        cv2.line(img, (x, ya), (x, ya + 6), BLACK, 1)
        _text(img, f"{m} m", (x - 10, ya + 20), 0.4)
    return ya


def peak_counts(ymap: YieldMap) -> dict[str, int]:
    """The largest count of a metre, picked and left (the top of each colour ramp)."""
    bins = ymap.bins()
    return {k: max((b[k] for b in bins), default=0) for k in RAMPS}


def draw(ymap: YieldMap, title: str) -> npt.NDArray[np.uint8]:
    """The picture (BGR)."""
    bins = ymap.bins()
    rows = len({b["row"] for b in bins})
    metres = max((b["metre"] for b in bins), default=0) + 1
    width = LEFT_MARGIN + metres * CELL_W + RIGHT_MARGIN
    height = TOP + rows * (2 * LANE_H + ROW_GAP) + 150
    img = np.full((height, max(width, 900), 3), 255, np.uint8)
    _text(img, title, (16, 28), 0.65, BLACK, 2)
    _text(img, "metres along the row (m); cell = berries in that metre", (16, 50), 0.45, GREY)
    ya = draw_strips(img, ymap, TOP)
    _legend(img, ya + 40, peak_counts(ymap))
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
