"""Paired comparisons on the same targets: the counts and the exact sign test."""

import pytest

from harvestbot.eval.paired import compare, sign_test_p
from harvestbot.eval.protocol import TrialSpec
from harvestbot.eval.trial import Attempt, TargetResult, TrialResult


def target(berry: str, first: bool, second: bool = False) -> TargetResult:
    attempts = [
        Attempt(1, "picked" if first else "failed", None if first else "not_detected", 1.0, 1)
    ]
    if not first:
        attempts.append(Attempt(2, "picked" if second else "failed", None, 1.0, 1))
    return TargetResult(berry, 30.0, 0.0, -50.0, tuple(attempts))


def trial(config: str, growth: str, seed: int, *targets: TargetResult) -> TrialResult:
    return TrialResult(TrialSpec(config, "type", growth, 0, seed, 2), "completed", "", targets)


def test_the_sign_test_is_exact_and_two_sided():
    assert sign_test_p(0, 0) == 1.0
    assert sign_test_p(8, 1) == pytest.approx(20 / 512)  # 2 * (1 + 9) / 2**9
    assert sign_test_p(1, 8) == sign_test_p(8, 1)
    assert sign_test_p(5, 5) == 1.0
    assert sign_test_p(10, 0) == pytest.approx(2 / 1024)


def test_wins_and_losses_are_counted_on_the_same_targets():
    results = [
        trial("new", "E", 10001, target("b1", True), target("b2", False, True)),
        trial("old", "E", 10001, target("b1", False), target("b2", True)),
        trial("new", "A", 10002, target("b1", True)),
        trial("old", "A", 10002, target("b1", True)),
        # A target only one configuration ran is not a pair.
        trial("new", "A", 10003, target("b1", True)),
    ]
    by = {(c.measure, c.growth): c for c in compare(results, "new", "old")}
    e = by[("first", "E")]
    assert (e.pairs, e.wins, e.losses, e.both, e.neither) == (2, 1, 1, 0, 0)
    assert e.diff_points == 0.0 and e.p_value == 1.0
    two = by[("two", "E")]
    # b1: new picks it first time, old never; b2: new on its second attempt, old on its first.
    assert (two.wins, two.losses, two.both, two.neither) == (1, 0, 1, 0)
    assert two.diff_points == 50.0 and two.p_value == 1.0
    every = by[("first", "all")]
    assert (every.pairs, every.wins, every.losses, every.both) == (3, 1, 1, 1)
    assert ("first", "B") not in by  # no B targets
