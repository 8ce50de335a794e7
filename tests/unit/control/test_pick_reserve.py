"""The rail span a pick reserves with ``plan_reservations``: its planned path plus the scan."""

import pytest

from harvestbot.config.models import MotionConfig, PlanningConfig
from harvestbot.control.picker import pick_reserve_mm
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import Target
from harvestbot.planning.pick import plan_pick
from harvestbot.planning.separation import blocks_from_names, parse_block_names

PLANNING = PlanningConfig()


def plan(bottom: str, start_x: float):
    blocks = blocks_from_names(parse_block_names(bottom, "bottom"), set())
    target = Target("t", Vec3(500.0, 300.0, 300.0), 34.0, blocks)
    return plan_pick(target, Vec3(start_x, 0.0, 150.0), PLANNING, MotionConfig(), rule="improved")


def test_a_lift_without_a_push_reserves_the_scanning_correction_only():
    assert pick_reserve_mm(plan("", 200.0), 200.0, 500.0, PLANNING) == pytest.approx(20.0)


def test_a_push_from_beyond_the_target_reserves_that_reach_too():
    # Bottom LF, LR occupied: P lies 50 mm to the right of the target, past the move's end.
    p = plan("LF,LR", 200.0)
    assert p.separation.p is not None and p.separation.p.x == pytest.approx(550.0)
    assert pick_reserve_mm(p, 200.0, 500.0, PLANNING) == pytest.approx(50.0 + 20.0)
    # Coming from the right, P lies inside [target, start]: the scan alone again.
    assert pick_reserve_mm(plan("LF,LR", 800.0), 800.0, 500.0, PLANNING) == pytest.approx(20.0)
