"""The three tables (and the checks of issue 9) from the trials of one evaluation."""

from __future__ import annotations

import math
import statistics
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

from harvestbot.eval.protocol import (
    CAUSES,
    PAPER_TABLE2,
    PAPER_TABLE3,
    PAPER_TABLE4,
    PAPER_TABLE4_MEAN_S,
    TYPES,
)
from harvestbot.eval.trial import TrialResult

#: With ``paper`` each type's first-attempt rate should land this close to Table 2 (points).
CALIBRATION_POINTS = 12.0
#: ``harvestbot`` should pick at least this share of type E targets on the first attempt (%).
TYPE_E_TARGET_PCT = 20.0

FORMAT = "harvestbot-eval/1"


@dataclass(frozen=True, slots=True)
class Check:
    """One target of the issue, measured."""

    name: str
    ok: bool
    detail: str
    growth: str | None = None  # the growth type the check is about, if one


@dataclass
class ConfigTables:
    """Tables 2-4 and the plot data of one configuration."""

    name: str
    table2: dict[str, dict[str, float | int]] = field(default_factory=dict)
    table3: dict[str, dict[str, int]] = field(default_factory=dict)
    table4: dict[str, object] = field(default_factory=dict)
    pick_times_s: list[float] = field(default_factory=list)
    fail_times_s: list[float] = field(default_factory=list)
    locations: list[dict[str, object]] = field(default_factory=list)
    aborted: list[str] = field(default_factory=list)
    faulted: list[str] = field(default_factory=list)  # runs that ended faulted or stopped
    cpu_s: float = 0.0

    def as_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        return {
            "table2": self.table2,
            "table3": self.table3,
            "table4": self.table4,
            "pick_times_s": self.pick_times_s,
            "fail_times_s": self.fail_times_s,
            "locations": self.locations,
            "aborted": self.aborted,
            "faulted": self.faulted,
            "cpu_s": round(self.cpu_s, 2),
        }


def _rate(n: int, d: int) -> float:
    return round(100.0 * n / d, 1) if d else 0.0


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a rate of ``k`` in ``n`` (percent): how far a type's rate
    over the paper's few dozen targets may lie from the rate its scenes would give in the long
    run (34-44 targets: about +-15 points)."""
    if n == 0:
        return (0.0, 100.0)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (round(100 * max(0.0, centre - half), 1), round(100 * min(1.0, centre + half), 1))


def tables_for(name: str, results: Sequence[TrialResult]) -> ConfigTables:
    """Tables 2-4 of configuration ``name`` from its trials."""
    mine = [r for r in results if r.spec.config == name]
    out = ConfigTables(name)
    out.cpu_s = sum(r.cpu_s for r in mine)
    out.aborted = [
        f"{r.spec.label} (scene seed {r.spec.scene_seed}): {r.message}"
        for r in mine
        if r.run_state == "aborted"
    ]
    out.faulted = [
        f"{r.spec.label} (scene seed {r.spec.scene_seed}): {r.run_state}: {r.message}"
        for r in mine
        if r.run_state not in ("completed", "aborted")
    ]
    for t in TYPES:
        trials = [r for r in mine if r.spec.kind == "type" and r.spec.growth == t.value]
        targets = [x for r in trials for x in r.targets]
        first = sum(x.first_ok for x in targets)
        two = sum(x.two_ok for x in targets)
        out.table2[t.value] = {
            "targets": len(targets),
            "first": first,
            "within_two": two,
            "unpicked": len(targets) - two,
            "first_rate": _rate(first, len(targets)),
            "two_rate": _rate(two, len(targets)),
            "first_ci95": list(wilson_interval(first, len(targets))),
            "two_ci95": list(wilson_interval(two, len(targets))),
        }
        causes: Counter[str] = Counter()
        for x in targets:
            for a in x.attempts:
                if a.outcome != "picked" and a.cause is not None:
                    causes[a.cause] += 1
        out.table3[t.value] = {c: causes[c] for c in CAUSES if causes[c]}
        for r in trials:
            out.pick_times_s.extend(r.pick_times_s)
            out.fail_times_s.extend(r.fail_times_s)
            for x in r.targets:
                first_attempt = x.attempts[0] if x.attempts else None
                out.locations.append(
                    {
                        "type": t.value,
                        # Scene and berry: the same target in every configuration.
                        "target": f"{t.value}#{r.spec.scene_seed}/{x.berry_id}",
                        "dx_mm": x.dx_mm,
                        "dz_mm": x.dz_mm,
                        "first_ok": x.first_ok,
                        "cause": None if first_attempt is None else first_attempt.cause,
                    }
                )
    out.table4 = _table4([r for r in mine if r.spec.kind == "cycle"])
    return out


def _table4(trials: Sequence[TrialResult]) -> dict[str, object]:
    per_arms: dict[str, object] = {}
    means: dict[int, float | None] = {}
    for arms in (1, 2):
        tests = [r for r in trials if r.spec.arms == arms]
        rows = [
            {
                "test": k + 1,
                "ripe": r.spec.ripe,
                "picked": r.picked,
                "manipulation_s": r.manipulation_s,
                "per_berry_s": None if r.per_berry_s is None else round(r.per_berry_s, 2),
                "scene_seed": r.spec.scene_seed,
                "run_state": r.run_state,
            }
            for k, r in enumerate(tests)
        ]
        values = [r.per_berry_s for r in tests if r.per_berry_s is not None]
        # Pooled over the tests (all manipulation time / all picked berries): an area where a
        # pick or two failed counts by its berries, not as one test among equals.
        picked = sum(r.picked for r in tests)
        span = sum(r.manipulation_s or 0.0 for r in tests)
        attempts = sum(r.attempts_made for r in tests)
        means[arms] = round(span / picked, 2) if picked else None
        per_arms[str(arms)] = {
            "tests": rows,
            "mean_per_berry_s": means[arms],
            "mean_of_tests_s": round(statistics.fmean(values), 2) if values else None,
            "per_attempt_s": round(span / attempts, 2) if attempts else None,
            "picked": picked,
            "ripe": sum(r.spec.ripe or 0 for r in tests),
        }
    m1, m2 = means[1], means[2]
    per_arms["speedup"] = round(m1 / m2, 3) if m1 and m2 else None
    a1 = per_arms["1"]["per_attempt_s"]  # type: ignore[index]
    a2 = per_arms["2"]["per_attempt_s"]  # type: ignore[index]
    per_arms["speedup_per_attempt"] = round(a1 / a2, 3) if a1 and a2 else None
    return per_arms


def paper_tables() -> dict[str, object]:
    """The paper's Tables 2-4 in the same shape as ``ConfigTables``."""
    t2 = {
        t.value: {
            "targets": row.targets,
            "first": row.first,
            "within_two": row.within_two,
            "unpicked": row.unpicked,
            "first_rate": round(row.first_rate, 1),
            "two_rate": round(row.two_rate, 1),
        }
        for t, row in PAPER_TABLE2.items()
    }
    t3 = {t.value: dict(c) for t, c in PAPER_TABLE3.items()}
    t4: dict[str, object] = {
        str(arms): {
            "tests": [
                {"test": k + 1, "picked": n, "per_berry_s": s} for k, (n, s) in enumerate(rows)
            ],
            "mean_per_berry_s": PAPER_TABLE4_MEAN_S[arms],
        }
        for arms, rows in PAPER_TABLE4.items()
    }
    t4["speedup"] = round(PAPER_TABLE4_MEAN_S[1] / PAPER_TABLE4_MEAN_S[2], 3)
    return {"table2": t2, "table3": t3, "table4": t4}


def checks(tables: dict[str, ConfigTables]) -> list[Check]:
    """The targets of issue 9 that these configurations allow to check."""
    out: list[Check] = []
    paper = tables.get("paper")
    bot = tables.get("harvestbot")
    if paper is not None:
        for t in TYPES:
            got = float(paper.table2[t.value]["first_rate"])
            want = PAPER_TABLE2[t].first_rate
            if paper.table2[t.value]["targets"]:
                lo, hi = paper.table2[t.value]["first_ci95"]  # type: ignore[misc]
                out.append(
                    Check(
                        f"paper {t.value}: first attempt within {CALIBRATION_POINTS:.0f} points "
                        "of Table 2",
                        abs(got - want) <= CALIBRATION_POINTS,
                        f"{got:.1f} % vs {want:.1f} % ({got - want:+.1f}; 95 % interval of this "
                        f"run's rate {lo:.0f}-{hi:.0f} %)",
                        t.value,
                    )
                )
    if paper is not None and bot is not None:
        for t in TYPES:
            b = float(bot.table2[t.value]["first_rate"])
            p = float(paper.table2[t.value]["first_rate"])
            if bot.table2[t.value]["targets"]:
                won, lost = _discordant(bot, paper, t.value)
                out.append(
                    Check(
                        f"harvestbot beats paper on type {t.value}'s first attempt",
                        b > p,
                        f"{b:.1f} % vs {p:.1f} % (on the same targets: {won} picked by harvestbot "
                        f"only, {lost} by paper only)",
                        t.value,
                    )
                )
        out += _table4_checks(bot.table4, paper.table4)
    if bot is not None and bot.table2["E"]["targets"]:
        e = float(bot.table2["E"]["first_rate"])
        out.append(
            Check(
                f"harvestbot type E first attempt >= {TYPE_E_TARGET_PCT:.0f} %",
                e >= TYPE_E_TARGET_PCT,
                f"{e:.1f} %",
                "E",
            )
        )
    for tab in tables.values():
        out.append(
            Check(
                f"{tab.name}: no trial stopped as hung",
                not tab.aborted,
                "; ".join(tab.aborted) if tab.aborted else "all trials ran to the end",
            )
        )
        out.append(
            Check(
                f"{tab.name}: every run completed (no device or safety fault)",
                not tab.faulted,
                "; ".join(tab.faulted) if tab.faulted else "all runs completed",
            )
        )
    return out


def _table4_checks(bot: dict[str, object], paper: dict[str, object]) -> list[Check]:
    """The two-arm speedup, and (since a ratio of two times also rises when the one-arm time
    gets worse) the time per picked berry with each number of arms."""
    out: list[Check] = []
    for arms in ("1", "2"):
        b, p = (t.get(arms) for t in (bot, paper))
        mb = b.get("mean_per_berry_s") if isinstance(b, dict) else None
        mp = p.get("mean_per_berry_s") if isinstance(p, dict) else None
        if isinstance(mb, float) and isinstance(mp, float):
            field_s = PAPER_TABLE4_MEAN_S[int(arms)]
            out.append(
                Check(
                    f"harvestbot beats paper on the time per picked berry with {arms} arm(s)",
                    mb < mp,
                    f"{mb:.2f} s vs {mp:.2f} s (the paper measured {field_s} s)",
                )
            )
    sb, sp = bot.get("speedup"), paper.get("speedup")
    if isinstance(sb, float) and isinstance(sp, float):
        ab, ap = bot.get("speedup_per_attempt"), paper.get("speedup_per_attempt")
        per_attempt = (
            f"; per attempt {ab:.2f}x vs {ap:.2f}x"
            if isinstance(ab, float) and isinstance(ap, float)
            else ""
        )
        out.append(
            Check(
                "harvestbot beats paper on the two-arm speedup",
                sb > sp,
                f"{sb:.2f}x vs {sp:.2f}x per picked berry{per_attempt} (the paper measured "
                "6.1 s / 4.6 s = 1.33x)",
            )
        )
    return out


def _discordant(a: ConfigTables, b: ConfigTables, growth: str) -> tuple[int, int]:
    """Targets of one type picked first time by ``a`` but not ``b``, and the other way round
    (the configurations see the same scenes: their difference is in these targets)."""
    mine, theirs = (
        {loc["target"]: bool(loc["first_ok"]) for loc in t.locations if loc["type"] == growth}
        for t in (a, b)
    )
    both = mine.keys() & theirs.keys()
    won = sum(mine[k] and not theirs[k] for k in both)
    lost = sum(theirs[k] and not mine[k] for k in both)
    return won, lost
