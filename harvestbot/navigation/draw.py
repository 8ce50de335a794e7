"""A top view of a map as an image: nodes coloured by kind, edges by action, arrows for direction.

Returns a BGR ``numpy`` array; writing it to a file is the caller's business.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from harvestbot.core import figure
from harvestbot.navigation.model import EdgeAction, NodeKind, TopoMap

#: BGR colours.
ACTION_COLOURS: dict[EdgeAction, tuple[int, int, int]] = {
    EdgeAction.FORWARD: (60, 160, 40),
    EdgeAction.SIDEWAYS: (200, 120, 0),
    EdgeAction.REVERSE: (30, 30, 220),
    EdgeAction.FREE: (150, 150, 150),
    EdgeAction.DOCK: (160, 0, 160),
}
KIND_COLOURS: dict[NodeKind, tuple[int, int, int]] = {
    NodeKind.STATION: (0, 0, 200),
    NodeKind.GATEWAY: (0, 140, 255),
    NodeKind.ROW_END: (0, 0, 0),
    NodeKind.IMAGE_AREA: (40, 170, 40),
    NodeKind.WAYPOINT: (120, 120, 120),
}
#: Margins around the plot: left (y ticks), top (title), bottom (x ticks and label), and the
#: legend's column on the right.
LEFT_PX, TOP_PX, BOTTOM_PX, RIGHT_PX = 70, 70, 55, 30


ARROW_TIP_PX = 9.0
#: ``fit_scale``'s default and the largest drawing side it aims for.
DEFAULT_PX_PER_M = 40.0
FIT_SIDE_PX = 2400


def fit_scale(tmap: TopoMap) -> float:
    """The default scale: 40 px per m, less for a farm whose larger side would not fit in
    ``FIT_SIDE_PX`` (never under 1)."""
    xs = [n.x_m for n in tmap.nodes()] or [0.0]
    ys = [n.y_m for n in tmap.nodes()] or [0.0]
    extent = max(max(xs) - min(xs), max(ys) - min(ys)) + 2.0
    return max(1.0, min(DEFAULT_PX_PER_M, math.floor(FIT_SIDE_PX / extent)))


def draw_map(tmap: TopoMap, px_per_m: float = 40.0, labels: bool = True) -> NDArray[np.uint8]:
    """Draw ``tmap`` at ``px_per_m`` with a title, axes in metres and a legend; world +y up.

    Labels (station, gateways and waypoints by name, each row by its id beside its start) are
    placed where they do not collide; any left out for lack of room are counted in the subtitle.
    """
    nodes = list(tmap.nodes())
    xs = [n.x_m for n in nodes]
    ys = [n.y_m for n in nodes]
    x0, x1, y0, y1 = min(xs) - 1.0, max(xs) + 1.0, min(ys) - 1.0, max(ys) + 1.0
    entries = _legend_entries()
    legend_w, legend_h = figure.legend_size(entries, "edges / nodes")
    plot_w, plot_h = round((x1 - x0) * px_per_m), round((y1 - y0) * px_per_m)
    w = LEFT_PX + plot_w + RIGHT_PX + legend_w + 10
    h = TOP_PX + max(plot_h, legend_h) + BOTTOM_PX
    if w * h > 40_000_000:
        raise ValueError(f"drawing would be {w}x{h} px; use a smaller scale")
    img = figure.canvas(w, h)
    ax = figure.Axes(LEFT_PX, TOP_PX, plot_w, plot_h, x0, x1, y0, y1)
    figure.draw_axes(img, ax, "x (m, map frame)", "y (m)")

    def px(x_m: float, y_m: float) -> tuple[int, int]:
        return ax.px(x_m, y_m)

    # In-row edges last, so that edges passing along a row (skipping nodes) do not hide it.
    for e in sorted(tmap.edges(), key=lambda e: e.row is not None):
        a, b = tmap.node(e.source), tmap.node(e.target)
        pa, pb = np.array(px(a.x_m, a.y_m), float), np.array(px(b.x_m, b.y_m), float)
        colour = ACTION_COLOURS[e.action]
        # Arrow heads of at most ARROW_TIP_PX, so long headland edges do not grow huge ones.
        length_px = float(np.linalg.norm(pb - pa)) or 1.0
        if tmap.is_one_way(e):
            tip = min(0.25, ARROW_TIP_PX / length_px)
            cv2.arrowedLine(img, _pt(pa), _pt(pb), colour, 2, cv2.LINE_AA, tipLength=tip)
        else:
            # Two-way: each direction drawn as a half arrow from its source to the midpoint.
            normal = np.array([pb[1] - pa[1], pa[0] - pb[0]])
            norm = float(np.linalg.norm(normal)) or 1.0
            shift = normal / norm * 3.0
            mid = (pa + pb) / 2 + shift
            tip = min(0.3, 2 * ARROW_TIP_PX / length_px)
            cv2.arrowedLine(img, _pt(pa + shift), _pt(mid), colour, 1, cv2.LINE_AA, tipLength=tip)
            cv2.line(img, _pt(mid), _pt(pb + shift), colour, 1, cv2.LINE_AA)
    placer = figure.LabelPlacer(img)
    legend_at = (LEFT_PX + plot_w + RIGHT_PX, TOP_PX)
    placer.taken.append(
        (legend_at[0], legend_at[1], legend_at[0] + legend_w, legend_at[1] + legend_h)
    )
    for n in nodes:
        radius = 7 if n.kind in (NodeKind.STATION, NodeKind.GATEWAY) else 4
        x, y = px(n.x_m, n.y_m)
        cv2.circle(img, (x, y), radius, KIND_COLOURS[n.kind], -1, cv2.LINE_AA)
        placer.taken.append((x - radius, y - radius, x + radius, y + radius))
    if labels:
        for n in nodes:
            if n.row is None:
                placer.place(n.name, px(n.x_m, n.y_m), figure.LABEL)
        for row in tmap.rows.values():
            start = tmap.node(row.start)
            placer.place(row.row_id, px(start.x_m, start.y_m), figure.LABEL, (0, 90, 0))
    figure.draw_legend(img, entries, legend_at, "edges / nodes")
    omitted = f"; {placer.left_out} labels left out for lack of room" if placer.left_out else ""
    figure.title(
        img,
        f"Map {tmap.name}: {len(nodes)} nodes, {len(tmap.rows)} rows",
        f"top view, {px_per_m:g} px per m; arrows: one-way (thick) and each way of a two-way edge"
        f"{omitted}",
    )
    return img


def _legend_entries() -> list[figure.LegendEntry]:
    edges = [figure.LegendEntry(f"{a.value} edge", c, "line") for a, c in ACTION_COLOURS.items()]
    kinds = [figure.LegendEntry(k.value, c, "dot") for k, c in KIND_COLOURS.items()]
    return [
        *edges,
        *kinds,
        figure.LegendEntry("row1: a row's id, at its start", (0, 90, 0), "outline"),
    ]


def _pt(p: NDArray[np.float64]) -> tuple[int, int]:
    return round(float(p[0])), round(float(p[1]))
