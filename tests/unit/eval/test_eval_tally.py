"""Tables 2-4 and the checks from hand-made trial results."""

from harvestbot.eval.protocol import TrialSpec
from harvestbot.eval.tally import checks, tables_for, wilson_interval
from harvestbot.eval.trial import Attempt, TargetResult, TrialResult


def target(*attempts: tuple[str, str | None]) -> TargetResult:
    made = tuple(Attempt(k + 1, o, c, 5.0, 1) for k, (o, c) in enumerate(attempts))
    return TargetResult("p1-b1", 34.0, 0.0, -150.0, made)


def trial(config: str, growth: str, k: int, *targets: TargetResult) -> TrialResult:
    spec = TrialSpec(config, "type", growth, k, k, 2)
    return TrialResult(spec, "completed", "", targets, pick_times_s=(5.0,))


def cycle(config: str, arms: int, picked: int, span_s: float) -> TrialResult:
    spec = TrialSpec(config, "cycle", None, 0, 7, arms, picked)
    return TrialResult(spec, "completed", "", picked=picked, manipulation_s=span_s)


def test_table2_counts_first_and_second_attempts():
    results = [
        trial(
            "paper",
            "B",
            0,
            target(("picked", None)),
            target(("failed", "swinging_after_neighbour_pick"), ("picked", None)),
        ),
        trial("paper", "B", 1, target(("failed", "not_detected"), ("failed", "not_detected"))),
    ]
    t = tables_for("paper", results)
    row = t.table2["B"]
    assert (row["targets"], row["first"], row["within_two"], row["unpicked"]) == (3, 1, 2, 1)
    assert row["first_rate"] == 33.3 and row["two_rate"] == 66.7
    # Table 3 counts every failed attempt: both of the never-detected target.
    assert t.table3["B"] == {"not_detected": 2, "swinging_after_neighbour_pick": 1}
    assert t.table2["A"]["targets"] == 0
    assert [loc["first_ok"] for loc in t.locations] == [True, False, False]


def test_table4_means_and_speedup():
    results = [cycle("paper", 1, 2, 12.0), cycle("paper", 1, 4, 20.0), cycle("paper", 2, 6, 24.0)]
    t4 = tables_for("paper", results).table4
    assert t4["1"]["mean_of_tests_s"] == 5.5  # (6.0 + 5.0) / 2
    assert t4["1"]["mean_per_berry_s"] == 5.33  # pooled: 32 s / 6 berries
    assert t4["2"]["mean_per_berry_s"] == 4.0
    assert t4["speedup"] == round(5.33 / 4.0, 3)


def test_checks_compare_configurations_and_the_paper():
    a_ok = [trial("paper", "A", k, target(("picked", None))) for k in range(9)]
    a_fail = [trial("paper", "A", 9, target(("failed", "too_big_for_gripper"), ("picked", None)))]
    bot = [trial("harvestbot", "A", k, target(("picked", None))) for k in range(10)]
    tables = {n: tables_for(n, a_ok + a_fail + bot) for n in ("paper", "harvestbot")}
    by_name = {c.name: c for c in checks(tables)}
    calib = by_name["paper A: first attempt within 12 points of Table 2"]
    assert calib.ok and "90.0 % vs 97.1 %" in calib.detail
    assert by_name["harvestbot beats paper on type A's first attempt"].ok
    assert "paper B: first attempt within 12 points of Table 2" not in by_name  # no B trials
    assert by_name["paper: no trial stopped as hung"].ok


def test_table4_checks_compare_times_as_well_as_the_speedup():
    # harvestbot faster with either number of arms, yet with the smaller ratio: a faster single
    # arm lowers the speedup, so the times are checked too.
    results = [cycle("paper", 1, 4, 36.0), cycle("paper", 2, 8, 48.0)]
    results += [cycle("harvestbot", 1, 4, 28.0), cycle("harvestbot", 2, 8, 40.0)]
    tables = {n: tables_for(n, results) for n in ("paper", "harvestbot")}
    by_name = {c.name: c for c in checks(tables)}
    one = by_name["harvestbot beats paper on the time per picked berry with 1 arm(s)"]
    two = by_name["harvestbot beats paper on the time per picked berry with 2 arm(s)"]
    assert one.ok and "7.00 s vs 9.00 s (the paper measured 6.1 s)" in one.detail
    assert two.ok and "5.00 s vs 6.00 s" in two.detail
    speedup = by_name["harvestbot beats paper on the two-arm speedup"]
    assert not speedup.ok and speedup.detail.startswith("1.40x vs 1.50x per picked berry")


def test_rates_carry_their_sampling_interval_and_the_paired_difference():
    assert wilson_interval(0, 0) == (0.0, 100.0)
    lo, hi = wilson_interval(28, 37)  # the paper's type C: 75.7 %
    assert 59.0 < lo < 61.0 and 86.0 < hi < 88.0
    assert wilson_interval(37, 37)[1] == 100.0
    paper = [trial("paper", "C", k, target(("picked", None))) for k in range(3)]
    paper += [trial("paper", "C", 3, target(("failed", "not_detected"), ("failed", None)))]
    bot = [trial("harvestbot", "C", 0, target(("failed", "too_big_for_gripper"), ("picked", None)))]
    bot += [trial("harvestbot", "C", k, target(("picked", None))) for k in (1, 2, 3)]
    tables = {n: tables_for(n, paper + bot) for n in ("paper", "harvestbot")}
    assert tables["paper"].table2["C"]["first_ci95"] == list(wilson_interval(3, 4))
    beats = {c.name: c for c in checks(tables)}["harvestbot beats paper on type C's first attempt"]
    assert not beats.ok  # 3 of 4 each
    assert "1 picked by harvestbot only, 1 by paper only" in beats.detail
