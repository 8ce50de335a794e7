"""A scripted picker: section 7.2's pick of one berry, driven straight into the world.

No perception, no obstacle separation, no controller: a fast approach under the given point, a
slow search lift until the IR sensors see something, a scanning lift that centres the mouth on the
IR centroid, the peduncle compensation, the cut and the retreat. Given each target's true centre
it measures what the simulated world alone allows (``harvestbot eval --world-baseline``), and it
drives the physics benchmark (``harvestbot bench physics``).
"""

from __future__ import annotations

from collections.abc import Iterator

from harvestbot.core.geometry import Vec3
from harvestbot.core.ir_section import estimate_section
from harvestbot.core.types import ArmId
from harvestbot.sim.world import World

#: Travel height under the plants and the scripted speeds (mm, mm/s; config defaults).
LOW_Z_MM = 120.0
FAST_MM_S = 600.0
SEARCH_MM_S = 60.0
SCAN_MM_S = 40.0
COMPENSATION_MM = 15.0
#: Proportional gain of the scripted scanning control (1/s) and its speed limit.
SCAN_GAIN_PER_S = 6.0
SCAN_LIMIT_MM_S = 60.0
#: How far the search lift goes above the expected centre before giving up.
SEARCH_SPAN_MM = 70.0


def line(world: World, arm: ArmId, to: Vec3, speed_mm_s: float) -> Iterator[None]:
    """Move a gripper in a straight line at ``speed_mm_s``, one physics step per ``next``."""
    dt = world.physics.dt_s
    start = world.gripper_position(arm)
    n = max(1, round(start.distance_to(to) / speed_mm_s / dt))
    for i in range(1, n + 1):
        world.set_gripper(arm, start + (to - start) * (i / n))
        yield


def pick_script(world: World, arm: ArmId, target: Vec3) -> Iterator[None]:
    """A gripper's moves for one pick under ``target`` (arm frame), one physics step per
    ``next``; the caller steps the world."""
    dt = world.physics.dt_s
    yield from line(world, arm, Vec3(target.x, 100.0, LOW_Z_MM), FAST_MM_S)
    yield from line(world, arm, Vec3(target.x, target.y, LOW_Z_MM), FAST_MM_S)
    yield from line(world, arm, Vec3(target.x, target.y, target.z - 60.0), FAST_MM_S)
    p = world.gripper_position(arm)
    while p.z < target.z + SEARCH_SPAN_MM and not any(
        d is not None for d in world.ir_distances_mm(arm)
    ):
        p = Vec3(p.x, p.y, p.z + SEARCH_MM_S * dt)
        world.set_gripper(arm, p)
        yield
    seen = True
    while seen and p.z < target.z + SEARCH_SPAN_MM:
        ir = world.ir_distances_mm(arm)
        est = estimate_section(ir, world.mouth)
        seen = any(d is not None for d in ir)
        dx = dy = 0.0
        if est is not None:
            lim = SCAN_LIMIT_MM_S * dt
            dx = max(-lim, min(lim, SCAN_GAIN_PER_S * dt * est.centroid_mm[0]))
            dy = max(-lim, min(lim, SCAN_GAIN_PER_S * dt * est.centroid_mm[1]))
        p = Vec3(p.x + dx, p.y + dy, p.z + SCAN_MM_S * dt)
        world.set_gripper(arm, p)
        yield
    yield from line(world, arm, p.with_z(p.z + COMPENSATION_MM), 100.0)
    world.on_cut(arm)
    p = world.gripper_position(arm)
    yield from line(world, arm, p.with_z(LOW_Z_MM), 300.0)
    yield from line(world, arm, Vec3(p.x, 100.0, LOW_Z_MM), FAST_MM_S)


def scripted_pick(world: World, arm: ArmId, target: Vec3) -> None:
    """Run :func:`pick_script` to its end, stepping the world."""
    dt = world.physics.dt_s
    for _ in pick_script(world, arm, target):
        world.step(dt)
