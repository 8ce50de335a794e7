"""What the simulated world alone allows: the protocol's scenes picked by a scripted gripper.

The calibration question behind Table 2 is which part of a type's failures comes from the world
(cluster geometry, sizes, leaves, tangles and the pushing physics) and which from the robot
(perception, order, separation, scanning). Here every target of the protocol's scenes for a seed
(the same scenes ``harvestbot eval`` runs) is picked once by :mod:`harvestbot.sim.scripted`
lifting straight up under its *true* centre, with no perception and no obstacle separation, and
the cut is classified by the world's own record of what happened:

- ``clean``: the target severed and nothing unripe with it;
- ``unripe_swallowed``: an unripe berry was in the mouth at the cut (Table 3 C(2));
- ``too_big``: the target could not enter the mouth (Table 3 (3));
- ``leaf_sheltered``: a leaf lay across the mouth and the scan ended on it (the paper's robot
  pushes such leaves aside first, section 8.1, Figure 13c);
- ``tangled``: the peduncle dragged a tied neighbour (Table 3 C(3));
- ``not_cut``: anything else that left the target hanging.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

from harvestbot.config.models import RobotConfig
from harvestbot.core.types import ArmId, FailureCause, GrowthType
from harvestbot.eval.protocol import TYPES, scene_for, type_trials
from harvestbot.sim.scripted import scripted_pick
from harvestbot.sim.world import CutRecord, World

#: Outcome classes in the order they are decided and printed.
OUTCOMES: tuple[str, ...] = (
    "clean",
    "unripe_swallowed",
    "too_big",
    "leaf_sheltered",
    "tangled",
    "not_cut",
)


#: The world's Table 3 mechanisms (``World.mechanism_causes``) as outcome classes.
_BY_CAUSE: dict[FailureCause, str] = {
    FailureCause.UNRIPE_SWALLOWED: "unripe_swallowed",
    FailureCause.TOO_BIG: "too_big",
    FailureCause.TANGLED: "tangled",
}


def classify(world: World, target_id: str, cuts: list[CutRecord]) -> str:
    """The outcome class of one scripted pick of ``target_id`` from the cut records it made."""
    causes = {c for cut in cuts for c in world.mechanism_causes(cut, target_id)}
    if not causes and world.ground_truth_berry(target_id).picked:
        return "clean"
    for cause, outcome in _BY_CAUSE.items():
        if cause in causes:
            return outcome
    if any(cut.sheltering_leaves for cut in cuts):
        return "leaf_sheltered"
    return "not_cut"


def world_baseline(
    robot: RobotConfig, seed: int, targets: dict[GrowthType, int] | None = None
) -> dict[str, Any]:
    """Per growth type, the scripted picks' outcome counts on the seed's protocol scenes."""
    counts: dict[str, Counter[str]] = {t.value: Counter() for t in TYPES}
    for spec in type_trials(["scripted"], seed, targets):  # the scenes every configuration sees
        world = World.from_scene(scene_for(spec), config=robot, seed=spec.scene_seed)
        world.give_punnet(ArmId.ARM1)
        for tid in world.target_ids():
            first_cut = len(world.cuts)
            scripted_pick(world, ArmId.ARM1, world.ground_truth_berry(tid).center_arm_mm)
            counts[str(spec.growth)][classify(world, tid, world.cuts[first_cut:])] += 1
    per_type: dict[str, Any] = {}
    for growth, outcomes in counts.items():
        total = sum(outcomes.values())
        per_type[growth] = {
            "targets": total,
            **{o: outcomes[o] for o in OUTCOMES},
            "clean_rate": round(100.0 * outcomes["clean"] / total, 1) if total else None,
        }
    return {"format": "harvestbot-world-baseline/1", "seed": seed, "types": per_type}


def baseline_text(doc: dict[str, Any]) -> str:
    """The baseline as a table, one row per growth type."""
    head = f"{'type':4} {'targets':>7} {' '.join(OUTCOMES)}  clean %"
    lines = [
        f"World baseline, seed {doc['seed']}: a scripted straight lift under each target's true "
        "centre (no perception, no separation)",
        head,
    ]
    for t, row in doc["types"].items():
        cells = " ".join(f"{row[o]:>{len(o)}}" for o in OUTCOMES)
        lines.append(f"{t:4} {row['targets']:>7} {cells}  {row['clean_rate']}")
    return "\n".join(lines)
