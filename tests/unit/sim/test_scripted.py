"""The scripted picker and the world baseline it measures (harvestbot eval --world-baseline)."""

import json

from worldkit import A1, berry, scene

from harvestbot.cli import main
from harvestbot.config import load_config
from harvestbot.core.types import GrowthType
from harvestbot.eval.baseline import OUTCOMES, classify, world_baseline
from harvestbot.sim.scripted import scripted_pick
from harvestbot.sim.world import World


def pick_once(berries, target_id="t"):
    world = World.from_scene(scene(berries), seed=3)
    world.give_punnet(A1)
    scripted_pick(world, A1, world.ground_truth_berry(target_id).center_arm_mm)
    return world, classify(world, target_id, world.cuts)


def test_an_isolated_berry_is_picked_clean():
    world, outcome = pick_once([berry("t", 600.0)])
    assert outcome == "clean"
    assert world.ground_truth_berry("t").picked


def test_a_berry_wider_than_the_mouth_stays_on_the_plant():
    world, outcome = pick_once([berry("t", 600.0, diameter=52.0)])
    assert outcome == "too_big"
    assert not world.ground_truth_berry("t").picked


def test_a_small_unripe_berry_under_the_mouth_is_swallowed_with_the_target():
    # 17 mm from the target's axis and 30 mm lower: the rising mouth takes it in first.
    unripe = berry("u", 617.0, z=300.0, diameter=14.0, ripeness=0.2, peduncle_mm=170.0)
    _, outcome = pick_once([berry("t", 600.0), unripe])
    assert outcome == "unripe_swallowed"


def test_the_same_neighbour_well_outside_the_mouth_is_pushed_aside():
    unripe = berry("u", 633.0, z=300.0, diameter=14.0, ripeness=0.2, peduncle_mm=170.0)
    _, outcome = pick_once([berry("t", 600.0), unripe])
    assert outcome == "clean"


def test_the_baseline_counts_every_target_of_the_protocol_scenes_once():
    targets = {GrowthType.A: 3, GrowthType.D: 2}
    doc = world_baseline(load_config(None), 1, targets)
    assert doc["types"]["A"]["targets"] == 3 and doc["types"]["D"]["targets"] == 2
    assert doc["types"]["C"]["targets"] == 0 and doc["types"]["C"]["clean_rate"] is None
    for row in doc["types"].values():
        assert sum(row[o] for o in OUTCOMES) == row["targets"]
    assert world_baseline(load_config(None), 1, targets) == doc  # a seed is a fixed world


def test_the_command_prints_and_writes_the_baseline(tmp_path, capsys):
    out = tmp_path / "baseline.json"
    assert main(["eval", "--world-baseline", "--scale", "0.03", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "World baseline, seed 1" in text and "leaf_sheltered" in text
    doc = json.loads(out.read_text())
    assert doc["format"] == "harvestbot-world-baseline/1"
    assert set(doc["types"]) == {"A", "B", "C", "D", "E"}
