"""Obstacle separation, eqs (3)-(8): the paper's examples and properties."""

import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from harvestbot.config.models import PlanningConfig
from harvestbot.core.errors import PlanningError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import BlockName, ObstacleBlocks, WaypointKind
from harvestbot.planning.blocks import MIRROR_X, Layer, block_boxes
from harvestbot.planning.separation import (
    UNDER_PUSH_MM,
    blocks_from_names,
    entrance_axis,
    equation5_as_printed,
    parse_block_names,
    plan_separation,
)

PC = PlanningConfig()
TARGET = Vec3(450.0, 300.0, 340.0)
SIZE = (34.0, 34.0, 41.0)


def plan(bottom, top="", start=(0.0, -120.0), rule="paper", size=SIZE):
    s = Vec3(TARGET.x + start[0], TARGET.y + start[1], TARGET.z - 100.0)
    b = parse_block_names(bottom, "bottom")
    t = parse_block_names(top, "top")
    return plan_separation(blocks_from_names(b, t), TARGET, size, s, PC, rule=rule)


def rel(p):
    return (round(p.x - TARGET.x, 6), round(p.y - TARGET.y, 6))


def test_printed_equation_5_pushes_along_front_rear_for_front_and_rear():
    # The note: C as printed points along y for only F and R occupied ...
    c = equation5_as_printed(frozenset({BlockName.F, BlockName.R}))
    assert c[0] == pytest.approx(0.0) and c[1] > 0
    # ... while the stated intent is an entrance left or right.
    axis = entrance_axis(frozenset({BlockName.F, BlockName.R}))
    assert axis is not None and abs(axis[0]) == pytest.approx(1.0)


@pytest.mark.parametrize(("start_x", "p_side"), [(-60.0, -1), (80.0, 1)])
def test_front_and_rear_only_enters_left_or_right_nearer_to_start(start_x, p_side):
    sp = plan("F,R", start=(start_x, -100.0))
    assert sp.p is not None
    px, py = rel(sp.p)
    assert py == pytest.approx(0.0)
    assert px == pytest.approx(p_side * PC.push_radius_mm)
    assert sp.g_push.norm() == pytest.approx(PC.push_radius_mm)
    assert [w.kind for w in sp.waypoints] == [WaypointKind.APPROACH, WaypointKind.PUSH]


def test_figure_11b_enters_from_right_front_and_pushes_towards_obstacles():
    sp = plan("LF,LR,R")
    px, py = rel(sp.p)
    assert px > 0 and py < 0  # right-front corner
    g = sp.g_push
    # Pushes towards the left-rear, where the obstacles are.
    assert g.x < 0 and g.y > 0
    assert math.atan2(g.y, g.x) == pytest.approx(math.atan2(1, -math.sqrt(2)))


def test_figure_12_front_obstacles_p_behind_then_p_to_m():
    sp = plan("LF,F,RF", "RF")
    px, py = rel(sp.p)
    assert px == pytest.approx(0.0) and py == pytest.approx(50.0)  # behind the front obstacles
    assert sp.g_push.y < 0  # pushes outward, to the front
    # Top RF occupied: M is offset 3 mm away from it (left-rear), reached from P directly.
    assert sp.offset.norm() == pytest.approx(3.0)
    assert sp.offset.x < 0 and sp.offset.y > 0
    assert [w.kind for w in sp.waypoints] == [WaypointKind.APPROACH, WaypointKind.PUSH]
    assert sp.waypoints[-1].position == sp.m


@pytest.mark.parametrize("bottom", ["RF,RR", "RF,R"])
def test_figure_13b_right_bottom_berries_p_left_push_right(bottom):
    # The two printings of the example differ (B_RR or B_R); both push rightwards from the left.
    sp = plan(bottom, "RF,RR")
    px, _ = rel(sp.p)
    assert px < 0 and sp.g_push.x > 0
    assert sp.offset.x == pytest.approx(-3.0)  # away from the right neighbours


def test_figure_13b_printed_top_blocks_cancel_to_no_offset():
    # As printed, "on the right (T_F and T_R)": their vectors cancel, K = 0, so OM = 0.
    sp = plan("RF,RR", "F,R")
    assert sp.offset.norm() == 0.0
    assert sp.waypoints[-1].position == sp.origin


def test_figure_13c_leaf_below_to_the_right_is_pushed_right_from_the_left():
    sp = plan("F,R,RF,RR")
    px, _ = rel(sp.p)
    assert px == pytest.approx(-50.0) and sp.g_push.x == pytest.approx(50.0)
    assert sp.offset.norm() == 0


def test_no_push_when_bottom_empty_offset_only():
    sp = plan("", "LF,LR")
    assert sp.p is None and sp.g_push.norm() == 0
    assert sp.offset.x == pytest.approx(3.0)  # away from the left neighbour
    assert [w.kind for w in sp.waypoints] == [WaypointKind.APPROACH, WaypointKind.OFFSET]


def test_fully_surrounded_has_no_entrance():
    sp = plan("LF,LR,F,R,RF,RR")
    assert sp.p is None and "no entrance" in sp.entrance


def test_improved_keeps_p_out_of_an_occupied_block_where_the_paper_does_not():
    paper = plan("F,LR,RR")
    boxes = block_boxes(TARGET, SIZE)
    assert boxes[(Layer.BOTTOM, BlockName.F)].contains_xy(paper.p.x, paper.p.y)
    better = plan("F,LR,RR", rule="improved")
    assert not any(
        boxes[(Layer.BOTTOM, n)].contains_xy(better.p.x, better.p.y) for n in better.bottom_occupied
    )
    # And it reaches P from below the bottom blocks.
    assert better.waypoints[0].position.z < boxes[(Layer.BOTTOM, BlockName.F)].lo.z


@pytest.mark.parametrize("bottom", ["", "F", "LF,LR", "LF,LR,F,R,RF,RR"])
def test_improved_pushes_an_obstacle_under_the_target_at_its_height(bottom):
    blocks = blocks_from_names(parse_block_names(bottom, "bottom"), set())
    under = ObstacleBlocks(blocks.top, blocks.bottom, 50, under=30)
    assert under.under_occupied and not blocks.under_occupied
    s = Vec3(TARGET.x, TARGET.y - 120.0, TARGET.z - 100.0)
    tip = TARGET.z - SIZE[2] / 2
    pushes = plan_separation(under, TARGET, SIZE, s, PC, rule="improved")
    usual = plan_separation(blocks, TARGET, SIZE, s, PC, rule="improved")
    paper = plan_separation(under, TARGET, SIZE, s, PC, rule="paper")
    assert pushes.origin.z == pytest.approx(tip - UNDER_PUSH_MM)
    assert usual.origin.z == paper.origin.z == pytest.approx(tip - PC.approach_clearance_mm)
    # The obstacle counts as the front bottom block: a push wherever an entrance is left.
    assert BlockName.F in pushes.bottom_occupied
    assert pushes.pushes == (bottom != "LF,LR,F,R,RF,RR")
    if pushes.pushes:
        assert pushes.p.z == pytest.approx(tip - UNDER_PUSH_MM)
        assert "under the target" in pushes.entrance
    assert not paper.bottom_occupied - usual.bottom_occupied  # the paper's rule ignores it


def test_bad_input_is_a_clear_error():
    with pytest.raises(PlanningError, match="unknown block name 'XX'"):
        parse_block_names("LF,XX", "--bottom")
    with pytest.raises(PlanningError, match="width"):
        plan("F", size=(0.0, 30.0, 30.0))
    with pytest.raises(PlanningError, match="finite"):
        plan_separation(blocks_from_names(set(), set()), TARGET, SIZE, Vec3(math.nan, 0, 0), PC)


names = st.frozensets(st.sampled_from(list(BlockName)))
starts = st.tuples(st.floats(-300, 300), st.floats(-300, 300))
rules = st.sampled_from(["paper", "improved"])


@settings(max_examples=150, deadline=None)
@given(names, names, starts, rules)
def test_norms_are_r_or_zero(bottom, top, start, rule):
    sp = plan(",".join(bottom), ",".join(top), start, rule)
    assert sp.g_push.norm() == pytest.approx(PC.push_radius_mm) or sp.g_push.norm() == 0
    assert sp.offset.norm() == pytest.approx(PC.offset_mm) or sp.offset.norm() == 0
    assert (sp.p is None) == (sp.g_push.norm() == 0)
    assert sp.waypoints[-1].position == sp.m


@settings(max_examples=150, deadline=None)
@given(names, names, starts, rules)
def test_mirrored_inputs_give_mirrored_outputs(bottom, top, start, rule):
    a = plan(",".join(bottom), ",".join(top), start, rule)
    mb = ",".join(MIRROR_X[n] for n in bottom)
    mt = ",".join(MIRROR_X[n] for n in top)
    b = plan(mb, mt, (-start[0], start[1]), rule)
    # A tie between two entrances is broken front-then-left, which does not mirror.
    assume(not a.tie_broken and not b.tie_broken)
    assert b.g_push.x == pytest.approx(-a.g_push.x, abs=1e-9)
    assert b.g_push.y == pytest.approx(a.g_push.y, abs=1e-9)
    assert b.offset.x == pytest.approx(-a.offset.x, abs=1e-9)
    assert b.offset.y == pytest.approx(a.offset.y, abs=1e-9)


@settings(max_examples=150, deadline=None)
@given(names, starts, st.floats(18, 50))
def test_improved_path_never_starts_inside_an_occupied_block(bottom, start, diameter):
    size = (diameter, diameter, 1.2 * diameter)
    sp = plan(",".join(bottom), "", start, "improved", size)
    if sp.p is None:
        return
    boxes = block_boxes(TARGET, size)
    assert not any(boxes[(Layer.BOTTOM, n)].contains_xy(sp.p.x, sp.p.y) for n in bottom)


def test_paper_path_starts_inside_an_occupied_block_only_in_known_cases():
    # Exhaustive over the 64 bottom occupancies at the default berry size: eq (6) aims P into an
    # occupied block only when A points at one (documented in docs/separation.md).
    boxes = block_boxes(TARGET, SIZE)
    bad = []
    for mask in range(64):
        bottom = frozenset(n for i, n in enumerate(BlockName) if mask >> i & 1)
        for sx in (-100.0, 100.0):
            sp = plan(",".join(bottom), "", (sx, -120.0))
            if sp.p is not None and any(
                boxes[(Layer.BOTTOM, n)].contains_xy(sp.p.x, sp.p.y) for n in bottom
            ):
                bad.append("".join(sorted(bottom)))
    assert bad, "expected eq (6) to aim into an occupied block for some occupancies"
    assert "FLRRR" in bad  # F, LR, RR: A points to the front, into F


def test_the_push_depth_under_an_obstacle_is_the_planning_key():
    blocks = blocks_from_names(set(), set())
    under = ObstacleBlocks(blocks.top, blocks.bottom, 50, under=30)
    s = Vec3(TARGET.x, TARGET.y - 120.0, TARGET.z - 100.0)
    deeper = PC.model_copy(update={"under_push_mm": 12.0})
    plan = plan_separation(under, TARGET, SIZE, s, deeper, rule="improved")
    assert plan.origin.z == pytest.approx(TARGET.z - SIZE[2] / 2 - 12.0)
    assert "push 12 mm under its tip" in plan.entrance
