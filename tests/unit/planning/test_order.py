"""Harvest order and rail rules: paper rules, the optimal search, safety over random areas."""

import itertools
import math
import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from harvestbot.config.models import RobotConfig
from harvestbot.core.errors import PlanningError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId, BlockName, Target
from harvestbot.planning.order import plan_order
from harvestbot.planning.rail import (
    ArmRailState,
    RailAction,
    Span,
    Workspace,
    check_spans,
    decide,
)
from harvestbot.planning.separation import blocks_from_names

CFG = RobotConfig()
#: The suite runs this many random areas; HARVESTBOT_SAFETY_EXAMPLES=10000 runs the full target.
SAFETY_EXAMPLES = int(os.environ.get("HARVESTBOT_SAFETY_EXAMPLES", "300"))


def berry(tid, x, z=330.0, y=300.0, d=34.0, bottom=(), top=()):
    return Target(tid, Vec3(x, y, z), d, blocks_from_names(set(bottom), set(top)))


def test_paper_default_left_to_right_and_right_to_left_rule():
    # Q_a1L = 1 < Q_a2L = 2 and Q_a1R = 1 <= Q_a2R = 1: both arms right to left.
    ts = [berry("a", 150), berry("b", 450), berry("c", 650), berry("d", 820), berry("e", 1000)]
    plan = plan_order(ts, 2, CFG, "paper")
    assert plan.arm(ArmId.ARM1).direction == "RL"
    assert plan.order(ArmId.ARM1) == ("b", "a")
    assert plan.order(ArmId.ARM2) == ("e", "d", "c")
    # Q_a1L >= Q_a2L: left to right (the paper's always-safe case).
    ts = [berry("a", 100), berry("b", 200), berry("c", 650), berry("d", 1000)]
    plan = plan_order(ts, 2, CFG, "paper")
    assert plan.arm(ArmId.ARM1).direction == "LR"
    assert plan.order(ArmId.ARM1) == ("a", "b") and plan.order(ArmId.ARM2) == ("c", "d")
    assert plan.boundary_x_mm == 600.0


def test_column_is_picked_bottom_to_top():
    ts = [berry("high", 300, z=380), berry("low", 305, z=320), berry("far", 900)]
    for method in ("paper", "optimal", "one_arm"):
        plan = plan_order(ts, 2, CFG, method)  # type: ignore[arg-type]
        order = [t for a in plan.arms for t in a.targets]
        assert order.index("low") < order.index("high"), method


def test_optimal_beats_paper_on_an_unbalanced_area_by_moving_the_boundary():
    ts = [berry(f"t{i}", 80 + 70 * i) for i in range(7)] + [berry("r", 1100)]
    paper = plan_order(ts, 2, CFG, "paper")
    best = plan_order(ts, 2, CFG, "optimal")
    assert best.makespan_s < paper.makespan_s - 3.0
    assert best.boundary_x_mm is not None and best.boundary_x_mm < 600


def test_optimal_is_exact_over_boundaries_and_directions():
    ts = [
        berry("a", 120, bottom={BlockName.F}),
        berry("b", 330, z=300),
        berry("c", 520, top={BlockName.LF}),
        berry("d", 610),
        berry("e", 760, bottom={BlockName.RR, BlockName.LR}),
        berry("f", 1050),
    ]
    best = plan_order(ts, 2, CFG, "optimal")
    ids = sorted(ts, key=lambda t: t.position.x)
    brute = math.inf
    refused: list[str] = []
    for k in range(len(ids) + 1):
        for d1, d2 in itertools.product((1, -1), repeat=2):
            left = [t.target_id for t in ids[:k]][::d1]
            right = [t.target_id for t in ids[k:]][::d2]
            try:
                p = plan_order(
                    ts, 2, CFG, "optimal", sequences={ArmId.ARM1: left, ArmId.ARM2: right}
                )
            except PlanningError as e:
                refused.append(str(e))
                continue
            brute = min(brute, p.makespan_s)
    assert all("cannot reach" in r for r in refused)
    assert best.makespan_s == pytest.approx(brute, abs=0.05)


def test_one_arm_takes_everything_in_reach_and_marks_the_rest():
    ts = [berry("a", 100), berry("b", 500), berry("c", 1100)]
    plan = plan_order(ts, 2, CFG, "one_arm")
    assert [a.arm for a in plan.arms] == [ArmId.ARM1]
    assert set(plan.order(ArmId.ARM1)) == {"a", "b"}
    (u,) = plan.unreachable
    assert u.target_id == "c" and "arm1 x limits" in u.reason


def test_unreachable_and_bad_targets_are_marked_not_raised():
    ts = [
        berry("ok", 500),
        berry("far", 1500),
        berry("high", 500 + 400, z=499),
        Target("nan", Vec3(math.nan, 300, 300), 30.0),
        Target("tiny", Vec3(700, 300, 300), 0.0),
    ]
    plan = plan_order(ts, 2, CFG, "optimal")
    reasons = {u.target_id: u.reason for u in plan.unreachable}
    assert set(reasons) == {"far", "high", "nan", "tiny"}
    assert "x = " in reasons["far"] and "z = " in reasons["high"]
    assert "finite" in reasons["nan"] and "diameter" in reasons["tiny"]
    assert [t for a in plan.arms for t in a.targets] == ["ok"]


def test_bad_requests_raise_planning_errors():
    with pytest.raises(PlanningError, match="start of arm2"):
        plan_order([], 2, CFG, "paper", {ArmId.ARM2: Vec3(100, 0, 0)})
    with pytest.raises(PlanningError, match="closer than the safety distance"):
        plan_order([], 2, CFG, "paper", {ArmId.ARM1: Vec3(500, 0, 0), ArmId.ARM2: Vec3(600, 0, 0)})
    with pytest.raises(PlanningError, match="duplicate"):
        plan_order([berry("a", 100), berry("a", 200)], 2, CFG)
    with pytest.raises(PlanningError, match="method"):
        plan_order([], 2, CFG, "fastest")  # type: ignore[arg-type]


def test_pick_timing_is_near_the_paper():
    plan = plan_order([berry("a", 400, bottom={BlockName.F})], 1, CFG, "one_arm")
    (pick,) = plan.arm(ArmId.ARM1).pick_plans
    kinds = [p.name for p in pick.phases]
    assert kinds[:3] == ["approach", "push", "search_lift"]
    assert "cut" in kinds and kinds[-1] == "retreat"
    # The paper's one-arm manipulation time was 6.1 s per berry including travel.
    assert 3.0 < pick.duration_s < 8.0


def test_checker_finds_a_violation_and_decide_follows_section_6_3():
    a1 = [Span(0, 2, 400, 450, "pick")]
    a2 = [Span(1, 3, 600, 620, "pick")]
    (v,) = check_spans(a1, a2, 300)
    assert v.gap_mm == 150 and (v.t0_s, v.t1_s) == (1, 2)
    assert check_spans(a1, [Span(2, 3, 600, 620, "pick")], 300) == []
    lim = (300.0, 1200.0)
    primary = ArmRailState(ArmId.ARM1, 400, 500, picking=False)
    sec_pick = ArmRailState(ArmId.ARM2, 700, 700, picking=True)
    sec_idle = ArmRailState(ArmId.ARM2, 700, 650, picking=False)
    assert decide(primary, sec_pick, 300, (0, 900)).action == RailAction.WAIT
    assert decide(sec_pick, primary, 300, lim).action == RailAction.PROCEED
    d = decide(sec_idle, primary, 300, lim)
    assert d.action == RailAction.RETREAT and d.safe_x_mm == 800
    # Near the rail's end the retreat drops its own margin, and fails only without room at all.
    near_end = ArmRailState(ArmId.ARM1, 800, 830, picking=False, reserve_mm=50)
    sec_margin = ArmRailState(ArmId.ARM2, 1000, 950, picking=False, reserve_mm=50)
    assert decide(sec_margin, near_end, 300, lim).safe_x_mm == 1200
    too_near = ArmRailState(ArmId.ARM1, 800, 880, picking=False, reserve_mm=50)
    with pytest.raises(PlanningError, match=r"arm2: no safe x to retreat to \(needs 1230 mm"):
        decide(sec_margin, too_near, 300, lim)
    far = ArmRailState(ArmId.ARM2, 1000, 1000, picking=False)
    assert decide(primary, far, 300, (0, 900)).action == RailAction.PROCEED


def test_workspace_violation_names_the_axis_and_limits():
    ws = Workspace.from_config(CFG.arm(ArmId.ARM1))
    assert ws.violation(Vec3(950, 100, 100), "P") == "P x = 950.0 mm outside arm1 x limits [0, 900]"
    assert ws.violation(Vec3(100, 100, 100)) is None


@st.composite
def areas(draw):
    n = draw(st.integers(0, 12))
    ts = []
    for i in range(n):
        ts.append(
            Target(
                f"t{i}",
                Vec3(
                    draw(st.floats(0, 1200)),
                    draw(st.floats(240, 360)),
                    draw(st.floats(200, 440)),
                ),
                draw(st.floats(15, 55)),
                blocks_from_names(
                    draw(st.frozensets(st.sampled_from(list(BlockName)))),
                    draw(st.frozensets(st.sampled_from(list(BlockName)))),
                ),
            )
        )
    return ts


@settings(
    max_examples=SAFETY_EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(areas(), st.floats(0, 600), st.floats(600, 1200), st.sampled_from(["paper", "improved"]))
def test_no_safety_violation_for_either_order(ts, x1, x2, rule):
    starts = {ArmId.ARM1: Vec3(min(x1, 900), 0, 0), ArmId.ARM2: Vec3(max(x2, 300), 0, 0)}
    if starts[ArmId.ARM2].x - starts[ArmId.ARM1].x < CFG.rail.safety_distance_mm:
        starts = None
    for method in ("paper", "optimal"):
        plan = plan_order(ts, 2, CFG, method, starts, rule=rule)  # type: ignore[arg-type]
        assert plan.violations() == []
        planned = [t for a in plan.arms for t in a.targets]
        assert len(planned) + len(plan.unreachable) == len(ts)
        assert len(set(planned)) == len(planned)


xs = st.floats(0, 1200)


@settings(max_examples=200, deadline=None)
@given(xs, st.one_of(st.none(), xs), xs, st.one_of(st.none(), xs), st.booleans(), st.booleans())
def test_decide_never_lets_an_arm_into_the_safety_distance(x1, t1, x2, t2, pick1, pick2):
    a1 = ArmRailState(ArmId.ARM1, x1, t1, pick1, reserve_mm=20)
    a2 = ArmRailState(ArmId.ARM2, x2, t2, pick2, reserve_mm=20)
    safety = 300.0
    for me, other, lim in ((a1, a2, (0.0, 900.0)), (a2, a1, (300.0, 1200.0))):
        try:
            d = decide(me, other, safety, lim)
        except PlanningError as e:
            why = str(e)
            assert me.arm == ArmId.ARM2, why
            continue
        left, right = (
            (me.hull(), other.hull()) if me.arm == ArmId.ARM1 else (other.hull(), me.hull())
        )
        if d.action == RailAction.PROCEED and not (me.arm == ArmId.ARM2 and me.picking):
            assert right[0] - left[1] >= safety - 1e-6
        if d.action == RailAction.RETREAT:
            assert me.arm == ArmId.ARM2 and not me.picking
            # Only a retreat to the rail's end, where the arm then stands still, drops its margin.
            margin = 0.0 if d.safe_x_mm == lim[1] else me.reserve_mm
            assert d.safe_x_mm - margin - other.hull()[1] >= safety - 1e-6
        if d.standing_still:
            assert d.action == RailAction.WAIT and me.x_mm >= lim[1] - 1e-6
            assert me.x_mm - other.hull()[1] >= safety - 1e-6
        if me.arm == ArmId.ARM1:
            assert d.action != RailAction.RETREAT  # the primary keeps priority


def test_more_berries_than_the_exact_limit_use_the_heuristic_safely():
    ts = [berry(f"t{i}", 60 + 68 * i, z=300 + (i % 3) * 20) for i in range(16)]
    best = plan_order(ts, 2, CFG, "optimal")
    paper = plan_order(ts, 2, CFG, "paper")
    assert best.violations() == [] and paper.violations() == []
    assert sum(len(a.targets) for a in best.arms) == 16
    assert best.makespan_s <= paper.makespan_s + 0.5


def test_punnet_swap_time_adds_the_trip_to_the_configured_exchange():
    from harvestbot.planning.pick import punnet_swap_duration_s

    here, station = Vec3(600, 300, 250), Vec3(0, 100, 250)
    t = punnet_swap_duration_s(here, station, CFG.motion)
    trip = 600 / 600 + 600 / 2000  # x dominates: 600 mm at 600 mm/s, 2000 mm/s^2
    assert t == pytest.approx(CFG.motion.punnet_swap_time_s + 2 * trip)


def test_a_wider_safety_distance_narrows_the_reach_instead_of_deadlocking():
    from harvestbot.config.models import RailConfig

    wide = CFG.model_copy(update={"rail": RailConfig(safety_distance_mm=600)})
    ts = [berry(f"t{i}", 100 + 100 * i) for i in range(11)]
    for method in ("paper", "optimal"):
        plan = plan_order(ts, 2, wide, method)  # type: ignore[arg-type]
        assert plan.violations() == []
        reasons = {u.target_id: u.reason for u in plan.unreachable}
        assert "t5" in reasons  # x = 600: neither arm can pick there and let the other pass
        assert len(reasons) + sum(len(a.targets) for a in plan.arms) == 11
