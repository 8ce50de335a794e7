"""The console's panels as text and images, computed from a Snapshot (no viser here).

Pure functions, so the content an operator reads is tested without a server or a browser.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.state import EventLevel, FrameView, RunState, Snapshot

#: Badge colour (HTML) per run state: what an operator must notice first.
STATE_COLOURS: dict[RunState, str] = {
    RunState.IDLE: "#6b7280",
    RunState.STARTING: "#2563eb",
    RunState.RUNNING: "#16a34a",
    RunState.PAUSED: "#d97706",
    RunState.WAITING: "#d97706",
    RunState.MANUAL: "#7c3aed",
    RunState.STOPPING: "#d97706",
    RunState.STOPPED: "#6b7280",
    RunState.ESTOPPED: "#dc2626",
    RunState.FAULTED: "#dc2626",
    RunState.COMPLETED: "#0891b2",
}
#: Events shown in the log panel (newest first).
EVENT_LINES = 12
_LEVEL_MARK = {EventLevel.INFO: "·", EventLevel.WARNING: "⚠", EventLevel.ERROR: "**ERROR**"}


def _html(text: str) -> str:
    """Escape text for HTML (messages come from devices and files)."""
    return (
        text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")
    )


def _esc(text: str) -> str:
    """Escape text for markdown: HTML first, then markdown's own characters."""
    out = _html(text)
    for ch in "\\`*_[]|#":
        out = out.replace(ch, "\\" + ch)
    return out


def state_html(s: Snapshot) -> str:
    """The run-state badge, its message, the arm mode and where the base is."""
    colour = STATE_COLOURS.get(s.run_state, "#6b7280")
    ahead = ", ".join(s.tour_ahead[:4]) + (" …" if len(s.tour_ahead) > 4 else "")
    return (
        f'<div id="hb-run-state" data-state="{s.run_state.value}" '
        f'style="background:{colour};color:white;padding:6px 10px;border-radius:6px;'
        f'font-weight:700;font-size:1.1em">RUN: {s.run_state.value.upper()}</div>'
        f'<div style="margin-top:4px">{_html(s.message)}</div>'
        + _run_line(s)
        + f'<div style="font-size:0.85em;color:#555">{s.arms_mode}-arm mode · base at '
        f"{_html(s.base_node or '?')} · tour ahead: {_html(ahead) or 'none'}</div>"
    )


def _run_line(s: Snapshot) -> str:
    """Which records run this is, and what Start would do next."""
    parts = []
    if s.run_id is not None:
        parts.append(f"run {s.run_id}")
    if s.resumable is not None:
        parts.append(f"Start resumes {_html(s.resumable)}; \u201cStart a new run\u201d begins anew")
    if not parts:
        return ""
    return f'<div id="hb-run-line" style="font-size:0.85em">{" · ".join(parts)}</div>'


def _dot(colour: str) -> str:
    return f'<span style="color:{colour};font-size:1.1em">●</span>'


def devices_html(s: Snapshot) -> str:
    """One row per device (normal, paused, faulted with the reason, offline), one per arm."""
    rows = []
    for name, state in sorted(s.devices.items()):
        colour = "#dc2626" if state.startswith("faulted") else "#d97706"
        # Normal with only past incidents ("normal (2 incidents this run)") is green; one still
        # open ("...; now: firmware reset x1)") leaves it amber.
        healthy = state == "normal" or (state.startswith("normal (") and "now:" not in state)
        colour = "#16a34a" if healthy else colour
        rows.append(f"<tr><td>{_html(name)}</td><td>{_dot(colour)} {_html(state)}</td></tr>")
    arms = []
    for a in s.arms:
        x, y, z = a.position_mm
        what = _html(a.activity) + (f" {_html(a.target_key)}" if a.target_key else "")
        arms.append(
            f"<tr><td>{a.arm.label}</td><td>{what}</td><td>{x:.0f}, {y:.0f}, {z:.0f}</td>"
            f"<td>{a.speed_mm_s:.0f} mm/s</td></tr>"
        )
    gap = "—" if s.rail_gap_mm is None else f"{s.rail_gap_mm:.0f} mm"
    rail = f"{_dot('#dc2626')} <b>VIOLATION</b>" if s.rail_violation else f"{_dot('#16a34a')} ok"
    return (
        f'<table id="hb-devices" style="font-size:0.85em;width:100%">{"".join(rows)}</table>'
        '<table style="font-size:0.85em;width:100%;margin-top:6px">'
        "<tr><th>arm</th><th>doing</th><th>x, y, z mm</th><th>speed</th></tr>"
        f"{''.join(arms)}</table>"
        f'<div style="font-size:0.85em;margin-top:4px">Rail gap {gap} · {rail}</div>'
    )


def _pct(v: float | None) -> str:
    return "—" if v is None else f"{100 * v:.0f} %"


def counters_html(s: Snapshot) -> str:
    """Berries picked, success rates, seconds per berry per arm, punnets, sunlight, thresholds."""
    c = s.counters
    spb = ", ".join(f"{k}: {v:.1f} s" for k, v in sorted(c.seconds_per_berry.items())) or "—"
    fill = ", ".join(f"{a.arm.label}: {100 * a.punnet_fill:.0f} %" for a in s.arms) or "—"
    thr = ", ".join(f"{k} {v:g}" for k, v in sorted(c.thresholds.items())) or "—"
    sun = "—" if c.sunlight is None else f"{c.sunlight:.0f}"
    rows = [
        ("Berries picked", f'<b id="hb-picked">{c.picked}</b> of {c.targets} targets'),
        ("Attempts", str(c.attempts)),
        ("1st-attempt success", _pct(c.first_attempt_rate)),
        ("2-attempt success", _pct(c.two_attempt_rate)),
        ("Seconds per berry", spb),
        ("Punnet fill", fill),
        ("Punnets filled", str(c.punnets_filled)),
        ("Image areas", str(c.image_areas)),
        ("Sunlight", sun),
        ("Thresholds", thr),
    ]
    cells = "".join(
        f'<tr><td style="padding-right:8px;color:#555">{k}</td><td>{v}</td></tr>' for k, v in rows
    )
    return f'<table style="font-size:0.9em">{cells}</table>'


def events_markdown(s: Snapshot, lines: int = EVENT_LINES) -> str:
    """The newest events first, with time, severity mark, source and message."""
    if not s.events:
        return "_no events yet_"
    out = []
    for e in reversed(s.events[-lines:]):
        mark = _LEVEL_MARK.get(e.level, "·")
        text = f"`{e.time_s:7.1f}` {mark} **{_esc(e.source)}** {_esc(e.message)}"
        out.append(f"- {text}")
    return "\n".join(out)


def cycle_series(s: Snapshot, arms: int = 2) -> tuple[npt.NDArray[np.float64], ...]:
    """Cycle-time plot data: x = time of each pick (s), one series per arm holding that arm's
    latest cycle time (s) at that moment (uPlot needs aligned series; carried forward)."""
    if not s.cycle_times:
        return (np.zeros(1), *(np.zeros(1) for _ in range(arms)))
    t = np.array([c[0] for c in s.cycle_times], dtype=np.float64)
    series = []
    for arm in range(1, arms + 1):
        last = 0.0
        ys = []
        for _, who, secs in s.cycle_times:
            if who == arm:
                last = secs
            ys.append(last)
        series.append(np.array(ys, dtype=np.float64))
    return (t, *series)


def annotate(frame: FrameView) -> npt.NDArray[np.uint8]:
    """The camera image (RGB) with each detection's box and score drawn on it."""
    img = np.ascontiguousarray(frame.image_bgr.copy())
    k = frame.scale
    for (x0, y0, x1, y1), score in frame.detections:  # core.Detection.bbox_px: corners
        p0 = (round(x0 * k), round(y0 * k))
        p1 = (round(x1 * k), round(y1 * k))
        cv2.rectangle(img, p0, p1, (255, 255, 0), 1, lineType=cv2.LINE_AA)
        cv2.putText(
            img,
            f"{score:.2f}",
            (p0[0], max(p0[1] - 3, 8)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.35,
            (255, 255, 0),
            1,
            cv2.LINE_AA,
        )
    return np.ascontiguousarray(img[:, :, ::-1])
