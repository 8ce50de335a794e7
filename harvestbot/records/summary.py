"""Summaries of harvest records: the figures of the paper's Tables 2-4 for a run or a database."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterable, Mapping
from typing import Any

from harvestbot.records.incidents import format_incidents, incident_summary
from harvestbot.records.store import HarvestStore


def tally(attempts: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """The run's figures from its attempt rows: the one computation behind the console's
    counters, ``run``'s summary, ``records summary`` and the evaluation (docs/records.md).

    Each row has ``area`` (any key unique per image area), ``target_key``, ``arm``, ``attempt``,
    ``outcome``, ``failure_cause``, ``duration_s`` and ``cut_verified``. A *target* is one
    perceived berry in one image area. Interrupted attempts (an operator's stop or emergency stop
    cut them short) are counted apart and left out of the targets and rates, as the paper's
    Tables 2-3 count only attempts that ran to their end. Seconds per berry is each arm's total
    manipulation time (every attempt, including travel to the next target) over the berries it
    picked, as Table 4.
    """
    first: dict[tuple[Any, str], str] = {}
    final: dict[tuple[Any, str], str] = {}
    causes: Counter[str] = Counter()
    time_by_arm: Counter[int] = Counter()
    picked_by_arm: Counter[int] = Counter()
    counted = interrupted = cut_in_failures = 0
    for a in attempts:
        outcome = str(a["outcome"])
        if outcome == "interrupted":
            interrupted += 1
            continue
        counted += 1
        key = (a["area"], str(a["target_key"]))
        if int(a["attempt"]) == 1:
            first.setdefault(key, outcome)
        if final.get(key) != "picked":
            final[key] = outcome
        if a["failure_cause"]:
            causes[str(a["failure_cause"])] += 1
        if outcome != "picked" and a.get("cut_verified"):
            cut_in_failures += 1
        arm = int(a["arm"])
        time_by_arm[arm] += float(a["duration_s"])
        if outcome == "picked":
            picked_by_arm[arm] += 1
    targets = len(final)
    picked_first = sum(1 for v in first.values() if v == "picked")
    picked_total = sum(1 for v in final.values() if v == "picked")
    return {
        "targets": targets,
        "attempts": counted,
        "interrupted_attempts": interrupted,
        "picked": picked_total,
        "picked_first_attempt": picked_first,
        "first_attempt_rate": _rate(picked_first, targets),
        "two_attempt_rate": _rate(picked_total, targets),
        "unpicked": targets - picked_total,
        "cut_in_failed_attempts": cut_in_failures,
        "seconds_per_berry": {
            f"arm{arm}": round(time_by_arm[arm] / picked_by_arm[arm], 2)
            for arm in sorted(time_by_arm)
            if picked_by_arm[arm]
        },
        "failure_causes": dict(causes.most_common()),
    }


def attempt_rows(store: HarvestStore, run_id: int | None = None) -> list[dict[str, Any]]:
    """A run's (or the database's) attempts as ``tally`` reads them."""
    where, params = ("WHERE run_id = ?", (run_id,)) if run_id is not None else ("", ())
    rows = store.query(
        "SELECT area_id, target_key, arm, attempt, outcome, failure_cause, duration_s, detail "
        f"FROM pick_attempts {where} ORDER BY attempt_id",
        params,
    )
    return [
        {
            "area": int(r["area_id"]),
            "target_key": r["target_key"],
            "arm": r["arm"],
            "attempt": r["attempt"],
            "outcome": r["outcome"],
            "failure_cause": r["failure_cause"],
            "duration_s": r["duration_s"],
            "cut_verified": bool(json.loads(r["detail"] or "{}").get("cut_verified")),
        }
        for r in rows
    ]


def summarise(store: HarvestStore, run_id: int | None = None) -> dict[str, Any]:
    """Tables 2-4 figures of a run (or of every run in the database) from its records: the
    attempts' ``tally`` plus image areas, punnets and the runs' statuses."""
    where, params = ("WHERE run_id = ?", (run_id,)) if run_id is not None else ("", ())
    punnets = store.query(
        f"SELECT COUNT(*) AS n, COALESCE(SUM(berries), 0) AS berries FROM punnets {where}"
        f"{' AND' if where else ' WHERE'} berries > 0",
        params,
    )[0]
    runs = store.query(
        f"SELECT run_id, status, stop_reason, source, arms FROM runs {where}", params
    )
    areas = store.query(f"SELECT COUNT(*) AS n FROM image_areas {where}", params)[0]
    return {
        "runs": [dict(r) for r in runs],
        "image_areas": int(areas["n"]),
        **tally(attempt_rows(store, run_id)),
        "punnets_used": int(punnets["n"]),
        "berries_in_punnets": int(punnets["berries"]),
        "device_incidents": incident_summary(store, run_id),
    }


def _rate(n: int, d: int) -> float | None:
    return round(100.0 * n / d, 1) if d else None


def format_summary(s: dict[str, Any]) -> str:
    """The summary as a few lines for a person."""

    def pct(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.1f} %"

    interrupted = s.get("interrupted_attempts", 0)
    lines = [
        f"image areas {s['image_areas']}, targets {s['targets']}, attempts {s['attempts']}"
        + (f" (and {interrupted} interrupted by a stop, not counted)" if interrupted else ""),
        f"picked {s['picked']} (first attempt {s['picked_first_attempt']}: "
        f"{pct(s['first_attempt_rate'])}; within two attempts {pct(s['two_attempt_rate'])}), "
        f"unpicked {s['unpicked']}",
    ]
    if s["seconds_per_berry"]:
        lines.append(
            "seconds per berry: "
            + ", ".join(f"{arm} {v:.1f} s" for arm, v in s["seconds_per_berry"].items())
        )
    punnets = f"punnets used {s['punnets_used']} holding {s['berries_in_punnets']} cut berries"
    if s.get("cut_in_failed_attempts"):
        # A punnet holds what was cut into it, not only picked targets: a target whose attempt
        # failed after its cut (an unripe neighbour swallowed with it) is in there too.
        punnets += (
            f"; {s['cut_in_failed_attempts']} attempts that failed also cut their target into a "
            "punnet, with the unripe berries swallowed alongside"
        )
    lines.append(punnets)
    if s["failure_causes"]:
        lines.append(
            "failure causes: " + ", ".join(f"{k} {v}" for k, v in s["failure_causes"].items())
        )
    if s.get("device_incidents"):
        lines.append(format_incidents(s["device_incidents"]))
    return "\n".join(lines)
