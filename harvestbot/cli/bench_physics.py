"""``harvestbot bench physics``: what the simulated world's pushing physics costs.

Scripted grippers (:mod:`harvestbot.sim.scripted`) pick in the world the way section 7.2
describes (fast approach under the target, slow search lift until the IR sensors see it, a
scanning lift that centres the mouth on the IR centroid, the peduncle compensation, the cut, the
retreat), first one arm on the paper's five growth types, then both arms at once along a
generated row with the base moving between image areas. It reports the physics' CPU time per
simulated second and the resulting speed-up over real time (the harvest must run at least 100
times faster than real time with direct devices).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterator
from typing import Any

from harvestbot.core.types import ArmId, GrowthType
from harvestbot.sim.scenegen import generate_row, generate_type_scene
from harvestbot.sim.scripted import pick_script, scripted_pick
from harvestbot.sim.world import World

HELP = "physics cost of the simulated world per simulated second (scripted picks)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options: seeds per type and the row length."""
    parser.add_argument("--seeds", type=int, default=6, help="scenes per growth type (default 6)")
    parser.add_argument(
        "--row-mm", type=float, default=12_000.0, help="row length for the two-arm run"
    )


def _types(seeds: int) -> dict[str, Any]:
    sim_s = cpu_s = 0.0
    picked = targets = 0
    wall0 = time.process_time()
    for growth in GrowthType:
        for seed in range(seeds):
            world = World.from_scene(generate_type_scene(growth, seed), seed=seed)
            world.give_punnet(ArmId.ARM1)
            for tid in world.target_ids():
                targets += 1
                scripted_pick(world, ArmId.ARM1, world.ground_truth_berry(tid).center_arm_mm)
                picked += world.ground_truth_berry(tid).picked
            world.step(1.0)
            st = world.stats()
            sim_s += st["simulated_s"]
            cpu_s += st["physics_cpu_s"]
    total = time.process_time() - wall0
    return {
        "targets": targets,
        "picked_by_script": picked,
        "simulated_s": round(sim_s, 1),
        "physics_cpu_s": round(cpu_s, 3),
        "physics_ms_per_simulated_s": round(1000 * cpu_s / sim_s, 2),
        "physics_speedup": round(sim_s / cpu_s, 1),
        "script_and_sensors_cpu_s": round(total - cpu_s, 3),
    }


def _row(length_mm: float) -> dict[str, Any]:
    world = World.from_scene(generate_row(length_mm, 1), seed=1)
    arms = (ArmId.ARM1, ArmId.ARM2)
    for arm in arms:
        world.give_punnet(arm)
    dt = world.physics.dt_s
    wall0 = time.process_time()
    picked = 0
    offset = 0.0
    while offset < length_mm:
        world.set_base(offset)
        ripe = [
            b
            for b in world.berry_ids()
            if world.ground_truth_berry(b).ripe
            and 0.0 <= world.ground_truth_berry(b).center_arm_mm.x < 1200.0
            and not world.ground_truth_berry(b).picked
        ]
        ripe.sort(key=lambda b: world.ground_truth_berry(b).center_arm_mm.x)
        queues = {ArmId.ARM1: ripe[: len(ripe) // 2], ArmId.ARM2: ripe[len(ripe) // 2 :][::-1]}
        scripts: dict[ArmId, Iterator[None] | None] = dict.fromkeys(arms)
        while any(queues.values()) or any(scripts.values()):
            for arm in arms:
                script = scripts[arm]
                if script is None and queues[arm]:
                    c = world.ground_truth_berry(queues[arm].pop(0)).center_arm_mm
                    scripts[arm] = script = pick_script(world, arm, c)
                if script is not None and next(script, StopIteration) is StopIteration:
                    scripts[arm] = None
            world.step(dt)
        picked += sum(world.ground_truth_berry(b).picked for b in ripe)
        world.step(3.0)  # the base drives to the next image area
        offset += 1200.0
    st = world.stats()
    total = time.process_time() - wall0
    return {
        "row_mm": length_mm,
        "berries": len(world.berry_ids()),
        "ripe_picked_by_script": picked,
        "simulated_s": round(st["simulated_s"], 1),
        "physics_cpu_s": round(st["physics_cpu_s"], 3),
        "physics_ms_per_simulated_s": round(1000 * st["physics_cpu_s"] / st["simulated_s"], 2),
        "physics_speedup": round(st["simulated_s"] / st["physics_cpu_s"], 1),
        "script_and_sensors_cpu_s": round(total - st["physics_cpu_s"], 3),
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Run both scenarios and return their figures."""
    return {"one_arm_types": _types(args.seeds), "two_arm_row": _row(args.row_mm)}


def report(result: dict[str, Any]) -> str:
    """The figures as text."""
    lines = []
    for name, r in result.items():
        lines.append(
            f"{name}: {r['physics_ms_per_simulated_s']} ms of physics CPU per simulated second "
            f"({r['physics_speedup']}x real time) over {r['simulated_s']} simulated s; "
            f"script and sensors {r['script_and_sensors_cpu_s']} s CPU"
        )
    return "\n".join(lines)
