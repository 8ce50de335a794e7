"""The evaluation's self-contained HTML page: the three tables beside the paper's figures, the
checks, and inline-SVG plots (success per type, cycle-time distributions, where failures happen
on the plant), with the seed and the configurations used."""

from __future__ import annotations

from html import escape
from typing import Any

from harvestbot.eval.protocol import CAUSE_LABELS, CAUSES, TYPES
from harvestbot.eval.svg import grouped_bars, histograms, scatter
from harvestbot.eval.text import or_dash, run_text, seeds_text

#: Series colours: the paper's field figures, then one per configuration.
PAPER_COLOR = "#555555"
CONFIG_COLORS = {"paper": "#d9822b", "harvestbot": "#2b7bd9"}
CAUSE_COLORS = {
    "localisation_error": "#e41a1c",
    "not_detected": "#999999",
    "too_big_for_gripper": "#984ea3",
    "peduncle_not_cut": "#a65628",
    "unreachable": "#000000",
    "touching_pair_not_segmented": "#f781bf",
    "swinging_after_neighbour_pick": "#ff7f00",
    "unripe_swallowed_with_target": "#b8b800",
    "peduncle_tangled_with_obstacle": "#377eb8",
    "device_fault": "#333333",
}
OK_COLOR = "#1a9641"

STYLE = """
body { font-family: sans-serif; margin: 24px; color: #222; max-width: 1300px; }
table { border-collapse: collapse; margin: 8px 0 18px 0; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: right; }
th { background: #f3f3f3; } td.l, th.l { text-align: left; }
.ok { color: #1a7f1a; font-weight: bold; } .no { color: #b00; font-weight: bold; }
.plots { display: flex; flex-wrap: wrap; gap: 18px; } .muted { color: #777; }
"""


def _c(name: str) -> str:
    return CONFIG_COLORS.get(name, "#2b7bd9")


def _table2(doc: dict[str, Any]) -> str:
    names = list(doc["results"])
    head = "<tr><th class=l rowspan=2>type</th><th colspan=5>paper (field, Table 2)</th>"
    head += "".join(f"<th colspan=5>{escape(n)} (simulated)</th>" for n in names) + "</tr><tr>"
    cols = "<th>targets</th><th>1st</th><th>within 2</th><th>1st %</th><th>2 att. %</th>"
    head += cols * (1 + len(names)) + "</tr>"
    rows = []
    for t in TYPES:
        cells = [f"<td class=l>{t.value}</td>"]
        for src in [doc["paper"]["table2"]] + [doc["results"][n]["table2"] for n in names]:
            r = src[t.value]
            ci = r.get("first_ci95")
            band = f"<br><span class=muted>{ci[0]:.0f}-{ci[1]:.0f}</span>" if ci else ""
            cells.append(
                f"<td>{r['targets']}</td><td>{r['first']}</td><td>{r['within_two']}</td>"
                f"<td>{r['first_rate']:.1f}{band}</td><td>{r['two_rate']:.1f}</td>"
            )
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table>{head}{''.join(rows)}</table>"


def _table3(doc: dict[str, Any]) -> str:
    names = list(doc["results"])
    sources = ["paper (field)", *names]
    head = "<tr><th class=l rowspan=2>cause (Table 3 category)</th>"
    head += "".join(f"<th colspan={len(sources)}>type {t.value}</th>" for t in TYPES) + "</tr><tr>"
    head += "".join(f"<th>{escape(s)}</th>" for _ in TYPES for s in sources) + "</tr>"
    rows = []
    tables = [doc["paper"]["table3"]] + [doc["results"][n]["table3"] for n in names]
    for cause in CAUSES:
        cells = [tb[t.value].get(cause, 0) for t in TYPES for tb in tables]
        if not any(cells):
            continue
        rows.append(
            f"<tr><td class=l>{escape(CAUSE_LABELS[cause])}</td>"
            + "".join(f"<td>{v or ''}</td>" for v in cells)
            + "</tr>"
        )
    totals = [sum(tb[t.value].values()) for t in TYPES for tb in tables]
    rows.append(
        "<tr><th class=l>all failures</th>" + "".join(f"<th>{v}</th>" for v in totals) + "</tr>"
    )
    return f"<table>{head}{''.join(rows)}</table>"


def _table4(doc: dict[str, Any]) -> str:
    names = list(doc["results"])
    rows = []
    for arms in ("1", "2"):
        p = doc["paper"]["table4"][arms]
        tests = ", ".join(f"{t['per_berry_s']:.1f} s ({t['picked']})" for t in p["tests"])
        rows.append(
            f"<tr><td class=l>{arms}</td><td class=l>paper (field)</td><td class=l>{tests}</td>"
            f"<td>{p['mean_per_berry_s']:.2f}</td><td></td></tr>"
        )
        for n in names:
            r = doc["results"][n]["table4"].get(arms) or {"tests": [], "mean_per_berry_s": None}
            tests = ", ".join(
                f"{or_dash(t['per_berry_s'])} s ({t['picked']}/{t['ripe']})" for t in r["tests"]
            )
            mean = r["mean_per_berry_s"]
            per_attempt = r.get("per_attempt_s")
            rows.append(
                f"<tr><td class=l>{arms}</td><td class=l>{escape(n)}</td><td class=l>{tests}</td>"
                f"<td>{or_dash(mean, '{:.2f}')}</td>"
                f"<td>{or_dash(per_attempt, '{:.2f}')}</td></tr>"
            )
    speed = [f"paper (field) {doc['paper']['table4']['speedup']:.2f}x"]
    per_attempt = []
    for n in names:
        s = doc["results"][n]["table4"].get("speedup")
        speed.append(f"{escape(n)} {or_dash(s, '{:.2f}x')}")
        a = doc["results"][n]["table4"].get("speedup_per_attempt")
        per_attempt.append(f"{escape(n)} {or_dash(a, '{:.2f}x')}")
    return (
        "<table><tr><th class=l>arms</th><th class=l>source</th>"
        "<th class=l>tests: time per picked berry (picked / ripe in the area)</th>"
        "<th>per picked berry (s)</th><th>per attempt (s)</th></tr>"
        f"{''.join(rows)}</table>"
        "<p>Per picked berry: all manipulation time of the tests (first attempt's start to the "
        "last attempt's end in each area) over all berries picked; the paper's column is the "
        "mean of its four tests. Per attempt: the same time over every attempt made (failed "
        "picks included), which does not depend on the success rate.</p>"
        f"<p>Two-arm speedup (one-arm / two-arm time per picked berry): {', '.join(speed)}; "
        f"per attempt: {', '.join(per_attempt)}.</p>"
    )


def _checks(doc: dict[str, Any]) -> str:
    items = []
    for c in doc["checks"]:
        mark = '<span class="ok">met</span>' if c["ok"] else '<span class="no">NOT met</span>'
        items.append(f"<li>{mark} {escape(c['name'])}: {escape(c['detail'])}</li>")
    return "<ul>" + "".join(items) + "</ul>"


def _success_plot(doc: dict[str, Any], key: str, title: str) -> str:
    groups = [t.value for t in TYPES]
    series = [("paper (field)", PAPER_COLOR, [doc["paper"]["table2"][g][key] for g in groups])]
    for n, r in doc["results"].items():
        series.append((f"{n} (sim)", _c(n), [r["table2"][g][key] for g in groups]))
    return grouped_bars(
        groups,
        series,
        title=title,
        x_label="growth type",
        y_label="targets picked (%)",
        y_max=100.0,
    )


def _cycle_plot(doc: dict[str, Any]) -> str:
    series = [
        (f"{n}: successful attempts", _c(n), r["pick_times_s"]) for n, r in doc["results"].items()
    ]
    return histograms(
        series,
        title="Duration of successful attempts (growth-type trials, travel included)",
        x_label="attempt duration (s)",
        y_label="share of the attempts (%)",
        bin_s=0.5,
    )


def _location_plot(name: str, locations: list[dict[str, Any]]) -> str:
    points = []
    for loc in locations:
        if loc["first_ok"]:
            points.append((loc["dx_mm"], loc["dz_mm"], OK_COLOR, "o"))
        else:
            points.append((loc["dx_mm"], loc["dz_mm"], CAUSE_COLORS.get(loc["cause"], "#000"), "x"))
    causes = sorted({loc["cause"] for loc in locations if not loc["first_ok"] and loc["cause"]})
    legend = [("picked on the first attempt", OK_COLOR, "o")] + [
        (CAUSE_LABELS.get(c, c).split(" ", 1)[1], CAUSE_COLORS.get(c, "#000"), "x") for c in causes
    ]
    xs = [p[0] for p in points] or [0.0]
    zs = [p[1] for p in points] or [0.0]
    half = max(60.0, max(abs(x) for x in xs) + 10)
    return scatter(
        points,
        title=f"{name}: where first attempts fail on the plant (crosses: failures, by cause)",
        x_label="along the row from the plant's crown (mm)",
        y_label="height from the gutter top (mm)",
        x_range=(-half, half),
        y_range=(min(zs) - 20, max(zs) + 20),
        legend=legend,
        width=600,
        height=380,
    )


def _configs(doc: dict[str, Any]) -> str:
    rows = []
    for c in doc["configs"]:
        rows.append(
            f"<tr><td class=l>{escape(c['name'])}</td><td class=l>{escape(c['order'])}</td>"
            f"<td class=l>{escape(c['separation_rule'])}</td>"
            f"<td class=l>{'yes' if c['reperceive_each_pick'] else 'no'}</td>"
            f"<td class=l>{escape(c['segmentation'])}</td>"
            f"<td class=l>{escape(c['threshold_mode'])}</td>"
            f"<td class=l>{escape(c['description'])}</td></tr>"
        )
    return (
        "<table><tr><th class=l>configuration</th><th class=l>order</th>"
        "<th class=l>separation</th><th class=l>new frame before each pick</th>"
        "<th class=l>segmentation</th><th class=l>thresholds</th><th class=l>what it is</th></tr>"
        + "".join(rows)
        + "</table>"
    )


def first_failures(doc: dict[str, Any], name: str, growth: str) -> str:
    """The causes of the failed first attempts of one type, most frequent first."""
    counts: dict[str, int] = {}
    for loc in doc["results"][name]["locations"]:
        if loc["type"] == growth and not loc["first_ok"]:
            cause = str(loc["cause"])
            counts[cause] = counts.get(cause, 0) + 1
    ranked = sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))
    return ", ".join(f"{CAUSE_LABELS.get(c, c)} {n}" for c, n in ranked) or "none"


def _not_better(doc: dict[str, Any]) -> str:
    misses = [c for c in doc["checks"] if not c["ok"]]
    if not misses:
        return "<p>Every target of the evaluation is met.</p>"
    items = []
    for c in misses:
        why = ""
        growth = c.get("growth")
        if growth is not None:
            parts = [
                f"{escape(n)}: {escape(first_failures(doc, n, growth))}" for n in doc["results"]
            ]
            why = f"<br><span class=muted>failed first attempts: {'; '.join(parts)}</span>"
        items.append(f"<li>{escape(c['name'])}: {escape(c['detail'])}{why}</li>")
    return (
        "<p>Where this run does <b>not</b> meet a target (docs/evaluation.md explains the "
        f"mechanisms behind each):</p><ul>{''.join(items)}</ul>"
    )


def render_report(doc: dict[str, Any]) -> str:
    """The whole page as one HTML string (no external resources)."""
    targets = ", ".join(f"{k} {v}" for k, v in doc["targets_per_type"].items())
    plots = [
        _success_plot(doc, "first_rate", "First-attempt success per growth type"),
        _success_plot(doc, "two_rate", "Success within two attempts per growth type"),
        _cycle_plot(doc),
    ] + [_location_plot(n, r["locations"]) for n, r in doc["results"].items()]
    return (
        "<!DOCTYPE html><html lang=en><head><meta charset=utf-8>"
        "<title>harvestbot eval: the paper's field trial in simulation</title>"
        f"<style>{STYLE}</style></head><body>"
        "<h1>The paper's field evaluation, in simulation</h1>"
        f"<p>Protocol of <b>{escape(seeds_text(doc))}</b>; targets per type: {escape(targets)}; "
        "Table 4 test list "
        f"run {doc['cycle_repeats']} time(s); {escape(run_text(doc))} (load at the end).</p>"
        "<h2>Configurations</h2>"
        + _configs(doc)
        + "<h2>Checks</h2>"
        + _checks(doc)
        + _not_better(doc)
        + "<h2>Table 2: success per growth type</h2>"
        + _table2(doc)
        + "<p class=muted>Under each simulated first-attempt rate: its 95 % Wilson interval. With "
        "20-44 targets per type a rate is known to about +-15 points; the paper's own figures "
        "carry the same sampling error.</p>"
        + "<h2>Table 3: failures over both attempts, by cause</h2>"
        + _table3(doc)
        + "<h2>Table 4: manipulation time per picked berry</h2>"
        + _table4(doc)
        + "<h2>Plots</h2><div class=plots>"
        + "".join(f"<div>{p}</div>" for p in plots)
        + "</div><p class=muted>Generated by <code>harvestbot eval</code>; the same numbers "
        "are in its <code>--json</code> output (format "
        f"{escape(str(doc['format']))}).</p></body></html>\n"
    )
