"""Paired comparisons of two configurations on the same targets.

Every configuration of an evaluation or a sweep sees the same scenes, so each target is picked
or missed by both: the comparison that decides is on the targets where they differ (``wins``:
picked by the setting only; ``losses``: by the baseline only). Under "no difference" a
discordant target is equally likely to fall either way, so the two-sided exact sign test on
(wins, losses) is McNemar's exact test for paired proportions (``scipy.stats.binomtest``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

from scipy.stats import binomtest

from harvestbot.eval.protocol import TYPES
from harvestbot.eval.trial import TrialResult

#: The two measures of Table 2.
MEASURES = ("first", "two")
#: The row pooling every growth type.
ALL_TYPES = "all"


@dataclass(frozen=True, slots=True)
class Comparison:
    """One setting against the baseline on one measure and growth type (or all types)."""

    setting: str
    baseline: str
    measure: str  # "first": picked on the first attempt; "two": within two attempts
    growth: str  # a growth type or "all"
    pairs: int  # targets both ran
    wins: int  # picked by the setting only
    losses: int  # picked by the baseline only
    both: int
    neither: int
    diff_points: float  # the setting's rate minus the baseline's, percentage points
    p_value: float  # two-sided exact sign test (exact McNemar) on wins vs losses

    def as_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        return asdict(self)


def sign_test_p(wins: int, losses: int) -> float:
    """Two-sided exact sign test of ``wins`` against ``losses`` (1.0 when there are none)."""
    n = wins + losses
    if n == 0:
        return 1.0
    return float(binomtest(wins, n, 0.5, alternative="two-sided").pvalue)


def target_outcomes(
    results: Sequence[TrialResult], config: str
) -> dict[str, tuple[str, bool, bool]]:
    """Per target of ``config``'s growth-type trials: (type, first attempt ok, within two ok),
    keyed by scene and berry so the same target of another configuration has the same key."""
    out = {}
    for r in results:
        if r.spec.config != config or r.spec.kind != "type" or r.spec.growth is None:
            continue
        for x in r.targets:
            out[f"{r.spec.growth}#{r.spec.scene_seed}/{x.berry_id}"] = (
                r.spec.growth,
                x.first_ok,
                x.two_ok,
            )
    return out


def compare(results: Sequence[TrialResult], setting: str, baseline: str) -> list[Comparison]:
    """``setting`` against ``baseline`` per measure, per growth type and over all types."""
    mine, theirs = target_outcomes(results, setting), target_outcomes(results, baseline)
    shared = sorted(mine.keys() & theirs.keys())
    out = []
    for m, measure in enumerate(MEASURES):
        for growth in [t.value for t in TYPES] + [ALL_TYPES]:
            keys = [k for k in shared if growth in (ALL_TYPES, mine[k][0])]
            if not keys:
                continue
            a = [mine[k][1 + m] for k in keys]
            b = [theirs[k][1 + m] for k in keys]
            wins = sum(x and not y for x, y in zip(a, b, strict=True))
            losses = sum(y and not x for x, y in zip(a, b, strict=True))
            both = sum(x and y for x, y in zip(a, b, strict=True))
            out.append(
                Comparison(
                    setting,
                    baseline,
                    measure,
                    growth,
                    len(keys),
                    wins,
                    losses,
                    both,
                    len(keys) - wins - losses - both,
                    round(100.0 * (wins - losses) / len(keys), 1),
                    round(sign_test_p(wins, losses), 4),
                )
            )
    return out
