"""Small scenes and gripper scripts for the world, physics and gripper-sensor tests."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId
from harvestbot.sim.scene import BerrySpec, LeafSpec, Peduncle, PlantSpec, Scene
from harvestbot.sim.world import World

A1 = ArmId.ARM1
#: Height the grippers travel at under the plants (below every fruit).
LOW_Z_MM = 120.0


def berry(
    ident: str,
    x: float,
    y: float = 300.0,
    z: float = 330.0,
    *,
    diameter: float = 32.0,
    ripeness: float = 0.95,
    peduncle_mm: float = 130.0,
    **extra: Any,
) -> BerrySpec:
    """A berry hanging from the gutter's front edge above it."""
    length = 1.2 * diameter
    anchor = (x, 370.0, 472.0)
    return BerrySpec(
        id=ident,
        center_mm=(x, y, z),
        diameter_mm=diameter,
        length_mm=length,
        ripeness=ripeness,
        peduncle=Peduncle(anchor_mm=anchor, length_mm=peduncle_mm),
        **extra,
    )


def scene(
    berries: Sequence[BerrySpec],
    leaves: Sequence[LeafSpec] = (),
    *,
    sunlight: float = 150.0,
    name: str = "test",
) -> Scene:
    """One plant holding ``berries`` and ``leaves``."""
    x = berries[0].center_mm[0] if berries else 600.0
    plant = PlantSpec(
        id="p1", crown_mm=(x, 420.0, 480.0), berries=tuple(berries), leaves=tuple(leaves)
    )
    return Scene(name=name, sunlight=sunlight, plants=(plant,))


def move(world: World, arm: ArmId, target: Vec3, speed_mm_s: float) -> None:
    """Drive a gripper in a straight line at ``speed_mm_s``, one physics step per sample."""
    dt = world.physics.dt_s
    start = world.gripper_position(arm)
    n = max(1, round(start.distance_to(target) / speed_mm_s / dt))
    for i in range(1, n + 1):
        world.set_gripper(arm, start + (target - start) * (i / n))
        world.step(dt)


def come_under(world: World, arm: ArmId, x: float, y: float, z: float) -> None:
    """Travel below the plants to (x, y) and rise to height z (arm frame)."""
    move(world, arm, Vec3(x, 100.0, LOW_Z_MM), 600.0)
    move(world, arm, Vec3(x, y, LOW_Z_MM), 600.0)
    move(world, arm, Vec3(x, y, z), 300.0)


def lift_and_cut(world: World, arm: ArmId, x: float, y: float, z_from: float, z_cut: float) -> Any:
    """Come under (x, y) at ``z_from``, lift to ``z_cut`` at 60 mm/s, close the fingers and fire
    the cutter (as the picker does: open fingers would hold nothing)."""
    come_under(world, arm, x, y, z_from)
    move(world, arm, Vec3(x, y, z_cut), 60.0)
    world.on_fingers(arm, False)
    return world.on_cut(arm)


def retreat(world: World, arm: ArmId) -> None:
    """Back down below the plants and out towards the robot."""
    p = world.gripper_position(arm)
    move(world, arm, Vec3(p.x, p.y, LOW_Z_MM), 300.0)
    move(world, arm, Vec3(p.x, 100.0, LOW_Z_MM), 600.0)
