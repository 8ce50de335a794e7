"""The console's yield strip of the current run (issue 20 item 4): its content from a real
records database written while the console reads it, rebuilt only when the run's rows change."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from harvestbot.config.models import ConsoleConfig
from harvestbot.core.types import ArmId, FailureCause, PickOutcome
from harvestbot.records import AttemptRecord, HarvestStore
from harvestbot.records.yield_live import LiveYield
from harvestbot.records.yield_picture import RAMPS
from harvestbot.state import MapView
from web.console import Console
from web.fake_link import FakeRobotLink
from web.yield_panel import (
    WIDTH_PX,
    YieldPanel,
    map_row_lengths,
    with_map_lengths,
    yield_html,
    yield_strip_image,
)

#: Two rows, 6 m and 4.8 m long on the map.
MAP = MapView(
    nodes=(("a0", 0.0, 0.0, "headland"), ("a1", 6.0, 0.0, "headland"),
           ("b0", 0.0, 1.6, "headland"), ("b1", 4.8, 1.6, "headland")),
    edges=(("a0", "a1", "row_move"), ("b0", "b1", "row_move")),
    rows=(("row1", "a0", "a1"), ("row2", "b0", "b1")),
)  # fmt: skip


def _attempt(run, area, key, n, outcome, x_mm, **kw):
    return AttemptRecord(
        run_id=run, area_id=area, arm=ArmId.ARM1, target_key=key, attempt=n, outcome=outcome,
        started_s=float(n), ended_s=float(n) + 1, position_mm=(x_mm, 0.0, 0.0), **kw,
    )  # fmt: skip


@pytest.fixture
def store(tmp_path):
    s = HarvestStore(tmp_path / "live.sqlite")
    yield s
    s.close()


def _run_with_two_areas(store):
    """An earlier run, then the current one: area 0 of row1 (a pick, a berry failed twice),
    area 1 at 1.2 m (one unreachable)."""
    old = store.start_run(robot="r", source="field", arms=1, seed=None)
    a_old = store.start_area(old, 0, "n0", row="row1", offset_mm=0.0, time_s=0.0)
    store.record_attempt(_attempt(old, a_old, "t9", 1, PickOutcome.PICKED, 100.0))
    store.end_run(old, "completed")
    run = store.start_run(robot="r", source="field", arms=1, seed=None)
    a0 = store.start_area(run, 0, "n0", row="row1", offset_mm=0.0, time_s=0.0)
    a1 = store.start_area(run, 1, "n1", row="row1", offset_mm=1200.0, time_s=10.0)
    failed = PickOutcome.FAILED
    store.record_attempt(_attempt(run, a0, "t0", 1, PickOutcome.PICKED, 300.0))
    store.record_attempt(_attempt(run, a0, "t1", 1, failed, 900.0))
    store.record_attempt(_attempt(run, a0, "t1", 2, failed, 900.0))
    store.end_area(a0, time_s=9.0, detections=2)
    store.record_attempt(
        _attempt(run, a1, "t0", 1, PickOutcome.SKIPPED, 500.0,
                 failure_cause=FailureCause.UNREACHABLE)
    )  # fmt: skip
    return run, a1


def test_the_live_yield_is_the_current_runs_and_is_rebuilt_only_when_its_rows_change(store):
    run, a1 = _run_with_two_areas(store)
    live = LiveYield(store.path)
    try:
        assert live.poll(None) is None
        ymap = live.poll(run)
        assert ymap is not None and ymap.runs == [run]  # not the earlier run's pick
        t = ymap.totals()
        assert (t["picked"], t["left"]) == (1, 2)
        assert t["left_by_reason"] == {"unreachable": 1, "failed twice": 1}
        assert live.poll(run) is None and live.builds == 1
        # The event log commits often: that alone rebuilds nothing.
        store.log_event(run, 11.0, "info", "arm1", "moving")
        assert live.poll(run) is None and live.builds == 1
        # A new attempt does.
        store.record_attempt(_attempt(run, a1, "t1", 1, PickOutcome.PICKED, 700.0))
        again = live.poll(run)
        assert again is not None and again.totals()["picked"] == 2 and live.builds == 2
    finally:
        live.close()


def test_a_resumed_run_shows_the_runs_it_resumes(store):
    first = store.start_run(robot="r", source="field", arms=1, seed=None)
    a0 = store.start_area(first, 0, "n0", row="row1", offset_mm=0.0, time_s=0.0)
    store.record_attempt(_attempt(first, a0, "t0", 1, PickOutcome.PICKED, 300.0))
    store.end_run(first, "stopped")
    second = store.start_run(robot="r", source="field", arms=1, seed=None, resumed_from=first)
    a1 = store.start_area(second, 1, "n1", row="row1", offset_mm=1200.0, time_s=5.0)
    store.record_attempt(_attempt(second, a1, "t0", 1, PickOutcome.PICKED, 300.0))
    live = LiveYield(store.path)
    try:
        ymap = live.poll(second)
        assert ymap is not None and ymap.runs == [first, second]
        assert ymap.totals()["picked"] == 2
        assert f"run {second} (resuming {first})" in yield_html(ymap)
    finally:
        live.close()


def test_no_database_yet_is_no_yield_until_the_controller_creates_it(tmp_path):
    live = LiveYield(tmp_path / "later.sqlite")
    assert live.poll(1) is None
    store = HarvestStore(tmp_path / "later.sqlite")
    try:
        run, _ = _run_with_two_areas(store)
        assert live.poll(run) is not None
    finally:
        live.close()
        store.close()


def test_the_strip_spans_each_row_on_the_map_with_picked_and_left_cells(store):
    run, _ = _run_with_two_areas(store)
    live = LiveYield(store.path)
    try:
        ymap = live.poll(run)
    finally:
        live.close()
    assert ymap is not None
    assert map_row_lengths(MAP) == {"row1": 6.0, "row2": 4.8}
    full = with_map_lengths(ymap, map_row_lengths(MAP))
    # Only the rows harvested in are drawn, each as long as on the map (6 metres, not 2.4).
    assert full.row_lengths_m == {"row1": 6.0}
    assert max(b["metre"] for b in full.bins()) == 5
    img = yield_strip_image(full)
    assert img.shape[1] == WIDTH_PX and img.dtype == np.uint8
    # The metre-0 cells: picked (one berry, the darkest green) and left (failed twice, red).
    left, cell_w, lane_h = 50, (WIDTH_PX - 60) // 6, 18
    x = left + cell_w // 2 + 8  # beside the count written in the cell
    picked_rgb = img[4 + 3, x]
    left_rgb = img[4 + lane_h + 3, x]
    b, g, r = RAMPS["picked"][1]
    assert tuple(picked_rgb) == (r, g, b)
    b, g, r = RAMPS["left"][1]
    assert tuple(left_rgb) == (r, g, b)
    # Metre 5 of row1 has nothing yet: the palest colours.
    x5 = left + 5 * cell_w + cell_w // 2
    assert tuple(img[4 + 3, x5]) == tuple(reversed(RAMPS["picked"][0]))
    html = yield_html(full)
    assert "<b>Picked 1</b> · <b>left 2</b> (unreachable 1, failed twice 1)" in html
    assert "punnets filled 0" in html and "the targets the camera saw" in html


def test_the_console_shows_the_yield_of_its_run(store, monkeypatch):
    run, a1 = _run_with_two_areas(store)
    link = FakeRobotLink(clock=lambda: 0.0)
    snap = dataclasses.replace(link.snapshot(), run_id=run)
    monkeypatch.setattr(link, "snapshot", lambda: snap)
    made: list[YieldPanel] = []

    def yield_panel(server):
        made.append(YieldPanel(server, store.path))
        made[-1].hz = 1000.0  # due at every render (the console looks once a second)
        return made[-1]

    console = Console(link, ConsoleConfig(port=0), token=None, panels=[yield_panel])
    console.start(render_thread=False)
    try:
        (panel,) = made
        assert 'data-picked="1" data-left="2"' in panel.text.content
        first = panel.image.image
        store.record_attempt(_attempt(run, a1, "t1", 1, PickOutcome.PICKED, 700.0))
        time.sleep(0.002)
        console.render_once()
        assert 'data-picked="2" data-left="2"' in panel.text.content
        assert not np.array_equal(first, panel.image.image)
        assert panel.live.builds == 2
    finally:
        console.stop()


def test_a_file_that_is_no_records_database_is_said_unreadable(tmp_path):
    bad = tmp_path / "notes.sqlite"
    bad.write_text("these are not records\n" * 200)
    link = FakeRobotLink(clock=lambda: 0.0)
    made: list[YieldPanel] = []

    def yield_panel(server):
        made.append(YieldPanel(server, bad))
        return made[-1]

    console = Console(link, ConsoleConfig(port=0), token=None, panels=[yield_panel])
    console.start(render_thread=False)
    try:
        (panel,) = made
        panel.draw(dataclasses.replace(link.snapshot(), run_id=1), link.scene())
        assert "notes.sqlite unreadable: file is not a database" in panel.text.content
    finally:
        console.stop()
