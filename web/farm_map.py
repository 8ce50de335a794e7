"""The farm map panel: the whole topological map fitted to the panel, rows labelled, the base
and the tour ahead drawn large (an RGB image; no viser here, so it is tested as pixels)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.state import MapView, Snapshot

WIDTH_PX, HEIGHT_PX = 360, 250
MARGIN_PX = 34
LEGEND_PX = 22
#: Colours (RGB) with one meaning each; the legend under the map names them.
BACKGROUND = (248, 248, 244)
EDGE_RGB = (185, 185, 190)
ROW_RGB = (120, 120, 130)
AHEAD_RGB = (235, 120, 10)
DONE_RGB = (40, 160, 70)
BASE_RGB = (30, 90, 220)
STATION_RGB = (90, 60, 160)
TEXT_RGB = (40, 40, 40)
FONT = cv2.FONT_HERSHEY_SIMPLEX


class _Fit:
    """World metres -> panel pixels, keeping the aspect ratio (y up)."""

    def __init__(self, xs: list[float], ys: list[float], w: int, h: int) -> None:
        self.x0, self.y0 = min(xs), min(ys)
        span_x, span_y = max(max(xs) - self.x0, 1e-3), max(max(ys) - self.y0, 1e-3)
        self.k = min((w - 2 * MARGIN_PX) / span_x, (h - 2 * MARGIN_PX - LEGEND_PX) / span_y)
        self.ox = (w - self.k * span_x) / 2
        self.oy = (h - LEGEND_PX + self.k * span_y) / 2

    def __call__(self, x: float, y: float) -> tuple[int, int]:
        return (round(self.ox + (x - self.x0) * self.k), round(self.oy - (y - self.y0) * self.k))


def _text(img: npt.NDArray[np.uint8], text: str, at: tuple[int, int], rgb=TEXT_RGB) -> None:  # type: ignore[no-untyped-def]
    cv2.putText(img, text, at, FONT, 0.42, rgb, 1, cv2.LINE_AA)


def farm_map_image(
    m: MapView, snap: Snapshot, w: int = WIDTH_PX, h: int = HEIGHT_PX
) -> npt.NDArray[np.uint8]:
    """The map with its rows named, image areas done (green) and ahead (orange), the station and
    the base (a blue arrow at its pose)."""
    done = set(snap.progress.done_nodes) if snap.progress is not None else set()
    img = np.full((h, w, 3), BACKGROUND, np.uint8)
    nodes = {n: (x, y, kind) for n, x, y, kind in m.nodes}
    if not nodes:
        _text(img, "no map", (10, h // 2))
        return img
    x, y, yaw = snap.base_pose
    fit = _Fit([v[0] for v in nodes.values()] + [x], [v[1] for v in nodes.values()] + [y], w, h)
    px = {n: fit(v[0], v[1]) for n, v in nodes.items()}
    for a, b, _ in m.edges:
        if a in px and b in px:
            cv2.line(img, px[a], px[b], EDGE_RGB, 1, cv2.LINE_AA)
    labels: list[tuple[int, int, int, int]] = []  # the row names drawn so far (x0, y0, x1, y1)
    for name, start, end in m.rows:
        if start in px and end in px:
            cv2.line(img, px[start], px[end], ROW_RGB, 3, cv2.LINE_AA)
            _row_label(img, name, px[start], px[end], labels)
    ahead = set(snap.tour_ahead)
    for n, (_, _, kind) in nodes.items():
        if kind == "station":
            p = px[n]
            cv2.rectangle(img, (p[0] - 6, p[1] - 6), (p[0] + 6, p[1] + 6), STATION_RGB, -1)
            _text(img, "station", (p[0] + 9, p[1] + 4), STATION_RGB)
        elif kind == "image_area":
            rgb = AHEAD_RGB if n in ahead else DONE_RGB if n in done else EDGE_RGB
            cv2.circle(img, px[n], 5 if n in ahead or n in done else 3, rgb, -1, cv2.LINE_AA)
    if snap.base_node in px:
        cv2.circle(img, px[snap.base_node], 9, AHEAD_RGB, 2, cv2.LINE_AA)
    _arrow(img, fit(x, y), yaw)
    _legend(img, h)
    return img


def _row_label(
    img: npt.NDArray[np.uint8],
    name: str,
    a: tuple[int, int],
    b: tuple[int, int],
    placed: list[tuple[int, int, int, int]],
) -> None:
    """A row's name beside its line: above the top end of a row that runs up the panel (or below
    its bottom end), left of a row that runs across; the first place, a line further out at a
    time, that overlaps no name drawn before (rows a metre or two apart are closer together
    than their names are wide)."""
    (tw, th), _ = cv2.getTextSize(name, FONT, 0.42, 1)
    step = th + 3
    if abs(b[1] - a[1]) >= abs(b[0] - a[0]):  # up the panel: centred above or below its ends
        top, bottom = min(a, b, key=lambda p: p[1]), max(a, b, key=lambda p: p[1])
        x = top[0] - tw // 2
        ys = [top[1] - 8 - k * step for k in range(4)] + [
            bottom[1] + th + 8 + k * step for k in range(4)
        ]
    else:
        left = min(a, b)
        x = left[0] - tw - 6
        ys = [left[1] + 4 + k * step for k in (0, -1, 1, -2, 2)]
    x = min(max(x, 2), img.shape[1] - tw - 2)
    bottom_y = img.shape[0] - LEGEND_PX
    y = next(
        (
            y
            for y in ys
            if th <= y <= bottom_y
            and not any(
                x < x1 and x0 < x + tw and y - th < y1 and y0 < y + 2 for x0, y0, x1, y1 in placed
            )
        ),
        None,
    )
    if y is None:
        return  # no room: the row line alone (the legend and the tour name the rows too)
    placed.append((x, y - th, x + tw, y + 2))
    _text(img, name, (x, y))


def _arrow(img: npt.NDArray[np.uint8], p: tuple[int, int], yaw: float) -> None:
    """The base: a filled arrow 22 px long pointing along its heading."""
    c, s = math.cos(yaw), -math.sin(yaw)  # image y points down
    pts = [(13, 0), (-9, 8), (-4, 0), (-9, -8)]
    poly = np.array([(p[0] + c * u - s * v, p[1] + s * u + c * v) for u, v in pts], np.int32)
    cv2.fillPoly(img, [poly], BASE_RGB, cv2.LINE_AA)
    cv2.polylines(img, [poly], True, (255, 255, 255), 1, cv2.LINE_AA)


def _legend(img: npt.NDArray[np.uint8], h: int) -> None:
    y = h - 8
    x = 6
    for label, rgb in (("base", BASE_RGB), ("ahead", AHEAD_RGB), ("done", DONE_RGB),
                       ("not on tour", EDGE_RGB), ("station", STATION_RGB)):  # fmt: skip
        cv2.circle(img, (x + 5, y - 4), 5, rgb, -1, cv2.LINE_AA)
        _text(img, label, (x + 13, y))
        x += 22 + cv2.getTextSize(label, FONT, 0.42, 1)[0][0]
