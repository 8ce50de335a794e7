"""A sweep's result as terminal text and as CSV (one row per setting and growth type)."""

from __future__ import annotations

import csv
import io
from typing import Any

from harvestbot.eval.paired import ALL_TYPES
from harvestbot.eval.protocol import TYPES
from harvestbot.eval.tally import wilson_interval
from harvestbot.eval.text import or_dash, run_text, seeds_text

CSV_COLUMNS = (
    "setting",
    "label",
    "type",
    "targets",
    "first",
    "first_pct",
    "first_lo95",
    "first_hi95",
    "within_two",
    "two_pct",
    "two_lo95",
    "two_hi95",
    "first_wins",
    "first_losses",
    "first_p",
    "two_wins",
    "two_losses",
    "two_p",
    "t4_1arm_s_per_berry",
    "t4_2arm_s_per_berry",
    "t4_speedup",
)


def comparison(
    doc: dict[str, Any], setting: str, measure: str, growth: str
) -> dict[str, Any] | None:
    """The paired comparison of ``setting`` with the baseline, or None (the baseline itself)."""
    for c in doc["comparisons"]:
        if (c["setting"], c["measure"], c["growth"]) == (setting, measure, growth):
            return c  # type: ignore[no-any-return]
    return None


def pooled_row(t2: dict[str, Any]) -> dict[str, Any]:
    """Table 2's counts over every growth type that has targets."""
    n = sum(r["targets"] for r in t2.values())
    first = sum(r["first"] for r in t2.values())
    two = sum(r["within_two"] for r in t2.values())
    return {
        "targets": n,
        "first": first,
        "within_two": two,
        "first_rate": round(100 * first / n, 1) if n else 0.0,
        "two_rate": round(100 * two / n, 1) if n else 0.0,
        "first_ci95": list(wilson_interval(first, n)),
        "two_ci95": list(wilson_interval(two, n)),
    }


def rows_of(doc: dict[str, Any], name: str) -> list[tuple[str, dict[str, Any]]]:
    """(type, Table 2 row) of every type with targets, then ``all`` pooled (when there are
    several types)."""
    t2 = doc["results"][name]["table2"]
    rows = [(t.value, t2[t.value]) for t in TYPES if t2[t.value]["targets"]]
    return rows if len(rows) == 1 else [*rows, (ALL_TYPES, pooled_row(t2))]


def _rate(r: dict[str, Any], key: str) -> str:
    lo, hi = r[f"{key}_ci95"]
    return f"{r[f'{key}_rate']:5.1f} [{lo:4.1f}-{hi:5.1f}]"


def _vs(c: dict[str, Any] | None) -> str:
    if c is None:
        return "baseline"
    return f"+{c['wins']}/-{c['losses']} {c['diff_points']:+.1f} p={c['p_value']:.3f}"


def sweep_text(doc: dict[str, Any]) -> str:
    """Every setting's rates with their intervals, Table 4, and the paired comparisons."""
    lines = [
        f"harvestbot sweep {doc['name']!r}: {len(doc['settings'])} setting(s) on "
        f"{seeds_text(doc)}, base {doc['base']}, baseline {doc['baseline']!r}; {run_text(doc)}",
        "",
        "first attempt % and within two % [95 % Wilson interval]; against the baseline on the "
        "same targets: +picked by the setting only/-by the baseline only, the difference in "
        "points and the two-sided exact sign test (McNemar) p",
    ]
    for s in doc["settings"]:
        name = s["name"]
        lines += ["", f"{name}  ({s['label'] or 'the base configuration'})"]
        lines.append(
            f"  {'type':<5}{'targets':>8}  {'first %':<21}{'within two %':<21}"
            f"{'first vs baseline':<28}within two vs baseline"
        )
        for growth, r in rows_of(doc, name):
            lines.append(
                f"  {growth:<5}{r['targets']:>8}  {_rate(r, 'first'):<21}{_rate(r, 'two'):<21}"
                f"{_vs(comparison(doc, name, 'first', growth)):<28}"
                f"{_vs(comparison(doc, name, 'two', growth))}"
            )
        t4 = doc["results"][name]["table4"]
        if t4["1"]["tests"] or t4["2"]["tests"]:
            lines.append(
                "  Table 4 per picked berry: 1 arm "
                f"{or_dash(t4['1']['mean_per_berry_s'], '{:.2f} s')}, 2 arms "
                f"{or_dash(t4['2']['mean_per_berry_s'], '{:.2f} s')}, speedup "
                f"{or_dash(t4['speedup'], '{:.2f}x')}"
            )
        hung = doc["results"][name]["aborted"] + doc["results"][name]["faulted"]
        if hung:
            lines.append(f"  {len(hung)} trial(s) hung or faulted: " + "; ".join(hung))
    return "\n".join(lines)


def sweep_csv(doc: dict[str, Any]) -> str:
    """One row per setting and growth type (and ``all``) with the columns of CSV_COLUMNS."""
    out = io.StringIO()
    writer = csv.DictWriter(out, CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for s in doc["settings"]:
        name = s["name"]
        t4 = doc["results"][name]["table4"]
        for growth, r in rows_of(doc, name):
            row: dict[str, Any] = {
                "setting": name,
                "label": s["label"],
                "type": growth,
                "targets": r["targets"],
                "first": r["first"],
                "first_pct": r["first_rate"],
                "first_lo95": r["first_ci95"][0],
                "first_hi95": r["first_ci95"][1],
                "within_two": r["within_two"],
                "two_pct": r["two_rate"],
                "two_lo95": r["two_ci95"][0],
                "two_hi95": r["two_ci95"][1],
                "t4_1arm_s_per_berry": t4["1"]["mean_per_berry_s"],
                "t4_2arm_s_per_berry": t4["2"]["mean_per_berry_s"],
                "t4_speedup": t4["speedup"],
            }
            for measure in ("first", "two"):
                c = comparison(doc, name, measure, growth)
                if c is not None:
                    row[f"{measure}_wins"] = c["wins"]
                    row[f"{measure}_losses"] = c["losses"]
                    row[f"{measure}_p"] = c["p_value"]
            writer.writerow(row)
    return out.getvalue()
