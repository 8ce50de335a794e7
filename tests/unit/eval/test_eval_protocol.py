"""The evaluation protocol: the paper's counts, pairs, seeds and the Table 4 test areas."""

import pytest

from harvestbot.config import load_config
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import GrowthType
from harvestbot.eval.configs import configs_named
from harvestbot.eval.protocol import (
    PAPER_TABLE2,
    PAPER_TABLE3,
    SEED_STRIDE,
    paper_targets,
    scene_for,
    scenes_per_type,
    type_trials,
)
from harvestbot.eval.testareas import cycle_trials, reach_x_mm


def test_the_paper_protocol_has_its_targets_and_pairs():
    targets = paper_targets()
    assert [targets[t] for t in GrowthType] == [34, 44, 37, 40, 20]
    scenes = scenes_per_type(targets)
    assert scenes[GrowthType.B] == 22 and scenes[GrowthType.D] == 20
    assert scenes[GrowthType.A] == 34 and scenes[GrowthType.E] == 20


def test_table2_figures_are_the_papers_rates():
    rates = [round(PAPER_TABLE2[t].first_rate, 1) for t in GrowthType]
    assert rates == [97.1, 72.7, 75.7, 50.0, 5.0]
    # Table 3 counts both attempts: failures = first-attempt failures + unpicked (type C: 9 + 6).
    row = PAPER_TABLE2[GrowthType.C]
    assert sum(PAPER_TABLE3[GrowthType.C].values()) == (row.targets - row.first) + row.unpicked


def test_every_configuration_sees_the_same_scenes():
    specs = type_trials(["paper", "harvestbot"], 3, {GrowthType.A: 2, GrowthType.B: 4})
    paper = [(s.growth, s.scene_seed) for s in specs if s.config == "paper"]
    bot = [(s.growth, s.scene_seed) for s in specs if s.config == "harvestbot"]
    assert (
        paper
        == bot
        == [
            ("A", 3 * SEED_STRIDE),
            ("A", 3 * SEED_STRIDE + 1),
            ("B", 3 * SEED_STRIDE),
            ("B", 3 * SEED_STRIDE + 1),
        ]
    )
    b = scene_for(next(s for s in specs if s.growth == "B"))
    assert sum(x.target for p in b.plants for x in p.berries) == 2


def test_cycle_areas_hold_the_wanted_ripe_berries_within_reach():
    robot = load_config(None)
    specs = cycle_trials(["paper", "harvestbot"], 1, robot, tests=[(1, 3), (2, 7)])
    assert [(s.config, s.arms, s.ripe) for s in specs] == [
        ("paper", 1, 3),
        ("paper", 2, 7),
        ("harvestbot", 1, 3),
        ("harvestbot", 2, 7),
    ]
    assert specs[0].scene_seed == specs[2].scene_seed != specs[1].scene_seed
    for spec in specs[:2]:
        lo, hi = reach_x_mm(robot, spec.arms)
        xs = [b.center_mm[0] for p in scene_for(spec).plants for b in p.berries if b.ripe]
        assert len(xs) == spec.ripe and all(lo <= x <= hi for x in xs)
    assert reach_x_mm(robot, 1)[1] < reach_x_mm(robot, 2)[1]


def test_unknown_configuration_is_a_clear_error():
    assert [c.name for c in configs_named("both")] == ["paper", "harvestbot"]
    with pytest.raises(ConfigurationError, match="expected paper, harvestbot or both"):
        configs_named("fast")
