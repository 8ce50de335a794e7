"""The simulated world as the console draws it: the gutter and the berries in front of the
camera, in the arm frame at the current base offset, coloured by their true ripeness and state."""

from __future__ import annotations

from harvestbot.sim.world import World
from harvestbot.state import BerryView, BoxView

#: Berries farther than this along x from the rail (arm frame) are not drawn.
VIEW_MARGIN_MM = 400.0


def world_view(world: World) -> tuple[tuple[BoxView, ...], tuple[BerryView, ...]]:
    """(boxes, berries) of the row segment around the arms."""
    live = world.render_inputs()
    scene = live.scene
    t = scene.table
    off = live.base_x_mm
    lo, hi = -VIEW_MARGIN_MM, world.config.rail.length_mm + VIEW_MARGIN_MM
    x0, x1 = max(t.x_start_mm - off, lo), min(t.x_end_mm - off, hi)
    boxes = []
    if x1 > x0:
        boxes.append(
            BoxView(
                "gutter",
                ((x0 + x1) / 2, t.front_y_mm + t.depth_mm / 2, t.top_z_mm - t.thickness_mm / 2),
                (x1 - x0, t.depth_mm, t.thickness_mm),
            )
        )
    berries = []
    for b in scene.berries():
        if b.id in live.hidden:
            state = "picked"
            pos = b.center
        else:
            pos = live.berry_positions.get(b.id, b.center)
            state = "target" if b.ripe else "hanging"
        x = pos.x - off
        if not lo <= x <= hi:
            continue
        a = b.peduncle.anchor_mm
        berries.append(
            BerryView(
                b.id, (x, pos.y, pos.z), b.diameter_mm, b.ripeness, state, (a[0] - off, a[1], a[2])
            )
        )
    return tuple(boxes), tuple(berries)
