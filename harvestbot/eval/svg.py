"""Small inline-SVG charts for the evaluation report (no plotting library: plain SVG text)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from html import escape

#: Plot margins (px): left for the y labels, bottom for the x labels.
LEFT, RIGHT, TOP, BOTTOM = 52, 12, 44, 44
#: Legend entries are laid out in a row at this height (px) under the title.
LEGEND_Y = 32
#: A legend entry's width (px): the swatch and gap, plus this much per character (10 px font).
LEGEND_ITEM_PX, LEGEND_CHAR_PX = 18.0, 5.6


@dataclass
class Canvas:
    """An SVG drawing with a plot area and linear axes."""

    width: int
    height: int
    x_range: tuple[float, float]
    y_range: tuple[float, float]
    title: str = ""
    top: int = TOP  # plot area's top edge (px): more when the legend takes several rows
    parts: list[str] = field(default_factory=list)

    def px(self, x: float) -> float:
        """Plot x in pixels."""
        lo, hi = self.x_range
        return LEFT + (x - lo) / (hi - lo or 1.0) * (self.width - LEFT - RIGHT)

    def py(self, y: float) -> float:
        """Plot y in pixels (up is up)."""
        lo, hi = self.y_range
        return (
            self.height - BOTTOM - (y - lo) / (hi - lo or 1.0) * (self.height - self.top - BOTTOM)
        )

    def add(self, element: str) -> None:
        """Append raw SVG."""
        self.parts.append(element)

    def text(self, x: float, y: float, s: str, *, anchor: str = "middle", size: int = 11) -> None:
        """Text at pixel coordinates."""
        self.add(
            f'<text x="{x:.1f}" y="{y:.1f}" font-size="{size}" text-anchor="{anchor}">'
            f"{escape(s)}</text>"
        )

    def axes(self, x_label: str, y_label: str, y_ticks: Sequence[float], fmt: str = "{:g}") -> None:
        """Frame, horizontal grid lines at ``y_ticks`` and the axis labels."""
        x0, x1 = LEFT, self.width - RIGHT
        for t in y_ticks:
            y = self.py(t)
            self.add(f'<line x1="{x0}" y1="{y:.1f}" x2="{x1}" y2="{y:.1f}" stroke="#ddd"/>')
            self.text(x0 - 4, y + 4, fmt.format(t), anchor="end", size=10)
        self.add(
            f'<rect x="{x0}" y="{self.top}" width="{x1 - x0}" '
            f'height="{self.height - self.top - BOTTOM}" '
            'fill="none" stroke="#888"/>'
        )
        self.text((x0 + x1) / 2, self.height - 6, x_label)
        self.add(
            f'<text x="12" y="{(self.top + self.height - BOTTOM) / 2:.1f}" font-size="11" '
            f'text-anchor="middle" transform="rotate(-90 12 '
            f'{(self.top + self.height - BOTTOM) / 2:.1f})">{escape(y_label)}</text>'
        )
        if self.title:
            self.text(self.width / 2, 16, self.title, size=12)

    def legend(self, items: Sequence[tuple[str, str]], shapes: Sequence[str] = ()) -> None:
        """Swatches with labels in rows under the title (above the plot area); ``shapes`` gives
        an item the plot's marker (``o``, ``x``) instead of a square."""
        x, y = float(LEFT), float(LEGEND_Y)
        for k, (label, color) in enumerate(items):
            w = LEGEND_ITEM_PX + LEGEND_CHAR_PX * len(label)
            if x + w > self.width - RIGHT and x > LEFT:
                x, y = float(LEFT), y + 12
            shape = shapes[k] if k < len(shapes) else ""
            if shape:
                self.marker(x + 4.5, y - 3.5, color, shape)
            else:
                self.add(f'<rect x="{x:.1f}" y="{y - 8:.1f}" width="9" height="9" fill="{color}"/>')
            self.text(x + 12, y, label, anchor="start", size=10)
            x += w

    def marker(self, px: float, py: float, color: str, shape: str) -> None:
        """A scatter marker at pixel coordinates: ``x`` a cross, otherwise a circle."""
        if shape == "x":
            self.add(
                f'<path d="M{px - 4:.1f},{py - 4:.1f}L{px + 4:.1f},{py + 4:.1f}'
                f'M{px - 4:.1f},{py + 4:.1f}L{px + 4:.1f},{py - 4:.1f}" stroke="{color}" '
                'stroke-width="2"/>'
            )
        else:
            self.add(
                f'<circle cx="{px:.1f}" cy="{py:.1f}" r="3.5" fill="{color}" fill-opacity="0.6"/>'
            )

    def svg(self) -> str:
        """The finished SVG element."""
        return (
            f'<svg xmlns="http://www.w3.org/2000/svg" width="{self.width}" '
            f'height="{self.height}" viewBox="0 0 {self.width} {self.height}" '
            'font-family="sans-serif">' + "".join(self.parts) + "</svg>"
        )


#: Height (px) of the 9 px value labels above the bars.
VALUE_LABEL_PX = 10
#: A value label goes above a bar only when the bar is at least this wide (px): narrower
#: bars' labels would run into their neighbours'.
MIN_LABELLED_BAR_PX = 16.0


def grouped_bars(
    groups: Sequence[str],
    series: Sequence[tuple[str, str, Sequence[float]]],
    *,
    title: str,
    x_label: str,
    y_label: str,
    y_max: float = 100.0,
    intervals: Sequence[Sequence[tuple[float, float] | None]] | None = None,
    width: int = 560,
    height: int = 260,
) -> str:
    """Bars per group, one per series ``(label, colour, values)``; values above the bars when
    they fit. ``intervals`` (per series, per group: (low, high) or None) adds whiskers."""
    rows = _legend_rows([label for label, _, _ in series], width)
    # Room between the legend and the frame for the value labels of the tallest bars.
    top = TOP + 12 * rows + VALUE_LABEL_PX
    c = Canvas(width, height, (0.0, float(len(groups))), (0.0, y_max), title, top=top)
    c.axes(x_label, y_label, [y_max * k / 5 for k in range(6)], "{:.0f}")
    n = len(series)
    slot = 0.8 / max(1, n)
    for g, name in enumerate(groups):
        c.text(c.px(g + 0.5), height - BOTTOM + 14, name)
        for s, (_label, color, values) in enumerate(series):
            v = values[g]
            x0, x1 = c.px(g + 0.1 + s * slot), c.px(g + 0.1 + (s + 1) * slot)
            y = c.py(max(0.0, min(v, y_max)))
            c.add(
                f'<rect x="{x0:.1f}" y="{y:.1f}" width="{x1 - x0 - 1:.1f}" '
                f'height="{c.py(0) - y:.1f}" fill="{color}"/>'
            )
            label_y = y
            band = intervals[s][g] if intervals is not None else None
            if band is not None:
                xm = (x0 + x1 - 1) / 2
                lo, hi = (c.py(max(0.0, min(b, y_max))) for b in band)
                c.add(
                    f'<path d="M{xm:.1f},{lo:.1f}V{hi:.1f}M{xm - 3:.1f},{hi:.1f}H{xm + 3:.1f}'
                    f'M{xm - 3:.1f},{lo:.1f}H{xm + 3:.1f}" stroke="#222" stroke-width="1"/>'
                )
                label_y = min(label_y, hi)
            if x1 - x0 >= MIN_LABELLED_BAR_PX:
                c.text((x0 + x1) / 2, label_y - 3, f"{v:.0f}", size=9)
    c.legend([(label, color) for label, color, _ in series])
    return c.svg()


def _legend_rows(labels: Sequence[str], width: int) -> int:
    """Legend rows beyond the first that ``Canvas.legend`` will need for these labels."""
    x, rows = float(LEFT), 0
    for label in labels:
        w = LEGEND_ITEM_PX + LEGEND_CHAR_PX * len(label)
        if x + w > width - RIGHT and x > LEFT:
            x, rows = float(LEFT), rows + 1
        x += w
    return rows


def histograms(
    series: Sequence[tuple[str, str, Sequence[float]]],
    *,
    title: str,
    x_label: str,
    y_label: str = "share of the series' values (%)",
    bin_s: float = 1.0,
    width: int = 560,
    height: int = 240,
) -> str:
    """Step histograms (share of values per bin, %) of several series on one axis."""
    values = [v for _, _, vs in series for v in vs]
    if not values:
        c = Canvas(width, height, (0.0, 1.0), (0.0, 1.0), title)
        c.axes(x_label, y_label, [0.0, 1.0])
        c.text(width / 2, height / 2, "no data")
        return c.svg()
    lo = math.floor(min(values) / bin_s) * bin_s
    hi = math.ceil(max(values) / bin_s) * bin_s + bin_s
    bins = max(1, round((hi - lo) / bin_s))
    shares = []
    for _, _, vs in series:
        counts = [0] * bins
        for v in vs:
            counts[min(bins - 1, int((v - lo) / bin_s))] += 1
        shares.append([100.0 * k / max(1, len(vs)) for k in counts])
    top = max(max(s) for s in shares) * 1.15 or 1.0
    step = 10.0 if top > 40 else 5.0
    labels = [f"{label} (n={len(vs)}, median dashed)" for label, _, vs in series]
    rows = _legend_rows(labels, width)
    c = Canvas(width, height, (lo, hi), (0.0, top), title, top=TOP + 12 * rows)
    c.axes(x_label, y_label, [step * k for k in range(int(top // step) + 1)], "{:.0f}")
    for b in range(0, bins + 1, max(1, -(-bins // 10))):  # at most 11 labels
        c.text(c.px(lo + b * bin_s), height - BOTTOM + 14, f"{lo + b * bin_s:g}", size=10)
    for (_label, color, vs), share in zip(series, shares, strict=True):
        points = [f"{c.px(lo):.1f},{c.py(0):.1f}"]
        for b, s in enumerate(share):
            points.append(f"{c.px(lo + b * bin_s):.1f},{c.py(s):.1f}")
            points.append(f"{c.px(lo + (b + 1) * bin_s):.1f},{c.py(s):.1f}")
        points.append(f"{c.px(hi):.1f},{c.py(0):.1f}")
        c.add(
            f'<polyline points="{" ".join(points)}" fill="{color}" fill-opacity="0.18" '
            f'stroke="{color}" stroke-width="1.5"/>'
        )
        if vs:
            med = sorted(vs)[len(vs) // 2]
            c.add(
                f'<line x1="{c.px(med):.1f}" y1="{c.top}" x2="{c.px(med):.1f}" '
                f'y2="{c.py(0):.1f}" stroke="{color}" stroke-dasharray="4 3"/>'
            )
    c.legend([(label, color) for label, (_, color, _) in zip(labels, series, strict=True)])
    return c.svg()


def scatter(
    points: Sequence[tuple[float, float, str, str]],
    *,
    title: str,
    x_label: str,
    y_label: str,
    x_range: tuple[float, float],
    y_range: tuple[float, float],
    legend: Sequence[tuple[str, str, str]] = (),
    width: int = 420,
    height: int = 320,
) -> str:
    """Points ``(x, y, colour, shape)``; shape ``o`` (circle) or ``x`` (cross). The ranges are
    widened to round tick values; ``legend`` items are (label, colour, shape)."""
    rows = _legend_rows([label for label, _, _ in legend], width)
    xs, ys = nice_ticks(*x_range), nice_ticks(*y_range)
    c = Canvas(width, height, (xs[0], xs[-1]), (ys[0], ys[-1]), title, top=TOP + 12 * rows)
    c.axes(x_label, y_label, ys, "{:g}")
    for x in xs:
        c.text(c.px(x), height - BOTTOM + 14, f"{x:g}", size=10)
    for x, y, color, shape in points:
        c.marker(c.px(x), c.py(y), color, shape)
    c.legend([(label, color) for label, color, _ in legend], [shape for _, _, shape in legend])
    return c.svg()


def nice_ticks(lo: float, hi: float, count: int = 5) -> list[float]:
    """Round tick values (steps of 1, 2 or 5 times a power of ten) covering [lo, hi] in about
    ``count`` to ``count + 3`` intervals."""
    if hi <= lo:
        hi = lo + 1.0
    raw = (hi - lo) / (count + 2)
    power = 10 ** math.floor(math.log10(raw))
    step = next(m * power for m in (1, 2, 5, 10) if m * power >= raw)
    first = math.floor(lo / step) * step
    last = math.ceil(hi / step) * step
    return [round(first + k * step, 9) for k in range(round((last - first) / step) + 1)]
