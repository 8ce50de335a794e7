"""Figure furniture for the PNGs the command line writes (OpenCV, BGR): a title, axes with ticks and
units, a legend, and labels placed where they do not collide. ``scene draw``, ``plan --png`` and
``map draw`` share it so every picture explains itself.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt

Image = npt.NDArray[np.uint8]
BGR = tuple[int, int, int]
INK: BGR = (40, 40, 40)
GRID: BGR = (225, 225, 225)
FONT = cv2.FONT_HERSHEY_SIMPLEX
#: Font scales: title, axis labels and legend, tick numbers and small labels.
TITLE, LABEL, SMALL = 0.55, 0.42, 0.36


def canvas(width: int, height: int, shade: int = 255) -> Image:
    """A blank image."""
    return np.full((height, width, 3), shade, np.uint8)


def text_size(text: str, scale: float = LABEL) -> tuple[int, int]:
    """Width and height (above the baseline) of ``text`` in pixels."""
    (w, h), _ = cv2.getTextSize(text, FONT, scale, 1)
    return int(w), int(h)


def put(
    img: Image, text: str, org: tuple[int, int], scale: float = LABEL, colour: BGR = INK
) -> None:
    """Anti-aliased text with its baseline starting at ``org``."""
    cv2.putText(img, text, org, FONT, scale, colour, 1, cv2.LINE_AA)


def title(img: Image, text: str, subtitle: str | None = None) -> None:
    """The figure's title (and a smaller line under it) at the top left."""
    put(img, text, (10, 22), TITLE)
    if subtitle:
        put(img, subtitle, (10, 40), SMALL, (90, 90, 90))


def nice_step(span: float, ticks: int = 6) -> float:
    """A round tick spacing (1, 2 or 5 times a power of ten) giving about ``ticks`` ticks."""
    raw = abs(span) / max(ticks, 1) or 1.0
    power = 10.0 ** math.floor(math.log10(raw))
    return next(m * power for m in (1.0, 2.0, 5.0, 10.0) if m * power >= raw)


@dataclass(frozen=True)
class Axes:
    """A plot area (pixels) showing the data range x_lo..x_hi, y_lo..y_hi; ``y_up`` False puts
    y_lo at the top (time running downwards)."""

    left: int
    top: int
    width: int
    height: int
    x_lo: float
    x_hi: float
    y_lo: float
    y_hi: float
    y_up: bool = True

    def px(self, x: float, y: float) -> tuple[int, int]:
        """The pixel of data point (x, y)."""
        u = self.left + (x - self.x_lo) / (self.x_hi - self.x_lo) * self.width
        f = (y - self.y_lo) / (self.y_hi - self.y_lo)
        v = self.top + (1.0 - f if self.y_up else f) * self.height
        return round(u), round(v)

    @property
    def bottom(self) -> int:
        return self.top + self.height

    @property
    def right(self) -> int:
        return self.left + self.width


def draw_axes(
    img: Image, ax: Axes, x_label: str, y_label: str, *, x_ticks: bool = True, grid: bool = True
) -> None:
    """Frame, ticks with numbers and axis labels (with their units) around ``ax``."""
    for value in _ticks(ax.y_lo, ax.y_hi):
        _, v = ax.px(ax.x_lo, value)
        if grid:
            cv2.line(img, (ax.left, v), (ax.right, v), GRID, 1)
        cv2.line(img, (ax.left - 4, v), (ax.left, v), INK, 1)
        label = _number(value)
        w, h = text_size(label, SMALL)
        put(img, label, (ax.left - 7 - w, v + h // 2), SMALL)
    if x_ticks:
        for value in _ticks(ax.x_lo, ax.x_hi):
            u, _ = ax.px(value, ax.y_lo)
            if grid:
                cv2.line(img, (u, ax.top), (u, ax.bottom), GRID, 1)
            cv2.line(img, (u, ax.bottom), (u, ax.bottom + 4), INK, 1)
            label = _number(value)
            w, h = text_size(label, SMALL)
            put(img, label, (u - w // 2, ax.bottom + 8 + h), SMALL)
        w, h = text_size(x_label)
        put(img, x_label, (ax.left + (ax.width - w) // 2, ax.bottom + 20 + 2 * h))
    cv2.rectangle(img, (ax.left, ax.top), (ax.right, ax.bottom), (150, 150, 150), 1)
    put(img, y_label, (ax.left, ax.top - 6))


def _ticks(lo: float, hi: float) -> list[float]:
    a, b = min(lo, hi), max(lo, hi)
    step = nice_step(b - a)
    first = math.ceil(a / step - 1e-9) * step
    return [first + i * step for i in range(int((b - first) / step + 1e-9) + 1)]


def _number(value: float) -> str:
    return f"{value:.0f}" if abs(value - round(value)) < 1e-9 else f"{value:g}"


Mark = Literal["line", "arrow", "dot", "ring", "box", "outline"]


@dataclass(frozen=True)
class LegendEntry:
    """One legend line: a mark of ``colour`` and what it means."""

    label: str
    colour: BGR
    mark: Mark = "dot"


def legend_size(entries: Sequence[LegendEntry], heading: str = "legend") -> tuple[int, int]:
    """Width and height the legend needs."""
    width = max(text_size(e.label, SMALL)[0] for e in entries) + 40
    return max(width, text_size(heading)[0] + 12), 24 + 17 * len(entries)


def draw_legend(
    img: Image, entries: Sequence[LegendEntry], origin: tuple[int, int], heading: str = "legend"
) -> None:
    """A boxed legend with its top left corner at ``origin``."""
    x, y = origin
    w, h = legend_size(entries, heading)
    cv2.rectangle(img, (x, y), (x + w, y + h), (190, 190, 190), 1)
    put(img, heading, (x + 6, y + 15))
    for i, e in enumerate(entries):
        cy = y + 30 + 17 * i
        _mark(img, e, (x + 8, cy))
        put(img, e.label, (x + 34, cy + 4), SMALL)


def _mark(img: Image, e: LegendEntry, at: tuple[int, int]) -> None:
    x, y = at
    c = e.colour
    if e.mark == "line":
        cv2.line(img, (x, y), (x + 20, y), c, 2, cv2.LINE_AA)
    elif e.mark == "arrow":
        cv2.arrowedLine(img, (x, y), (x + 20, y), c, 2, cv2.LINE_AA, tipLength=0.4)
    elif e.mark == "dot":
        cv2.circle(img, (x + 10, y), 5, c, -1, cv2.LINE_AA)
    elif e.mark == "ring":
        cv2.circle(img, (x + 10, y), 6, c, 2, cv2.LINE_AA)
    elif e.mark == "box":
        cv2.rectangle(img, (x + 2, y - 6), (x + 18, y + 6), c, -1)
    else:
        cv2.rectangle(img, (x + 2, y - 6), (x + 18, y + 6), c, 1)


#: Margins of ``stacked_figure``: left (y ticks), top (title), bottom (x ticks and label).
LEFT_PX, TOP_PX, BOTTOM_PX = 70, 64, 58


@dataclass(frozen=True)
class Panel:
    """One panel of a ``stacked_figure``: its height in pixels and its y range."""

    height: int
    y_lo: float
    y_hi: float
    y_up: bool = True


def stacked_figure(
    plot_width: int,
    x_range: tuple[float, float],
    panels: Sequence[Panel],
    entries: Sequence[LegendEntry],
    gap: int = 74,
) -> tuple[Image, list[Axes]]:
    """A canvas with panels stacked on one x axis (top to bottom) and the legend drawn in a column
    on the right; returns the image and each panel's axes (``title`` and ``draw_axes`` are the
    caller's)."""
    legend_w, legend_h = legend_size(entries)
    stack_h = sum(p.height for p in panels) + gap * (len(panels) - 1)
    img = canvas(LEFT_PX + plot_width + 30 + legend_w, TOP_PX + max(stack_h, legend_h) + BOTTOM_PX)
    axes: list[Axes] = []
    top = TOP_PX
    for p in panels:
        axes.append(Axes(LEFT_PX, top, plot_width, p.height, *x_range, p.y_lo, p.y_hi, p.y_up))
        top += p.height + gap
    draw_legend(img, entries, (LEFT_PX + plot_width + 20, TOP_PX))
    return img, axes


@dataclass
class LabelPlacer:
    """Places labels beside their anchors where they overlap neither each other nor the areas
    given in ``taken``; a label that fits nowhere is left out and counted."""

    img: Image
    taken: list[tuple[int, int, int, int]] = field(default_factory=list)
    left_out: int = 0

    def place(
        self, text: str, anchor: tuple[int, int], scale: float = SMALL, colour: BGR = INK
    ) -> bool:
        """Draw ``text`` near ``anchor`` in the first free spot; False if none is free."""
        w, h = text_size(text, scale)
        ax, ay = anchor
        h_img, w_img = self.img.shape[:2]
        for dx, dy in (
            (6, -6),
            (6, h + 6),
            (-w - 6, -6),
            (-w - 6, h + 6),
            (-w // 2, -9),
            (-w // 2, h + 9),
            (6, -h - 12),
            (-w - 6, -h - 12),
        ):
            x, y = ax + dx, ay + dy
            box = (x - 1, y - h - 1, x + w + 1, y + 3)
            if box[0] < 0 or box[1] < 0 or box[2] >= w_img or box[3] >= h_img:
                continue
            if any(_overlap(box, t) for t in self.taken):
                continue
            self.taken.append(box)
            put(self.img, text, (x, y), scale, colour)
            return True
        self.left_out += 1
        return False


def _overlap(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]
