"""The console's panels as text and images, computed from a Snapshot (no viser here).

Pure functions, so the content an operator reads is tested without a server or a browser.
"""

from __future__ import annotations

import re
import time

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.state import EventLevel, FrameView, RunState, Snapshot, clock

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
#: The camera image is drawn this wide (px) with labels this large (OpenCV font scale).
IMAGE_WIDTH_PX = 640
LABEL_SCALE = 0.5
#: Events shown in the log panel (newest first).
EVENT_LINES = 12


def _html(text: str) -> str:
    """Escape text for HTML (messages come from devices and files)."""
    return (
        text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")
    )


def state_html(s: Snapshot) -> str:
    """The run-state badge, its message, the arm mode and where the base is."""
    colour = STATE_COLOURS.get(s.run_state, "#6b7280")
    ahead = ", ".join(s.tour_ahead[:4]) + (" …" if len(s.tour_ahead) > 4 else "")
    return (
        f'<div id="hb-run-state" data-state="{s.run_state.value}" '
        f'style="background:{colour};color:white;padding:6px 10px;border-radius:6px;'
        f'font-weight:700;font-size:1.1em">RUN: {s.run_state.value.upper()}</div>'
        f'<div id="hb-run-message" style="margin-top:4px">{_why(s)}'
        f"{_html(_humanise(s.message))}</div>"
        + _run_line(s)
        + f'<div style="font-size:0.85em;color:#555">{s.arms_mode}-arm mode · base at '
        f"{_html(s.base_node or 'its start (no image area yet)')} · tour ahead: "
        f"{_html(ahead) or 'none'}</div>"
    )


def _why(s: Snapshot) -> str:
    """A word before the controller's message when the run has ended: why it stopped."""
    if s.run_state in (RunState.STOPPED, RunState.ESTOPPED, RunState.FAULTED):
        return "<b>Stopped because:</b> "
    return "<b>Done:</b> " if s.run_state is RunState.COMPLETED else ""


def _run_line(s: Snapshot) -> str:
    """Which records run this is, and what Start would do next."""
    parts = []
    if s.run_id is not None:
        parts.append(f"run {s.run_id}")
    if s.resumable is not None and s.resumes_on_reset:
        parts.append(f"Reset resumes {_html(s.resumable)}")
    elif s.resumable is not None:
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
        what = _html(a.activity) + (f": {_html(target_name(a.target_key))}" if a.target_key else "")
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


def cycle_series(s: Snapshot, arms: int = 2) -> tuple[npt.NDArray[np.float64], ...]:
    """Cycle-time plot data: x = run time of each pick (min since Start), one series per arm
    holding that arm's latest cycle time (s) at that moment (uPlot needs aligned series; carried
    forward)."""
    if not s.cycle_times:
        return (np.zeros(1), *(np.zeros(1) for _ in range(arms)))
    start = s.run_started_s or 0.0
    t = np.array([(c[0] - start) / 60.0 for c in s.cycle_times], dtype=np.float64)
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


def annotate(frame: FrameView, width_px: int = IMAGE_WIDTH_PX) -> npt.NDArray[np.uint8]:
    """The camera image (RGB) scaled to ``width_px`` with each detection's box and a numbered
    score label placed where it overlaps no other label (above the box, below it, or stacked)."""
    src = frame.image_bgr
    zoom = width_px / src.shape[1]
    img = cv2.resize(src, (width_px, round(src.shape[0] * zoom)), interpolation=cv2.INTER_LINEAR)
    k = frame.scale * zoom
    boxes = [
        ((round(x0 * k), round(y0 * k), round(x1 * k), round(y1 * k)), score)
        for (x0, y0, x1, y1), score in frame.detections  # core.Detection.bbox_px: corners
    ]
    for (x0, y0, x1, y1), _ in boxes:
        cv2.rectangle(img, (x0, y0), (x1, y1), (0, 255, 255), 2, lineType=cv2.LINE_AA)
    placed: list[tuple[int, int, int, int]] = []
    for i, ((x0, y0, _x1, y1), score) in enumerate(boxes):
        text = f"{i + 1}: {score:.2f}"
        (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, LABEL_SCALE, 1)
        h = th + base + 4
        spot = _free_spot(placed, x0, y0 - h - 2, y1 + 2, tw + 6, h, img.shape[1], img.shape[0])
        placed.append(spot)
        lx, ly, lw, lh = spot
        cv2.rectangle(img, (lx, ly), (lx + lw - 1, ly + lh - 1), (0, 0, 0), -1)
        cv2.putText(
            img, text, (lx + 3, ly + th + 2), cv2.FONT_HERSHEY_SIMPLEX, LABEL_SCALE,
            (0, 255, 255), 1, cv2.LINE_AA,
        )  # fmt: skip
    return np.ascontiguousarray(img[:, :, ::-1])


def _free_spot(
    placed: list[tuple[int, int, int, int]], x: int, above: int, below: int, w: int, h: int,
    img_w: int, img_h: int,
) -> tuple[int, int, int, int]:  # fmt: skip
    """A label rectangle (x, y, w, h) near a box that overlaps none already placed: above the
    box, else below it, else further down in steps of its height."""
    x = min(max(x, 0), max(img_w - w, 0))
    for y in (above, below, *(below + h * n for n in range(1, 12))):
        y = min(max(y, 0), max(img_h - h, 0))
        rect = (x, y, w, h)
        if not any(_overlap(rect, p) for p in placed):
            return rect
    return (x, min(max(above, 0), img_h - h), w, h)


def _overlap(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> bool:
    return a[0] < b[0] + b[2] and b[0] < a[0] + a[2] and a[1] < b[1] + b[3] and b[1] < a[1] + a[3]


def _bar(fraction: float, colour: str) -> str:
    pct = 100 * min(max(fraction, 0.0), 1.0)
    return (
        '<div style="background:#e5e7eb;border-radius:3px;height:7px;margin:1px 0 5px 0">'
        f'<div style="background:{colour};width:{pct:.0f}%;height:7px;border-radius:3px"></div>'
        "</div>"
    )


def progress_html(s: Snapshot) -> str:
    """Where the tour is (row k of N, image area i of M), berries picked of attempted and of the
    expected, punnets, run time and time left: the figures and bars under the run badge."""
    p = s.progress
    if p is None or p.areas == 0:
        return '<div id="hb-progress" style="font-size:0.9em">no tour planned</div>'
    row = f"row {p.row} of {p.rows}" if p.row else f"{p.rows} row(s) ahead"
    if p.row_name:
        row += f" ({_html(p.row_name)})"
    area = f"image area {p.area} of {p.areas}" if p.area else f"{p.areas} image areas"
    expected = "—" if p.expected is None else f"~{p.expected}"
    left = "—" if p.remaining_s is None else f"~{clock(p.remaining_s)}"
    berries = p.picked / p.expected if p.expected else 0.0
    return (
        '<div id="hb-progress" style="font-size:0.9em;line-height:1.35">'
        f'<div><b>Tour</b>: <span id="hb-tour">{row} · {area}</span> · {p.areas_done} done</div>'
        + _bar(p.areas_done / p.areas, "#16a34a")
        + f'<div><b>Berries</b>: <span id="hb-berries">{p.picked} picked</span> of '
        f"{p.attempted} attempted · expected {expected}</div>"
        + _bar(berries, "#dc6b1e")
        + f"<div><b>Punnets</b> filled: {p.punnets}</div>"
        f'<div><b>Run time</b> <span id="hb-elapsed">{clock(p.elapsed_s)}</span> · '
        f'<b>left</b> {left} <span style="color:#666">(robot\'s clock{_speed(s.speed)})</span>'
        "</div></div>"
    )


def _speed(speed: float | None) -> str:
    """The clock's speed reached, when it is not real time (a simulation)."""
    if speed is None or abs(speed - 1.0) < 0.05:
        return ""
    return f', running at <span id="hb-speed">{speed:.1f}x</span> real time'


_TARGET_KEY = re.compile(r"^a(\d+)(?:-(arm)(\d+))?(-again)?(?:-\d+)?-t(\d+)$")


def target_name(key: str | None) -> str:
    """A target key as words: "a1-arm1-again-t1" -> "berry 2 of area 2 (arm 1's second look)"."""
    if not key:
        return "—"
    m = _TARGET_KEY.match(key)
    if m is None:
        return key
    area, _, arm, again, index = m.groups()
    name = f"berry {int(index) + 1} of area {int(area) + 1}"
    if arm:
        return f"{name} (arm {arm}'s second look)"
    return f"{name} (second look)" if again else name


_SOURCE = re.compile(r"^([a-z]+)[_:]?(\d+)$")


def source_name(source: str) -> str:
    """An event or command source as words: "console:0" -> "console (browser 0)", "arm1" ->
    "arm 1", "gripper_2" -> "gripper 2"."""
    m = _SOURCE.match(source)
    if m is None:
        return source.replace("_", " ")
    what, n = m.groups()
    return f"console (browser {n})" if what == "console" else f"{what} {n}"


#: Severity colours of the event log (amber warnings, red errors; the legend says so).
LEVEL_COLOURS = {
    EventLevel.INFO: "#374151",
    EventLevel.WARNING: "#b45309",
    EventLevel.ERROR: "#dc2626",
}


def _humanise(text: str) -> str:
    """Target keys and console sources inside a message, as words."""
    text = re.sub(
        r"\ba\d+(?:-arm\d+)?(?:-again)?(?:-\d+)?-t\d+\b", lambda m: target_name(m[0]), text
    )
    return re.sub(r"\bconsole:\d+\b", lambda m: source_name(m[0]), text)


def events_html(s: Snapshot, lines: int = EVENT_LINES) -> str:
    """The newest events first: wall-clock time, run time, severity (colour and word), source in
    words and the message."""
    head = (
        '<div style="font-size:0.8em;color:#555">time of day · run time since Start · '
        f'<span style="color:{LEVEL_COLOURS[EventLevel.WARNING]}">warning</span> · '
        f'<span style="color:{LEVEL_COLOURS[EventLevel.ERROR]}">error</span></div>'
    )
    if not s.events:
        return head + "<i>no events yet</i>"
    walls = s.event_wall_s if len(s.event_wall_s) == len(s.events) else (None,) * len(s.events)
    rows = []
    for e, wall in list(zip(s.events, walls, strict=True))[::-1][:lines]:
        colour = LEVEL_COLOURS.get(e.level, "#374151")
        day = time.strftime("%H:%M:%S", time.localtime(wall)) if wall is not None else "—"
        start = s.run_started_s
        run = f"+{clock(e.time_s - start)}" if start is not None and e.time_s >= start else "before"
        level = "" if e.level is EventLevel.INFO else f"<b>{e.level.value}</b> "
        rows.append(
            f'<tr style="color:{colour}"><td style="white-space:nowrap">{day}</td>'
            f'<td style="white-space:nowrap;color:#666">{run}</td>'
            f"<td>{level}<b>{_html(source_name(e.source))}</b>: "
            f"{_html(_humanise(e.message))}</td></tr>"
        )
    return head + f'<table id="hb-events" style="font-size:0.82em">{"".join(rows)}</table>'


def legend_html() -> str:
    """What the colours of the 3D view mean."""
    items = [
        ("berry: ripeness", "linear-gradient(90deg,#3caa3c,#dcdcd2,#f02828)"),
        ("halo: target", "#ffc800"), ("active", "#ff7800"), ("picked", "#28c83c"),
        ("failed", "#dc1e1e"), ("skipped", "#5a5aff"),
        ("arm 1", "#2856c8"), ("arm 2", "#c8781e"), ("base", "#967d28"),
        ("blocks: free", "#50c878"), ("occupied", "#e63232"),
    ]  # fmt: skip
    cells = "".join(
        f'<span style="white-space:nowrap;margin-right:8px"><span style="display:inline-block;'
        f'width:10px;height:10px;border-radius:2px;background:{c}"></span> {t}</span> '
        for t, c in items
    )
    return f'<div id="hb-legend" style="font-size:0.8em;line-height:1.6">{cells}</div>'
