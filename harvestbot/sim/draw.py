"""Schematic drawings of a scene: a front view (x-z, as the camera sees it) above a top view (x-y),
berries coloured by ripeness, leaves green, the gutter grey, peduncles as lines.
"""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import numpy.typing as npt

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


class _View:
    """Maps two scene axes (mm) onto an image panel with a margin."""

    def __init__(
        self,
        lo: tuple[float, float],
        hi: tuple[float, float],
        px_per_mm: float,
        flip_vertical: bool,
    ) -> None:
        self.lo, self.hi, self.k, self.flip = lo, hi, px_per_mm, flip_vertical
        self.size = (int((hi[0] - lo[0]) * px_per_mm) + 1, int((hi[1] - lo[1]) * px_per_mm) + 1)

    def px(self, a: float, b: float) -> tuple[int, int]:
        u = (a - self.lo[0]) * self.k
        v = (b - self.lo[1]) * self.k
        if self.flip:
            v = self.size[1] - 1 - v
        return round(u), round(v)


def draw_scene(scene: Scene, px_per_mm: float = 0.6) -> Image:
    """Render the front view above the top view as one BGR image."""
    t = scene.table
    x0, x1 = t.x_start_mm - 40, t.x_end_mm + 40
    front = _View((x0, 100.0), (x1, t.top_z_mm + 120), px_per_mm, flip_vertical=True)
    top = _View((x0, 150.0), (x1, t.front_y_mm + t.depth_mm + 20), px_per_mm, flip_vertical=True)
    w = front.size[0]
    title_h = 28
    panel_front = np.full((front.size[1], w, 3), 245, np.uint8)
    panel_top = np.full((top.size[1], w, 3), 245, np.uint8)

    # Gutter.
    cv2.rectangle(
        panel_front,
        front.px(t.x_start_mm, t.top_z_mm),
        front.px(t.x_end_mm, t.top_z_mm - t.thickness_mm),
        (150, 150, 150),
        -1,
    )
    cv2.rectangle(
        panel_top,
        top.px(t.x_start_mm, t.front_y_mm),
        top.px(t.x_end_mm, t.front_y_mm + t.depth_mm),
        (170, 170, 170),
        -1,
    )
    # Leaves first so berries stay visible on top of them.
    for leaf in scene.leaves():
        cx, cy, cz = leaf.center_mm
        axes = (
            max(1, int(leaf.size_mm[0] * px_per_mm / 2)),
            max(1, int(leaf.size_mm[1] * px_per_mm / 2)),
        )
        cv2.ellipse(panel_top, top.px(cx, cy), axes, leaf.yaw_deg, 0, 360, (70, 140, 50), -1)
        flat = max(1, int(axes[1] * abs(np.sin(np.radians(leaf.pitch_deg))) + 2))
        cv2.ellipse(panel_front, front.px(cx, cz), (axes[0], flat), 0, 0, 360, (70, 140, 50), -1)
    # Far berries first in the front view (painter's order by y), near berries on top.
    berries = sorted(scene.berries(), key=lambda b: -b.center_mm[1])
    for berry in berries:
        _draw_berry(panel_front, panel_top, front, top, berry, px_per_mm)
    img = np.vstack(
        [
            _titled(
                panel_front,
                f"{scene.name}: front view (x-z)  sunlight {scene.sunlight:.0f}",
                title_h,
            ),
            _titled(panel_top, "top view (x-y, robot at the bottom)", title_h),
        ]
    )
    return img


def _draw_berry(pf: Image, pt: Image, front: _View, top: _View, b: BerrySpec, k: float) -> None:
    colour = ripeness_bgr(b.ripeness)
    cx, cy, cz = b.center_mm
    ax, ay, az = b.peduncle.anchor_mm
    top_of_berry = cz + 0.4 * b.length_mm
    cv2.line(pf, front.px(ax, az), front.px(cx, top_of_berry), (40, 110, 40), 1, cv2.LINE_AA)
    cv2.line(pt, top.px(ax, ay), top.px(cx, cy), (40, 110, 40), 1, cv2.LINE_AA)
    r = max(2, int(b.diameter_mm * k / 2))
    half_len = max(2, int(b.length_mm * k / 2))
    cv2.ellipse(
        pf, front.px(cx, cz - 0.1 * b.length_mm), (r, half_len), 0, 0, 360, colour, -1, cv2.LINE_AA
    )
    cv2.circle(pt, top.px(cx, cy), r, colour, -1, cv2.LINE_AA)
    outline = (0, 0, 0) if b.target else (90, 90, 90)
    thickness = 2 if b.target else 1
    cv2.circle(pt, top.px(cx, cy), r, outline, thickness, cv2.LINE_AA)
    if b.tangled_with:
        cv2.circle(pt, top.px(cx, cy), r + 3, (0, 140, 255), 1, cv2.LINE_AA)


def _titled(panel: Image, title: str, height: int) -> Image:
    bar = np.full((height, panel.shape[1], 3), 255, np.uint8)
    cv2.putText(
        bar, title, (6, height - 9), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (30, 30, 30), 1, cv2.LINE_AA
    )
    return np.vstack([bar, panel])
