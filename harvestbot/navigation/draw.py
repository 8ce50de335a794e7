"""A top view of a map as an image: nodes coloured by kind, edges by action, arrows for direction.

Returns a BGR ``numpy`` array; writing it to a file is the caller's business.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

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
MARGIN_PX = 60
LEGEND_PX = 130


def draw_map(tmap: TopoMap, px_per_m: float = 40.0, labels: bool = True) -> NDArray[np.uint8]:
    """Draw ``tmap`` at ``px_per_m``; world +y points up in the image."""
    nodes = list(tmap.nodes())
    xs = [n.x_m for n in nodes]
    ys = [n.y_m for n in nodes]
    x0, x1, y0, y1 = min(xs), max(xs), min(ys), max(ys)
    w = int((x1 - x0) * px_per_m) + 2 * MARGIN_PX + LEGEND_PX
    h = int((y1 - y0) * px_per_m) + 2 * MARGIN_PX
    if w * h > 40_000_000:
        raise ValueError(f"drawing would be {w}x{h} px; use a smaller scale")
    img = np.full((h, w, 3), 255, np.uint8)

    def px(x_m: float, y_m: float) -> tuple[int, int]:
        return (
            round(MARGIN_PX + (x_m - x0) * px_per_m),
            round(h - MARGIN_PX - (y_m - y0) * px_per_m),
        )

    for e in tmap.edges():
        a, b = tmap.node(e.source), tmap.node(e.target)
        pa, pb = np.array(px(a.x_m, a.y_m), float), np.array(px(b.x_m, b.y_m), float)
        colour = ACTION_COLOURS[e.action]
        if tmap.is_one_way(e):
            cv2.arrowedLine(img, _pt(pa), _pt(pb), colour, 2, cv2.LINE_AA, tipLength=0.25)
        else:
            # Two-way: each direction drawn as a half arrow from its source to the midpoint.
            normal = np.array([pb[1] - pa[1], pa[0] - pb[0]])
            norm = float(np.linalg.norm(normal)) or 1.0
            shift = normal / norm * 3.0
            mid = (pa + pb) / 2 + shift
            cv2.arrowedLine(img, _pt(pa + shift), _pt(mid), colour, 1, cv2.LINE_AA, tipLength=0.3)
            cv2.line(img, _pt(mid), _pt(pb + shift), colour, 1, cv2.LINE_AA)
    for n in nodes:
        radius = 7 if n.kind in (NodeKind.STATION, NodeKind.GATEWAY) else 4
        cv2.circle(img, px(n.x_m, n.y_m), radius, KIND_COLOURS[n.kind], -1, cv2.LINE_AA)
        if labels and n.kind is not NodeKind.IMAGE_AREA:
            x, y = px(n.x_m, n.y_m)
            cv2.putText(img, n.name, (x + 6, y - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1)
    lx = w - LEGEND_PX + 10
    for i, (action, colour) in enumerate(ACTION_COLOURS.items()):
        y = 20 + 18 * i
        cv2.line(img, (lx, y), (lx + 24, y), colour, 2)
        cv2.putText(img, action.value, (lx + 30, y + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1)
    for i, (kind, colour) in enumerate(KIND_COLOURS.items()):
        y = 130 + 18 * i
        cv2.circle(img, (lx + 12, y), 5, colour, -1)
        cv2.putText(img, kind.value, (lx + 30, y + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1)
    cv2.putText(img, tmap.name, (10, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
    return img


def _pt(p: NDArray[np.float64]) -> tuple[int, int]:
    return round(float(p[0])), round(float(p[1]))
