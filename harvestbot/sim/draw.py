"""Schematic drawings of a scene: a front view (x-z, as the camera sees it) above a top view (x-y),
berries coloured by ripeness, leaves green, the gutter grey, peduncles as lines; title, axes in mm
and a legend (``harvestbot.core.figure``).
"""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.core import figure
from harvestbot.sim.scene import BerrySpec, Scene

Image = npt.NDArray[np.uint8]


def ripeness_bgr(ripeness: float) -> tuple[int, int, int]:
    """A display colour for a ripeness score: green -> white -> red (BGR)."""
    stops = [
        (0.0, (60, 160, 60)),  # green
        (0.4, (200, 230, 220)),  # white
        (0.7, (70, 140, 240)),  # turning (orange)
        (1.0, (40, 30, 200)),  # red
    ]
    for (r0, c0), (r1, c1) in itertools.pairwise(stops):
        if ripeness <= r1:
            t = (ripeness - r0) / (r1 - r0)
            return tuple(int(a + (b - a) * t) for a, b in zip(c0, c1, strict=True))  # type: ignore[return-value]
    return stops[-1][1]


_LEAF: figure.BGR = (70, 140, 50)
_STEM: figure.BGR = (40, 110, 40)
_TANGLED: figure.BGR = (0, 140, 255)


def _legend() -> list[figure.LegendEntry]:
    return [
        figure.LegendEntry("ripe berry (red)", ripeness_bgr(1.0), "dot"),
        figure.LegendEntry("turning berry", ripeness_bgr(0.7), "dot"),
        figure.LegendEntry("unripe berry (green/white)", ripeness_bgr(0.2), "dot"),
        figure.LegendEntry("marked target (black ring)", (0, 0, 0), "ring"),
        figure.LegendEntry("tangled with another", _TANGLED, "ring"),
        figure.LegendEntry("peduncle", _STEM, "line"),
        figure.LegendEntry("leaf", _LEAF, "box"),
        figure.LegendEntry("table (gutter)", (160, 160, 160), "box"),
    ]


def draw_scene(scene: Scene, px_per_mm: float = 0.6) -> Image:
    """The front view (x-z, as the camera sees it) above the top view (x-y, the robot below),
    with a title, axes in mm and a legend, as one BGR image."""
    t = scene.table
    x0, x1 = t.x_start_mm - 40, t.x_end_mm + 40
    fz0, fz1 = 100.0, t.top_z_mm + 120
    ty0, ty1 = 150.0, t.front_y_mm + t.depth_mm + 20
    k = px_per_mm
    img, (front, top) = figure.stacked_figure(
        round((x1 - x0) * k),
        (x0, x1),
        [
            figure.Panel(round((fz1 - fz0) * k), fz0, fz1),
            figure.Panel(round((ty1 - ty0) * k), ty0, ty1),
        ],
        _legend(),
    )
    figure.draw_axes(img, front, "x (mm, along the row)", "front view: z (mm, up)")
    figure.draw_axes(img, top, "x (mm, along the row)", "top view: y (mm, from the robot)")
    cv2.rectangle(
        img,
        front.px(t.x_start_mm, t.top_z_mm),
        front.px(t.x_end_mm, t.top_z_mm - t.thickness_mm),
        (160, 160, 160),
        -1,
    )
    cv2.rectangle(
        img, top.px(t.x_start_mm, t.front_y_mm), top.px(t.x_end_mm, ty1 - 20), (175, 175, 175), -1
    )
    # Leaves first so berries stay visible on top of them.
    for leaf in scene.leaves():
        cx, cy, cz = leaf.center_mm
        axes = (max(1, int(leaf.size_mm[0] * k / 2)), max(1, int(leaf.size_mm[1] * k / 2)))
        cv2.ellipse(img, top.px(cx, cy), axes, leaf.yaw_deg, 0, 360, _LEAF, -1)
        flat = max(1, int(axes[1] * abs(np.sin(np.radians(leaf.pitch_deg))) + 2))
        cv2.ellipse(img, front.px(cx, cz), (axes[0], flat), 0, 0, 360, _LEAF, -1)
    # Far berries first in the front view (painter's order by y), near berries on top.
    for berry in sorted(scene.berries(), key=lambda b: -b.center_mm[1]):
        _draw_berry(img, front, top, berry, k)
    ripe = sum(1 for b in scene.berries() if b.ripe)
    figure.title(
        img,
        f"Scene {scene.name}: {len(scene.berries())} berries ({ripe} ripe), sunlight "
        f"{scene.sunlight:.0f}",
        "front view as the camera sees it (above); top view with the robot below it",
    )
    return img


def _draw_berry(img: Image, front: figure.Axes, top: figure.Axes, b: BerrySpec, k: float) -> None:
    colour = ripeness_bgr(b.ripeness)
    cx, cy, cz = b.center_mm
    ax, ay, az = b.peduncle.anchor_mm
    top_of_berry = cz + 0.4 * b.length_mm
    cv2.line(img, front.px(ax, az), front.px(cx, top_of_berry), _STEM, 1, cv2.LINE_AA)
    cv2.line(img, top.px(ax, ay), top.px(cx, cy), _STEM, 1, cv2.LINE_AA)
    r = max(2, int(b.diameter_mm * k / 2))
    half_len = max(2, int(b.length_mm * k / 2))
    centre = front.px(cx, cz - 0.1 * b.length_mm)
    cv2.ellipse(img, centre, (r, half_len), 0, 0, 360, colour, -1, cv2.LINE_AA)
    cv2.circle(img, top.px(cx, cy), r, colour, -1, cv2.LINE_AA)
    outline = (0, 0, 0) if b.target else (90, 90, 90)
    cv2.circle(img, top.px(cx, cy), r, outline, 2 if b.target else 1, cv2.LINE_AA)
    if b.tangled_with:
        cv2.circle(img, top.px(cx, cy), r + 3, _TANGLED, 1, cv2.LINE_AA)
