"""A sweep's self-contained HTML page: the settings, each one's rates with 95 % Wilson
intervals, Table 4, the paired comparisons with the baseline, and inline-SVG plots."""

from __future__ import annotations

from html import escape
from typing import Any

from harvestbot.eval.paired import ALL_TYPES
from harvestbot.eval.report import STYLE
from harvestbot.eval.svg import grouped_bars
from harvestbot.eval.sweep_text import comparison, rows_of
from harvestbot.eval.text import or_dash, run_text, seeds_text

#: One colour per setting, in the order of the sweep file (then repeated).
PALETTE = ("#2b7bd9", "#d9822b", "#1a9641", "#984ea3", "#e41a1c", "#a65628", "#f781bf", "#666666")
#: Losses are drawn beside each setting's wins in its own colour at this opacity (hex alpha).
LOSS_ALPHA = "66"


def _color(doc: dict[str, Any], name: str) -> str:
    names = [s["name"] for s in doc["settings"]]
    return PALETTE[names.index(name) % len(PALETTE)]


def _settings_table(doc: dict[str, Any]) -> str:
    rows = "".join(
        f"<tr><td class=l>{escape(s['name'])}"
        f"{' (baseline)' if s['name'] == doc['baseline'] else ''}</td>"
        f"<td class=l>{escape(s['label'] or 'the base configuration')}</td>"
        f"<td class=l><code>{escape(s['config_hash'])}</code></td></tr>"
        for s in doc["settings"]
    )
    return (
        "<table><tr><th class=l>setting</th><th class=l>values</th>"
        f"<th class=l>configuration hash</th></tr>{rows}</table>"
    )


def _cell(r: dict[str, Any], key: str) -> str:
    lo, hi = r[f"{key}_ci95"]
    return f"{r[f'{key}_rate']:.1f}<br><span class=muted>{lo:.0f}-{hi:.0f}</span>"


def _vs(c: dict[str, Any] | None) -> str:
    if c is None:
        return "<td colspan=3 class=muted>baseline</td>"
    strong = " class=ok" if c["p_value"] < 0.05 and c["wins"] > c["losses"] else ""
    strong = " class=no" if c["p_value"] < 0.05 and c["wins"] < c["losses"] else strong
    return (
        f"<td>+{c['wins']} / -{c['losses']}</td><td>{c['diff_points']:+.1f}</td>"
        f"<td{strong}>{c['p_value']:.3f}</td>"
    )


def _rates_table(doc: dict[str, Any]) -> str:
    head = (
        "<tr><th class=l rowspan=2>setting</th><th class=l rowspan=2>type</th>"
        "<th rowspan=2>targets</th><th rowspan=2>first attempt %</th>"
        "<th rowspan=2>within two %</th><th colspan=3>first attempt vs baseline</th>"
        "<th colspan=3>within two vs baseline</th></tr><tr>"
        + "<th>won / lost</th><th>points</th><th>p</th>" * 2
        + "</tr>"
    )
    rows = []
    for s in doc["settings"]:
        name = s["name"]
        for growth, r in rows_of(doc, name):
            label = "all types" if growth == ALL_TYPES else growth
            rows.append(
                f"<tr><td class=l>{escape(name)}</td><td class=l>{label}</td>"
                f"<td>{r['targets']}</td><td>{_cell(r, 'first')}</td><td>{_cell(r, 'two')}</td>"
                f"{_vs(comparison(doc, name, 'first', growth))}"
                f"{_vs(comparison(doc, name, 'two', growth))}</tr>"
            )
    return f"<table>{head}{''.join(rows)}</table>"


def _table4(doc: dict[str, Any]) -> str:
    rows = []
    for s in doc["settings"]:
        t4 = doc["results"][s["name"]]["table4"]
        if not (t4["1"]["tests"] or t4["2"]["tests"]):
            continue
        cells = "".join(
            f"<td>{or_dash(t4[a]['mean_per_berry_s'], '{:.2f}')}</td>"
            f"<td>{t4[a]['picked']} / {t4[a]['ripe']}</td>"
            for a in ("1", "2")
        )
        rows.append(
            f"<tr><td class=l>{escape(s['name'])}</td>{cells}"
            f"<td>{or_dash(t4['speedup'], '{:.2f}x')}</td></tr>"
        )
    if not rows:
        return "<p class=muted>No Table 4 test areas in this sweep.</p>"
    return (
        "<table><tr><th class=l>setting</th><th>1 arm: s per picked berry</th><th>picked / ripe"
        "</th><th>2 arms: s per picked berry</th><th>picked / ripe</th><th>speedup</th></tr>"
        + "".join(rows)
        + "</table>"
    )


def _rate_plot(doc: dict[str, Any], key: str, title: str) -> str:
    first = doc["settings"][0]["name"]
    groups = [g for g, _ in rows_of(doc, first)]
    series, bands = [], []
    for s in doc["settings"]:
        rows = dict(rows_of(doc, s["name"]))
        series.append((s["name"], _color(doc, s["name"]), [rows[g][f"{key}_rate"] for g in groups]))
        bands.append([tuple(rows[g][f"{key}_ci95"]) for g in groups])
    return grouped_bars(
        groups,
        series,
        title=title,
        x_label="growth type (all: every type pooled); whiskers: 95 % Wilson interval",
        y_label="targets picked (%)",
        y_max=100.0,
        intervals=bands,  # type: ignore[arg-type]
        width=620,
        height=300,
    )


def _paired_plot(doc: dict[str, Any]) -> str | None:
    others = [s["name"] for s in doc["settings"] if s["name"] != doc["baseline"]]
    if not others:
        return None
    groups = [g for g, _ in rows_of(doc, doc["baseline"])]
    series = []
    for name in others:
        cs = [comparison(doc, name, "first", g) for g in groups]
        color = _color(doc, name)
        series.append((f"{name}: won", color, [c["wins"] if c else 0 for c in cs]))
        series.append((f"{name}: lost", color + LOSS_ALPHA, [c["losses"] if c else 0 for c in cs]))
    peak = max([v for _, _, vs in series for v in vs] + [1])
    return grouped_bars(
        groups,
        series,
        title=f"First attempt against {doc['baseline']} on the same targets",
        x_label="growth type; won: picked by the setting only, lost (pale): by the baseline only",
        y_label="targets",
        y_max=float(5 * -(-peak * 1.2 // 5)),
        width=620,
        height=300,
    )


def render_sweep_report(doc: dict[str, Any]) -> str:
    """The whole page as one HTML string (no external resources)."""
    targets = ", ".join(f"{k} {v}" for k, v in doc["targets_per_type"].items() if v)
    plots = [
        _rate_plot(doc, "first", "First-attempt success per setting"),
        _rate_plot(doc, "two", "Success within two attempts per setting"),
        _paired_plot(doc),
    ]
    return (
        "<!DOCTYPE html><html lang=en><head><meta charset=utf-8>"
        f"<title>harvestbot sweep: {escape(doc['name'])}</title><style>{STYLE}</style></head>"
        f"<body><h1>Sweep: {escape(doc['name'])}</h1>"
        f"<p>{escape(seeds_text(doc))}; base configuration <b>{escape(doc['base'])}</b>; "
        f"targets per type and seed: {escape(targets)}; {doc['areas_per_seed']} Table 4 test "
        f"areas per seed; {escape(run_text(doc))} (load at the end). "
        f"Sweep file <code>{escape(doc['source'])}</code>, code version "
        f"<code>{escape(doc['code_version'])}</code>.</p>"
        "<h2>Settings</h2>" + _settings_table(doc) + "<h2>Success per growth type</h2>"
        "<p>Rates pooled over the seeds, with their 95 % Wilson interval under each. Every "
        f"setting runs on the same targets; against the baseline <b>{escape(doc['baseline'])}"
        "</b>: won / lost = targets picked by the setting only / by the baseline only, the "
        "difference of the rates in points, and the two-sided exact sign test on won vs lost "
        "(McNemar's exact test; green: the setting is better at p &lt; 0.05, red: worse).</p>"
        + _rates_table(doc)
        + "<h2>Table 4: manipulation time per picked berry</h2>"
        + _table4(doc)
        + "<h2>Plots</h2><div class=plots>"
        + "".join(f"<div>{p}</div>" for p in plots if p)
        + "</div><p class=muted>Generated by <code>harvestbot sweep</code>; the same numbers "
        f"are in its <code>--json</code> output (format {escape(doc['format'])}).</p>"
        "</body></html>\n"
    )
