"""Summaries of harvest records: the figures of the paper's Tables 2-4 for a run or a database."""

from __future__ import annotations

from collections import Counter
from typing import Any

from harvestbot.records.store import HarvestStore


def summarise(store: HarvestStore, run_id: int | None = None) -> dict[str, Any]:
    """Targets, first- and two-attempt success, seconds per berry per arm, punnets, causes.

    A *target* is one perceived berry in one image area (``area_id``, ``target_key``). Seconds per
    berry is each arm's total manipulation time (every attempt, including travel to the next
    target) divided by the berries it picked, as the paper's Table 4 reports manipulation time.
    """
    where, params = ("WHERE run_id = ?", (run_id,)) if run_id is not None else ("", ())
    attempts = store.query(
        f"SELECT area_id, target_key, arm, attempt, outcome, failure_cause, duration_s "
        f"FROM pick_attempts {where} ORDER BY attempt_id",
        params,
    )
    first: dict[tuple[int, str], str] = {}
    final: dict[tuple[int, str], str] = {}
    causes: Counter[str] = Counter()
    time_by_arm: Counter[int] = Counter()
    picked_by_arm: Counter[int] = Counter()
    for a in attempts:
        key = (int(a["area_id"]), str(a["target_key"]))
        if int(a["attempt"]) == 1:
            first.setdefault(key, str(a["outcome"]))
        if final.get(key) != "picked":
            final[key] = str(a["outcome"])
        if a["failure_cause"]:
            causes[str(a["failure_cause"])] += 1
        arm = int(a["arm"])
        time_by_arm[arm] += float(a["duration_s"])
        if a["outcome"] == "picked":
            picked_by_arm[arm] += 1
    targets = len(final)
    picked_first = sum(1 for v in first.values() if v == "picked")
    picked_total = sum(1 for v in final.values() if v == "picked")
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
        "targets": targets,
        "attempts": len(attempts),
        "picked": picked_total,
        "picked_first_attempt": picked_first,
        "first_attempt_rate": _rate(picked_first, targets),
        "two_attempt_rate": _rate(picked_total, targets),
        "unpicked": targets - picked_total,
        "seconds_per_berry": {
            f"arm{arm}": round(time_by_arm[arm] / picked_by_arm[arm], 2)
            for arm in sorted(time_by_arm)
            if picked_by_arm[arm]
        },
        "punnets_used": int(punnets["n"]),
        "berries_in_punnets": int(punnets["berries"]),
        "failure_causes": dict(causes.most_common()),
    }


def _rate(n: int, d: int) -> float | None:
    return round(100.0 * n / d, 1) if d else None


def format_summary(s: dict[str, Any]) -> str:
    """The summary as a few lines for a person."""

    def pct(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.1f} %"

    lines = [
        f"image areas {s['image_areas']}, targets {s['targets']}, attempts {s['attempts']}",
        f"picked {s['picked']} (first attempt {s['picked_first_attempt']}: "
        f"{pct(s['first_attempt_rate'])}; within two attempts {pct(s['two_attempt_rate'])}), "
        f"unpicked {s['unpicked']}",
    ]
    if s["seconds_per_berry"]:
        lines.append(
            "seconds per berry: "
            + ", ".join(f"{arm} {v:.1f} s" for arm, v in s["seconds_per_berry"].items())
        )
    lines.append(f"punnets used {s['punnets_used']} holding {s['berries_in_punnets']} berries")
    if s["failure_causes"]:
        lines.append(
            "failure causes: " + ", ".join(f"{k} {v}" for k, v in s["failure_causes"].items())
        )
    return "\n".join(lines)
