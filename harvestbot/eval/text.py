"""The evaluation's tables as plain text for the terminal."""

from __future__ import annotations

from typing import Any

from harvestbot.eval.protocol import CAUSE_LABELS, CAUSES, TYPES


def or_dash(v: Any, fmt: str = "{:.1f}") -> str:
    """``v`` formatted with ``fmt``, or ``-`` when there is no value."""
    return "-" if v is None else fmt.format(v)


def seeds_text(doc: dict[str, Any]) -> str:
    """``seed 1``, or ``seeds 1-8 pooled`` / ``seeds 1, 3 pooled`` for a pooled run."""
    seeds = doc.get("seeds") or [doc["seed"]]
    if len(seeds) == 1:
        return f"seed {seeds[0]}"
    if seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"seeds {seeds[0]}-{seeds[-1]} pooled"
    return "seeds " + ", ".join(str(s) for s in seeds) + " pooled"


def table2_text(doc: dict[str, Any]) -> str:
    """Table 2: success per growth type, every configuration beside the paper."""
    names = list(doc["results"])
    lines = ["Table 2 - success per growth type (first attempt % / within two attempts %)"]
    head = f"{'type':<6}{'paper (field)':>22}" + "".join(f"{n:>34}" for n in names)
    lines.append(head)
    for t in TYPES:
        p = doc["paper"]["table2"][t.value]
        cells = [
            f"{t.value:<6}",
            f"{p['first_rate']:>9.1f} {p['two_rate']:>6.1f} n={p['targets']:<3}",
        ]
        for n in names:
            r = doc["results"][n]["table2"][t.value]
            cells.append(
                f"{r['first']:>4}/{r['targets']:<4}{r['first_rate']:>7.1f} {r['two_rate']:>6.1f} "
                f"unpicked {r['unpicked']:<3}"
            )
        lines.append(cells[0] + f"{cells[1]:>22}" + "".join(f"{c:>34}" for c in cells[2:]))
    return "\n".join(lines)


def table3_text(doc: dict[str, Any]) -> str:
    """Table 3: failure causes per type over both attempts (paper | each configuration)."""
    names = list(doc["results"])
    lines = [
        "Table 3 - failures over both attempts by cause, per type: "
        + " | ".join(["field (paper)", *names])
    ]
    head = f"{'cause':<44}" + "".join(f"{t.value:>14}" for t in TYPES)
    lines.append(head)
    for c in CAUSES:
        row = []
        counted = False
        for t in TYPES:
            vals = [doc["paper"]["table3"][t.value].get(c, 0)]
            vals += [doc["results"][n]["table3"][t.value].get(c, 0) for n in names]
            row.append("|".join(str(v) for v in vals))
            counted = counted or any(vals)
        if counted:
            lines.append(f"{CAUSE_LABELS[c]:<44}" + "".join(f"{cell:>14}" for cell in row))
    return "\n".join(lines)


def table4_text(doc: dict[str, Any]) -> str:
    """Table 4: manipulation time per picked berry with one and two arms."""
    names = list(doc["results"])
    lines = [
        "Table 4 - manipulation time per picked berry (s), tests of one image area; "
        "mean = all manipulation time / all picked berries"
    ]
    for arms in ("1", "2"):
        p = doc["paper"]["table4"][arms]
        lines.append(
            f"{arms} arm(s): paper "
            + ", ".join(f"{t['per_berry_s']:.1f} ({t['picked']})" for t in p["tests"])
            + f" -> {p['mean_per_berry_s']:.1f}"
        )
        for n in names:
            r = doc["results"][n]["table4"].get(arms)
            if not r or not r["tests"]:
                continue
            tests = ", ".join(
                f"{or_dash(t['per_berry_s'])} ({t['picked']}/{t['ripe']})" for t in r["tests"]
            )
            lines.append(
                f"  {n:<11}{tests} -> {or_dash(r['mean_per_berry_s'], '{:.2f}')} per picked berry "
                f"({r['picked']}/{r['ripe']} picked; {or_dash(r['per_attempt_s'], '{:.2f}')} s "
                "per attempt)"
            )
    speed = [f"paper (field) {doc['paper']['table4']['speedup']:.2f}x"]
    for n in names:
        s = doc["results"][n]["table4"].get("speedup")
        speed.append(f"{n} {or_dash(s, '{:.2f}x')}")
    lines.append("two-arm speedup (per picked berry): " + ", ".join(speed))
    per_attempt = [
        f"{n} {or_dash(doc['results'][n]['table4'].get('speedup_per_attempt'), '{:.2f}x')}"
        for n in names
    ]
    lines.append("two-arm speedup (per attempt): " + ", ".join(per_attempt))
    return "\n".join(lines)


def run_text(doc: dict[str, Any]) -> str:
    """How the trials ran: ``362 trials (12 from the cache) on 2 worker(s) (local), 82 s wall,
    158 s trial CPU, load 2.9 on 2 CPUs``."""
    timing = doc["timing"]
    cached = timing.get("cached_trials", 0)
    from_cache = f" ({cached} from the cache)" if cached else ""
    overhead = timing.get("overhead_ms_per_trial")
    extra = "" if overhead is None else f", {overhead:.0f} ms overhead per trial run"
    return (
        f"{doc['trials']} trials{from_cache} on {doc['workers']} worker(s) "
        f"({timing.get('where', 'local')}), {timing['wall_s']:.0f} s wall, "
        f"{timing['trial_cpu_s']:.0f} s trial CPU{extra}, load {timing['load_avg_1min_at_end']} "
        f"on {timing['cpus']} CPUs"
    )


def summary_text(doc: dict[str, Any]) -> str:
    """All three tables, the checks and the run's conditions."""
    parts = [
        f"harvestbot eval: {seeds_text(doc)}, {run_text(doc)}",
        table2_text(doc),
        table3_text(doc),
        table4_text(doc),
        "Checks:",
    ]
    for c in doc["checks"]:
        parts.append(f"  [{'ok' if c['ok'] else 'NO'}] {c['name']}: {c['detail']}")
    return "\n\n".join(parts[:5]) + "\n" + "\n".join(parts[5:])
