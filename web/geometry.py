"""Geometry the console draws (and the fake link fills in): obstacle blocks and colours.

Block layout follows paper section 8.1.1 in the arm frame (docs/conventions.md): left/right are
-x/+x, front/rear -y/+y. Top blocks are at the target's height, bottom blocks below it; each is
sized from the target's width ``w`` (depth taken equal to ``w``) and height ``h``.
"""

from __future__ import annotations

from harvestbot.core.types import BlockName

#: The order of ``TargetView.blocks_top`` / ``blocks_bottom`` (state.py: BlockName order).
BLOCK_ORDER: tuple[BlockName, ...] = tuple(BlockName)

Bounds = tuple[tuple[float, float], tuple[float, float], tuple[float, float]]


def block_bounds(
    center_mm: tuple[float, float, float], w_mm: float, h_mm: float
) -> dict[tuple[str, BlockName], Bounds]:
    """Axis-aligned bounds ``((x0, x1), (y0, y1), (z0, z1))`` of the twelve blocks, keyed by
    ``("top" | "bottom", name)``."""
    cx, cy, cz = center_mm
    w = d = w_mm
    cols = {
        "L": (cx - 1.5 * w, cx - 0.5 * w),
        "C": (cx - 0.5 * w, cx + 0.5 * w),
        "R": (cx + 0.5 * w, cx + 1.5 * w),
    }
    front, rear = (cy - 1.5 * d, cy), (cy, cy + 1.5 * d)
    top_z = (cz - h_mm / 2, cz + h_mm / 2)
    bottom_z = (cz - h_mm / 2 - 3 * h_mm, cz - h_mm / 2)
    out: dict[tuple[str, BlockName], Bounds] = {
        ("top", BlockName.LF): (cols["L"], front, top_z),
        ("top", BlockName.LR): (cols["L"], rear, top_z),
        ("top", BlockName.F): (cols["C"], (cy - 1.5 * d, cy - 0.5 * d), top_z),
        ("top", BlockName.R): (cols["C"], (cy + 0.5 * d, cy + 1.5 * d), top_z),
        ("top", BlockName.RF): (cols["R"], front, top_z),
        ("top", BlockName.RR): (cols["R"], rear, top_z),
    }
    rows = {"F": front, "R": rear}
    for name, col, row in (
        (BlockName.LF, "L", "F"),
        (BlockName.LR, "L", "R"),
        (BlockName.F, "C", "F"),
        (BlockName.R, "C", "R"),
        (BlockName.RF, "R", "F"),
        (BlockName.RR, "R", "R"),
    ):
        out[("bottom", name)] = (cols[col], rows[row], bottom_z)
    return out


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
