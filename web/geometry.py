"""Geometry the console draws (and the fake link fills in): obstacle blocks and colours.

Block layout follows paper section 8.1.1 in the arm frame (docs/conventions.md), as
:mod:`harvestbot.core.blocks` defines it: left/right are -x/+x, front/rear -y/+y. Top blocks are at
the target's height, bottom blocks below it; each is sized from the target's width ``w`` (depth
taken equal to ``w``) and height ``h``.
"""

from __future__ import annotations

from harvestbot.core.blocks import block_boxes
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import BlockName

#: The order of ``TargetView.blocks_top`` / ``blocks_bottom`` (state.py: BlockName order).
BLOCK_ORDER: tuple[BlockName, ...] = tuple(BlockName)

Bounds = tuple[tuple[float, float], tuple[float, float], tuple[float, float]]


def block_bounds(
    center_mm: tuple[float, float, float], w_mm: float, h_mm: float
) -> dict[tuple[str, BlockName], Bounds]:
    """Axis-aligned bounds ``((x0, x1), (y0, y1), (z0, z1))`` of the twelve blocks, keyed by
    ``("top" | "bottom", name)``: :func:`harvestbot.core.blocks.block_boxes` with size
    ``(w, w, h)`` (each 1-300 mm, else PlanningError)."""
    boxes = block_boxes(Vec3(*center_mm), (w_mm, w_mm, h_mm))
    return {
        (layer.value, name): ((b.lo.x, b.hi.x), (b.lo.y, b.hi.y), (b.lo.z, b.hi.z))
        for (layer, name), b in boxes.items()
    }


def inside(point_mm: tuple[float, float, float], bounds: Bounds) -> bool:
    """Whether ``point_mm`` lies in the box ``bounds``."""
    return all(lo <= p < hi for p, (lo, hi) in zip(point_mm, bounds, strict=True))


def ripeness_rgb(ripeness: float) -> tuple[int, int, int]:
    """Colour of a berry by ripeness: green (0) through pale (0.5) to red (1)."""
    r = min(max(ripeness, 0.0), 1.0)
    if r < 0.5:
        t = r / 0.5
        return (int(60 + 160 * t), int(170 + 50 * t), int(60 + 150 * t))
    t = (r - 0.5) / 0.5
    return (int(220 + 20 * t), int(220 - 180 * t), int(210 - 170 * t))


#: Colour of a berry by what became of it (the "state" colouring mode).
STATE_RGB: dict[str, tuple[int, int, int]] = {
    "hanging": (150, 150, 150),
    "target": (255, 200, 0),
    "active": (255, 120, 0),
    "picked": (40, 200, 60),
    "failed": (220, 30, 30),
    "skipped": (90, 90, 255),
}
