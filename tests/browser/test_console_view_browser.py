"""The 3D view and the panels through a two-arm run of the real simulated robot, in headless
Chromium: at every sample the plants' and berries' nodes are in the viser scene (the server's
side: what every browser gets) and were sent once, not re-created; the row moves under the robot
(the view follows the base); the progress and the map are shown. Screenshots go to
out/browser-artifacts/; with HARVESTBOT_DOC_SCREENSHOTS=1 the ones docs/console.md and README.md
show are written to docs/screenshots/ too (commit them):

    HARVESTBOT_DOC_SCREENSHOTS=1 .venv/bin/pytest tests/browser/test_console_view_browser.py \
        -p no:randomly -o timeout=180
"""

from __future__ import annotations

import os
import re
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from browser_helpers import ARTIFACTS, LOAD_TIMEOUT_MS
from playwright.sync_api import expect
from viser import _messages as vm

from harvestbot.cli.bench_view import SimConsole
from harvestbot.state import Command, CommandKind, RunState

pytestmark = pytest.mark.browser

DOCS = Path(__file__).resolve().parents[2] / "docs" / "screenshots"
#: The nodes that must never go missing: the plants and the berries of the row.
STATIC_NODES = ("/row/crowns", "/row/leaves", "/row/berries/body", "/row/berries/state")
SAMPLES = 16
SAMPLE_PERIOD_S = 0.75
#: Samples with a screenshot (software WebGL takes seconds per picture on a busy machine; the
#: docs' run takes one at every fourth sample).
SHOT_AT = (0, SAMPLES - 1)
DOC_SHOT_AT = (0, SAMPLES - 1)
VIEWPORT = {"width": 1400, "height": 880}


@pytest.fixture
def sim(tmp_path) -> Iterator[SimConsole]:
    with SimConsole(tmp_path / "view.sqlite", speed=20.0, render_hz=8.0) as s:
        yield s


def _count_creations(sim: SimConsole) -> Counter[str]:
    """Count every scene node the console creates from now on, by name."""
    created: Counter[str] = Counter()
    ws = sim.console.server.scene._websock_interface
    queue = ws.queue_message

    def counting(message: Any) -> None:
        if isinstance(message, vm._CreateSceneNodeMessage):
            created[message.name] += 1
        queue(message)

    ws.queue_message = counting
    return created


def _picking(sim: SimConsole) -> bool:
    """A run in progress with berries picked and an arm at a target (a picture worth showing)."""
    snap = sim.rig.coordinator.snapshot()
    return (
        snap.run_state is RunState.RUNNING
        and snap.counters.picked >= 3
        and any(a.target_key for a in snap.arms)
    )


def _docs() -> bool:
    return os.environ.get("HARVESTBOT_DOC_SCREENSHOTS") == "1"


#: The docs' name of a picture when it differs from the artifact's (README links this one).
DOC_NAMES = {"mid-run": "sim-two-arm-run", f"run-{SAMPLES - 1:02d}": "console-run-end"}


def _save(page, name: str, docs: bool = False) -> None:
    """A screenshot in out/browser-artifacts/ (and, for the docs' pictures, docs/screenshots/)."""
    # Dismiss notifications (the page warns that WebGL runs in software).
    page.evaluate(
        """() => document.querySelectorAll('[class*="Notification-root"] button')
               .forEach((b) => b.click())"""
    )
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / f"view-{name}.png"
    page.screenshot(path=str(path))
    if docs and _docs():
        DOCS.mkdir(parents=True, exist_ok=True)
        doc_name = DOC_NAMES.get(name, f"console-{name}")
        (DOCS / f"{doc_name}.png").write_bytes(path.read_bytes())


def test_plants_and_berries_stay_on_screen_through_a_two_arm_run(sim, browser):
    context = browser.new_context(viewport=VIEWPORT)
    page = context.new_page()
    try:
        page.goto(sim.url, timeout=LOAD_TIMEOUT_MS)
        page.locator("#hb-run-state").wait_for(timeout=LOAD_TIMEOUT_MS)
        page.get_by_role("button", name="Follow the robot").wait_for(timeout=LOAD_TIMEOUT_MS)
        scene = sim.console.server.scene
        handles = {n: scene._handle_from_node_name.get(n) for n in STATIC_NODES}
        assert all(handles.values()), f"missing before the run: {handles}"
        if _docs():
            _save(page, "idle", docs=True)
        created = _count_creations(sim)
        sim.send(Command(CommandKind.START, source="test"))
        offsets = set()
        missing = []
        mid_run = False
        for i in range(SAMPLES):
            time.sleep(SAMPLE_PERIOD_S)
            present = {n: scene._handle_from_node_name.get(n) for n in STATIC_NODES}
            missing += [(i, n) for n, h in present.items() if h is None]
            offsets.add(round(float(scene._handle_from_node_name["/row"].position[0]), 3))
            if i in (DOC_SHOT_AT if _docs() else SHOT_AT):
                _save(page, f"run-{i:02d}", docs=i == SAMPLES - 1)
            if _docs() and not mid_run and _picking(sim):
                _save(page, "mid-run", docs=True)  # the docs' picture of a run in progress
                mid_run = True
        assert not missing, f"nodes absent at samples: {missing}"
        # Sent once: neither re-created nor replaced while the robot harvested and drove.
        assert not {n: created[n] for n in STATIC_NODES if created[n]}, created
        assert len(offsets) >= 2, "the row did not move under the robot (the base stood still)"
        # Progress and place, read from the page.
        expect(page.locator("#hb-tour")).to_contain_text(re.compile(r"image area \d of \d"))
        expect(page.locator("#hb-berries")).to_contain_text("picked")
        page.get_by_role("button", name="Enlarge camera").click()
        expect(page.get_by_text("Camera (large)").first).to_be_visible()
        if _docs():
            page.wait_for_timeout(1500)
            _save(page, "camera-large", docs=True)
        page.get_by_role("button", name="Close", exact=True).click()
        expect(page.get_by_text("Camera (large)")).to_have_count(0)
        page.get_by_role("button", name="Whole row").click()
        if _docs():
            page.wait_for_timeout(1500)
            _save(page, "whole-row", docs=True)
        assert sim.state() in (RunState.RUNNING, RunState.COMPLETED, RunState.STARTING)
        assert not sim.errors
    finally:
        context.close()
