"""The console's yield strip of the current run: for each row the robot has harvested in, the
berries picked and the ripe berries left along its metres (the strips of ``records yield --png``,
fitted to the panel), with the totals and why berries were left.

The figures are the records' (``harvestbot.records.yield_live``: the perceived targets; no world
truth, as on the real robot), read on the console's render thread from the records database on a
read-only connection, and rebuilt only when the run's attempts, areas or punnets changed, so the
controller's event loop never waits for them. The rows are drawn at their length on the map, so
the strip shows how far along each row the harvest has got.
"""

from __future__ import annotations

import dataclasses
import html
import math
import sqlite3
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
import viser

from harvestbot.records.yield_live import LiveYield
from harvestbot.records.yield_map import YieldMap
from harvestbot.records.yield_picture import RAMPS, draw_strips, fitted, peak_counts, strips_height
from harvestbot.state import MapView, SceneView, Snapshot
from web.console_panel import ConsolePanel

#: The strip is drawn this wide (px): the panel's width, so its text is read at its own size.
WIDTH_PX = 360
#: Where the folder sits in the right panel: after the farm map, before the counters.
ORDER = 1.5


def map_row_lengths(m: MapView) -> dict[str, float]:
    """Each row's length on the map (m): the distance from its start node to its end node."""
    at = {n: (x, y) for n, x, y, _kind in m.nodes}
    out = {}
    for row, start, end in m.rows:
        if start in at and end in at:
            (x0, y0), (x1, y1) = at[start], at[end]
            out[row] = math.hypot(x1 - x0, y1 - y0)
    return out


def with_map_lengths(ymap: YieldMap, lengths: dict[str, float]) -> YieldMap:
    """``ymap`` with each of its rows as long as the map says (never shorter than its records)."""
    rows = {row: max(length, lengths.get(row, 0.0)) for row, length in ymap.row_lengths_m.items()}
    return dataclasses.replace(ymap, row_lengths_m=rows)


def yield_strip_image(ymap: YieldMap, width_px: int = WIDTH_PX) -> npt.NDArray[np.uint8]:
    """The strips of every row of ``ymap`` and the metre axis, ``width_px`` wide (RGB)."""
    bins = ymap.bins()
    rows = len({b["row"] for b in bins})
    metres = max((b["metre"] for b in bins), default=0) + 1
    layout = fitted(metres, width_px)
    img = np.full((strips_height(rows, layout) + 8, width_px, 3), 255, np.uint8)
    draw_strips(img, ymap, 4, layout)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _swatch(bgr: tuple[int, int, int]) -> str:
    b, g, r = bgr
    return (
        f'<span style="display:inline-block;width:10px;height:10px;border-radius:2px;'
        f'background:rgb({r},{g},{b})"></span>'
    )


def yield_html(ymap: YieldMap) -> str:
    """The totals under the strip: picked, left and why, unripe swallowed, punnets; the colours
    and where the figures come from."""
    t = ymap.totals()
    reasons = ", ".join(f"{k} {v}" for k, v in t["left_by_reason"].items())
    peak = peak_counts(ymap)
    legend = " · ".join(
        f"{_swatch(RAMPS[k][0])}{_swatch(RAMPS[k][1])} {k} (0–{peak[k]} per metre)" for k in RAMPS
    )
    runs = ymap.runs
    which = f"run {runs[-1]}" + (
        f" (resuming {', '.join(str(r) for r in runs[:-1])})" if len(runs) > 1 else ""
    )
    return (
        f'<div id="hb-yield" data-picked="{t["picked"]}" data-left="{t["left"]}" '
        f'style="font-size:0.85em">'
        f"<b>Picked {t['picked']}</b> · <b>left {t['left']}</b>"
        f"{f' ({reasons})' if reasons else ''}<br>"
        f"unripe swallowed {t['unripe_swallowed']} · punnets filled {t['punnets_filled']}</div>"
        f'<div style="font-size:0.8em;color:#555;margin-top:3px">{legend}<br>'
        f"{which}: the targets the camera saw, from the records</div>"
    )


def waiting_html(snap: Snapshot, db_path: Path) -> str:
    """What the panel says before the run has records."""
    what = "no run yet" if snap.run_id is None else f"run {snap.run_id}: no image area yet"
    return (
        f'<div id="hb-yield" data-picked="0" data-left="0" style="font-size:0.85em">{what}; '
        f"the strip fills as the robot harvests (records: {db_path.name})</div>"
    )


def unreadable_html(db_path: Path, error: Exception) -> str:
    """What the panel says when the records cannot be read."""
    return (
        f'<div id="hb-yield" data-picked="0" data-left="0" style="font-size:0.85em;'
        f'color:#dc2626">records {html.escape(str(db_path))} unreadable: '
        f"{html.escape(str(error))}</div>"
    )


class YieldPanel(ConsolePanel):
    """The "Yield of this run" folder (server-scoped widgets); drawn from the render thread,
    looking at the records once a second."""

    hz = 1.0

    def __init__(self, server: viser.ViserServer, db_path: str | Path) -> None:
        self.live = LiveYield(db_path)
        gui = server.gui
        with gui.add_folder("Yield of this run", order=ORDER):
            self.image = gui.add_image(np.full((8, 8, 3), 255, np.uint8), format="png")
            self.text = gui.add_html("")
        self._shown: tuple[object, ...] | None = None
        self._ymap: YieldMap | None = None

    def draw(self, snap: Snapshot, view: SceneView) -> None:
        """Refresh the strip and totals when the run's records (or the map) changed."""
        view_map = view.map
        try:
            ymap = self.live.poll(snap.run_id)
        except sqlite3.Error as e:  # not a records database (or a broken one): say so, once
            text = unreadable_html(self.live.db_path, e)
            if self._shown != ("unreadable", text):
                self._shown = ("unreadable", text)
                self.text.content = text
            return
        if ymap is not None:
            self._ymap = ymap
        shown = (
            self._ymap if self._ymap is not None and self._ymap.runs[-1] == snap.run_id else None
        )
        key = (self.live.builds if shown is not None else None, view_map, snap.run_id)
        if key == self._shown:
            return
        self._shown = key
        if shown is None or not shown.row_lengths_m:
            self.text.content = waiting_html(snap, self.live.db_path)
            return
        full = with_map_lengths(shown, map_row_lengths(view_map))
        self.image.image = yield_strip_image(full)
        self.text.content = yield_html(full)

    def close(self) -> None:
        """Close the records connection."""
        self.live.close()
