"""Progress along the tour (issue 19): row k of N, image area i of M, extrapolated totals; and the
link makes a new scene version only when the row's content changed."""

from __future__ import annotations

from types import SimpleNamespace

from harvestbot.control.events import EventLog
from harvestbot.control.tracker import Tracker
from harvestbot.core.clock import VirtualClock
from harvestbot.link import ControllerLink
from harvestbot.sim.scene_view import RowView
from harvestbot.state import BerryView, Counters, RunState
from web.fake_link import FakeRobotLink

STOPS = (("r1_a", "row1"), ("r1_b", "row1"), ("r2_a", "row2"), ("r2_b", "row2"))


def _tracker() -> tuple[Tracker, VirtualClock]:
    clock = VirtualClock(100.0)
    tracker = Tracker(clock, EventLog(clock))
    tracker.tour_stops = STOPS
    return tracker, clock


async def test_progress_counts_rows_and_areas_and_extrapolates_from_this_run():
    tracker, clock = _tracker()
    before = tracker.progress(Counters(), frozenset(), 0)
    assert (before.row, before.rows, before.area, before.areas) == (0, 2, 0, 4)
    assert before.expected is None and before.remaining_s is None
    tracker.new_run()
    tracker.set_state(RunState.STARTING)
    tracker.set_state(RunState.RUNNING)
    tracker.area_started(2)
    await clock.advance(300.0)
    p = tracker.progress(Counters(picked=9, targets=12), frozenset({0, 1}), 1)
    assert (p.row, p.row_name, p.area, p.areas_done) == (2, "row2", 3, 2)
    assert p.done_nodes == ("r1_a", "r1_b")
    assert p.elapsed_s == 300.0
    assert p.remaining_s == 600.0  # 300 s per area this run, two areas left
    assert p.expected == 12 + 12  # 12 targets per area; the one after the current is ahead


async def test_events_carry_their_wall_clock_time():
    tracker, _clock = _tracker()
    tracker.events.info("arm1", "hello")
    snap = tracker.snapshot({}, {}, {}, None, 100.0, {})
    assert len(snap.event_wall_s) == len(snap.events) == 1
    assert snap.event_wall_s[0] is not None and snap.wall_time_s is not None


def _link(rows: list[RowView]) -> ControllerLink:
    coordinator = SimpleNamespace(snapshot=FakeRobotLink(clock=lambda: 0.0).snapshot)
    tmap = SimpleNamespace(nodes=list, edges=list, rows={})
    return ControllerLink(coordinator, VirtualClock(), tmap, lambda: rows[-1])  # type: ignore[arg-type]


def test_the_scene_version_changes_only_with_its_content():
    berry = BerryView("b1", (10.0, 20.0, 30.0), 30.0, 0.9, "target")
    rows = [RowView((), (), (berry,), 0.0)]
    link = _link(rows)
    link._refresh_scene()
    first = link.scene()
    link._refresh_scene()
    assert link.scene() is first  # the same row again: no new version
    rows.append(RowView((), (), (BerryView("b1", (10.0, 20.0, 30.0), 30.0, 0.9, "picked"),), 0.0))
    link._refresh_scene()
    assert link.scene().version == first.version + 1
    rows.append(RowView((), (), rows[-1].berries, 250.0))  # the base drove on
    link._refresh_scene()
    assert link.scene().version == first.version + 2 and link.scene().base_offset_mm == 250.0
