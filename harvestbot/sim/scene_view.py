"""The simulated world as the console draws it: the current row's gutter, plants and berries in
the row frame (the console moves the whole row by the base offset, so a drive sends one number),
berries at their live positions with their true ripeness and state.

The gutter and the plants of a row never change: they are built once per row and reused, so the
link sees the very same tuples and sends nothing new. Berry positions are rounded to whole
millimetres: a berry still settling by a fraction of a millimetre is not a change worth drawing.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

from harvestbot.sim.world import World
from harvestbot.state import BerryView, BoxView, PlantView

#: Berry positions are drawn to this resolution (mm).
POSITION_STEP_MM = 1.0


@dataclass(frozen=True, slots=True)
class RowView:
    """One row as the console draws it (row frame, mm) and where the base stands on it."""

    boxes: tuple[BoxView, ...]
    plants: tuple[PlantView, ...]
    berries: tuple[BerryView, ...]
    base_offset_mm: float


_Static = tuple[tuple[BoxView, ...], tuple[PlantView, ...]]
# world -> row index -> the row's static parts (a world's rows never change).
_STATIC: weakref.WeakKeyDictionary[World, dict[int, _Static]] = weakref.WeakKeyDictionary()


def _static(world: World) -> _Static:
    rows = _STATIC.setdefault(world, {})
    if world.row_index not in rows:
        boxes: list[BoxView] = []
        plants: list[PlantView] = []
        for seg, (scene, offset) in enumerate(world._rows[world.row_index].segments):
            t = scene.table
            dx = offset - t.x_start_mm
            boxes.append(
                BoxView(
                    f"gutter{seg}",
                    (
                        (t.x_start_mm + t.x_end_mm) / 2 + dx,
                        t.front_y_mm + t.depth_mm / 2,
                        t.top_z_mm - t.thickness_mm / 2,
                    ),
                    (t.x_end_mm - t.x_start_mm, t.depth_mm, t.thickness_mm),
                )
            )
            for p in scene.plants:
                cx, cy, cz = p.crown_mm
                leaves = tuple((lf.center_mm[0] + dx, *lf.center_mm[1:]) for lf in p.leaves)
                plants.append(PlantView(f"s{seg}/{p.id}", (cx + dx, cy, cz), leaves))
        rows[world.row_index] = (tuple(boxes), tuple(plants))
    return rows[world.row_index]


def _round(p: tuple[float, float, float]) -> tuple[float, float, float]:
    s = POSITION_STEP_MM
    return (round(p[0] / s) * s, round(p[1] / s) * s, round(p[2] / s) * s)


def world_view(world: World) -> RowView:
    """The current row: gutter, plants and berries (row frame) and the base offset along it."""
    boxes, plants = _static(world)
    hanging = world.snapshot_positions()
    segments = world._rows[world.row_index].segments
    berries = []
    for e in world._berries.values():
        if e.row != world.row_index:
            continue
        scene, offset = segments[e.segment]
        dx = offset - scene.table.x_start_mm
        b = e.spec
        if e.world_id in hanging:
            pos = hanging[e.world_id].as_tuple()
            state = "target" if b.ripe else "hanging"
        else:
            pos = e.final_mm if e.final_mm is not None else (b.center_mm[0] + dx, *b.center_mm[1:])
            state = "picked"
        ax, ay, az = b.peduncle.anchor_mm
        berries.append(
            BerryView(e.world_id, _round(pos), b.diameter_mm, b.ripeness, state, (ax + dx, ay, az))
        )
    return RowView(boxes, plants, tuple(berries), world.base_offset_mm)
