"""Progress, place and readable text: the panels' content from a snapshot (issue 19)."""

from __future__ import annotations

import dataclasses

import numpy as np

from harvestbot.state import Event, EventLevel, Progress, RunState
from web import farm_map, panels
from web.fake_link import FakeRobotLink
from web.fake_world import default_map


def _snapshot(**changes):
    return dataclasses.replace(FakeRobotLink(clock=lambda: 0.0).snapshot(), **changes)


PROGRESS = Progress(
    row=2, rows=4, row_name="row2", area=7, areas=40, areas_done=6, done_nodes=("r1_1", "r1_2"),
    picked=19, attempted=22, expected=180, punnets=1, elapsed_s=400.0, remaining_s=2280.0,
)  # fmt: skip


def test_progress_says_row_area_berries_punnets_and_time_left():
    html = panels.progress_html(_snapshot(progress=PROGRESS))
    assert "row 2 of 4 (row2) · image area 7 of 40" in html and "6 done" in html
    assert "19 picked</span> of 22 attempted · expected ~180" in html
    assert "Punnets</b> filled: 1" in html
    assert ">6:40<" in html and "~38:00" in html
    line = PROGRESS.line()
    assert line.startswith("row 2 of 4 (row2) · image area 7 of 40 (6 done) · 19 picked of 22")
    assert "~180 expected" in line and "run time 6:40, ~38:00 left" in line


def test_names_are_words_not_ids():
    assert panels.target_name("a1-arm1-again-t1") == "berry 2 of area 2 (arm 1's second look)"
    assert panels.target_name("a0-t3") == "berry 4 of area 1"
    assert panels.target_name("a4-again-t0") == "berry 1 of area 5 (second look)"
    assert panels.source_name("console:0") == "console (browser 0)"
    assert panels.source_name("gripper_2") == "gripper 2" and panels.source_name("arm1") == "arm 1"


def test_event_log_has_wall_clock_and_run_time_and_coloured_severity():
    events = (
        Event(399.5, EventLevel.INFO, "console:0", "start by console:0"),
        Event(459.5, EventLevel.WARNING, "arm1", "a1-arm1-again-t1 failed"),
    )
    snap = _snapshot(
        events=events, event_wall_s=(1_700_000_000.0, 1_700_000_006.0), run_started_s=399.5
    )
    html = panels.events_html(snap)
    assert "time of day · run time since Start" in html
    assert "+1:00" in html and "+0:00" in html and "399.5" not in html
    assert "console (browser 0)" in html and "console:0" not in html
    assert "berry 2 of area 2 (arm 1&#x27;s second look)" in html or "arm 1's second" in html
    assert html.index("failed") < html.index("start by")  # newest first
    assert panels.LEVEL_COLOURS[EventLevel.WARNING] in html


def test_the_run_says_why_it_stopped():
    html = panels.state_html(
        _snapshot(run_state=RunState.FAULTED, message="arm2 faulted: x", base_node=None)
    )
    assert "Stopped because:</b> arm2 faulted: x" in html
    assert "its start (no image area yet)" in html  # not "?"


def test_farm_map_fits_the_panel_and_draws_base_ahead_and_done():
    m = default_map()
    m = dataclasses.replace(m, rows=(("r1", "r1_0", "r1_5"), ("r2", "r2_0", "r2_5")))
    snap = _snapshot(
        base_pose=(4.4, 0.0, 0.0), base_node="r1_2", tour_ahead=("r1_3", "r1_4"),
        progress=PROGRESS,
    )  # fmt: skip
    img = farm_map.farm_map_image(m, snap)
    assert img.shape == (farm_map.HEIGHT_PX, farm_map.WIDTH_PX, 3)

    def has(rgb) -> bool:
        return bool(np.all(img == np.array(rgb, np.uint8), axis=2).any())

    assert has(farm_map.BASE_RGB) and has(farm_map.AHEAD_RGB) and has(farm_map.DONE_RGB)
    # Every node inside the image, clear of the legend strip.
    fit = farm_map._Fit(
        [n[1] for n in m.nodes], [n[2] for n in m.nodes], img.shape[1], img.shape[0]
    )
    for _, x, y, _ in m.nodes:
        px, py = fit(x, y)
        assert 0 <= px < img.shape[1] and 0 <= py < img.shape[0] - farm_map.LEGEND_PX


def test_progress_shows_the_speed_a_simulation_reaches_and_not_real_time():
    fast = panels.progress_html(_snapshot(progress=PROGRESS, speed=9.84))
    assert '<span id="hb-speed">9.8x</span> real time' in fast
    assert "hb-speed" not in panels.progress_html(_snapshot(progress=PROGRESS, speed=1.0))
    assert "hb-speed" not in panels.progress_html(_snapshot(progress=PROGRESS, speed=None))


def test_the_run_line_says_whether_start_or_reset_resumes_the_run():
    faulted = _snapshot(run_state=RunState.FAULTED, run_id=4, resumable="run 4: 3 of 40 done")
    assert "Start resumes run 4: 3 of 40 done" in panels.state_html(faulted)
    waiting = dataclasses.replace(faulted, resumes_on_reset=True)
    html = panels.state_html(waiting)
    assert "Reset resumes run 4: 3 of 40 done" in html and "Start resumes" not in html


def test_row_names_on_the_farm_map_do_not_overlap():
    img = np.zeros((240, 360, 3), np.uint8)
    placed: list[tuple[int, int, int, int]] = []
    for k in range(4):  # four rows 12 px apart: closer than their names are wide
        x = 170 + 12 * k
        farm_map._row_label(img, f"row{k + 1}", (x, 160), (x, 40), placed)
    assert len(placed) == 4
    for i, (ax0, ay0, ax1, ay1) in enumerate(placed):
        for bx0, by0, bx1, by1 in placed[i + 1 :]:
            assert not (ax0 < bx1 and bx0 < ax1 and ay0 < by1 and by0 < ay1)
