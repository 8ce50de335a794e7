"""Geometry of the twelve ROI obstacle blocks around a target (paper section 8.1.1, Figure 11).

Seen from above the blocks form a 3 x 2 grid around the target (x to the right, y towards the
plants; front is -y, docs/conventions.md):

    rear  (+y)   LR   R   RR
    front (-y)   LF   F   RF
                 -x   0   +x

For a target bounding box of width ``w`` (x), depth ``d`` (y) and height ``h`` (z):
- top blocks sit at the target's height (z in [zc - h/2, zc + h/2]). The front and rear blocks have
  the target's size (``w`` x ``d``) and touch its front and rear faces; the four left and right
  blocks are 1.5 times as long (``w`` x ``1.5 d``), so each side column spans the same ``3 d`` as
  front block + target + rear block;
- bottom blocks are directly below (z in [zc - h/2 - 3h, zc - h/2]) with the footprint of the top
  left/right blocks (``w`` x ``1.5 d``) and three times the target's height; the six of them tile
  the same ``3w`` x ``3d`` footprint, meeting at the origin O below the target.

Not in the paper: the *under column* (``under_box``), the target's own footprint one target height
down from its tip, straddling the front and rear bottom blocks. An obstacle there hangs in the
mouth's way whichever side the gripper enters from (the improved separation rule pushes it aside
at its own height, docs/separation.md).

The planner (:mod:`harvestbot.planning.blocks`), the vision layer's vectorised point classifier
(:mod:`harvestbot.vision.blocks`, which uses the span constants below) and the console all take
the layout from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Final

from harvestbot.core.errors import PlanningError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import BlockName

#: Half the target's size, in units of that size: the target occupies [-0.5, 0.5] on each axis
#: about its centre.
HALF_TARGET: Final = 0.5
#: How far the grid reaches either side of the centre along x and y, in units of the target's
#: width/depth: three columns of width ``w`` (x), and side blocks ``1.5 d`` long (y).
HALF_SPAN: Final = 1.5
#: Height of the bottom blocks, in units of the target's height.
BOTTOM_HEIGHT: Final = 3.0
#: Height of the column directly under the target (its own width and depth) searched for an
#: obstacle hanging under it, in units of the target's height.
UNDER_HEIGHT: Final = 1.0

#: Grid cell (column -1/0/+1 for left/middle/right, row -1/+1 for front/rear) of each block.
_CELL: dict[BlockName, tuple[int, int]] = {
    BlockName.LF: (-1, -1),
    BlockName.LR: (-1, 1),
    BlockName.F: (0, -1),
    BlockName.R: (0, 1),
    BlockName.RF: (1, -1),
    BlockName.RR: (1, 1),
}


class Layer(StrEnum):
    """Which of the two block rings."""

    TOP = "top"
    BOTTOM = "bottom"


@dataclass(frozen=True, slots=True)
class Box:
    """An axis-aligned box in the arm frame (mm)."""

    lo: Vec3
    hi: Vec3

    def contains(self, p: Vec3) -> bool:
        """True when ``p`` lies in the closed box."""
        return (
            self.lo.x <= p.x <= self.hi.x
            and self.lo.y <= p.y <= self.hi.y
            and self.lo.z <= p.z <= self.hi.z
        )

    def contains_xy(self, x: float, y: float) -> bool:
        """True when (x, y) lies in the closed footprint."""
        return self.lo.x <= x <= self.hi.x and self.lo.y <= y <= self.hi.y


def check_size(size_mm: tuple[float, float, float]) -> tuple[float, float, float]:
    """Validate a target bounding-box size (w, d, h) in mm (1-300 mm each, else PlanningError)."""
    if len(size_mm) != 3:
        raise PlanningError(f"target size must be (width, depth, height) mm, got {size_mm!r}")
    w, d, h = (float(v) for v in size_mm)
    for name, v in (("width", w), ("depth", d), ("height", h)):
        if not math.isfinite(v) or not 1.0 <= v <= 300.0:
            raise PlanningError(f"target {name} must be 1-300 mm, got {v!r}")
    return w, d, h


def size_from_diameter(diameter_mm: float) -> tuple[float, float, float]:
    """Bounding-box size of a berry known only by its diameter: w = d = D, h = 1.2 D.

    1.2 is the middle of the length/diameter ratio of conical berries (1.05-1.35, docs/scenes.md).
    """
    return (diameter_mm, diameter_mm, 1.2 * diameter_mm)


def block_boxes(
    target: Vec3, size_mm: tuple[float, float, float]
) -> dict[tuple[Layer, BlockName], Box]:
    """The twelve blocks of a target centred at ``target`` with bounding box ``size_mm``
    (validated by :func:`check_size`)."""
    w, d, h = check_size(size_mm)
    boxes: dict[tuple[Layer, BlockName], Box] = {}
    z_top = (target.z - h / 2, target.z + h / 2)
    z_bottom = (target.z - h / 2 - BOTTOM_HEIGHT * h, target.z - h / 2)
    for name, (col, row) in _CELL.items():
        x0 = target.x + (col - HALF_TARGET) * w
        x1 = x0 + w
        # Top ring: side columns 1.5 d deep from the centre line; middle column d deep after the
        # target's half depth.
        if col == 0:
            y_near, y_far = d / 2, HALF_SPAN * d
        else:
            y_near, y_far = 0.0, HALF_SPAN * d
        ty = (
            (target.y + y_near, target.y + y_far)
            if row > 0
            else (target.y - y_far, target.y - y_near)
        )
        boxes[(Layer.TOP, name)] = Box(Vec3(x0, ty[0], z_top[0]), Vec3(x1, ty[1], z_top[1]))
        by = (
            (target.y, target.y + HALF_SPAN * d)
            if row > 0
            else (target.y - HALF_SPAN * d, target.y)
        )
        boxes[(Layer.BOTTOM, name)] = Box(
            Vec3(x0, by[0], z_bottom[0]), Vec3(x1, by[1], z_bottom[1])
        )
    return boxes


def under_box(target: Vec3, size_mm: tuple[float, float, float]) -> Box:
    """The column directly under the target: its own footprint, ``UNDER_HEIGHT`` target heights
    down from its tip (where an obstacle is in the mouth's way from every side)."""
    w, d, h = check_size(size_mm)
    tip = target.z - h / 2
    return Box(
        Vec3(target.x - w / 2, target.y - d / 2, tip - UNDER_HEIGHT * h),
        Vec3(target.x + w / 2, target.y + d / 2, tip),
    )


def target_box(target: Vec3, size_mm: tuple[float, float, float]) -> Box:
    """The target's own block (its bounding box centred on ``target``)."""
    w, d, h = check_size(size_mm)
    return Box(
        Vec3(target.x - w / 2, target.y - d / 2, target.z - h / 2),
        Vec3(target.x + w / 2, target.y + d / 2, target.z + h / 2),
    )
