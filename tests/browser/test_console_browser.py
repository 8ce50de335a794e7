"""The operator console as an operator and a viewer see it in headless Chromium."""

from __future__ import annotations

import re

import pytest
from browser_helpers import TOKEN, unlock, wait_for
from playwright.sync_api import expect

from harvestbot.state import RunState

pytestmark = pytest.mark.browser


def _picked(page) -> int:
    return int(page.locator("#hb-picked").inner_text())


def test_page_loads_with_3d_canvas_and_panels(open_page, artifact):
    page = open_page()
    expect(page.locator("canvas").first).to_be_visible()
    for panel in (
        "Run",
        "Farm map",
        "Counters",
        "Cycle times (s per picked berry)",
        "Devices",
        "Event log",
    ):
        expect(page.get_by_text(panel, exact=True).first).to_be_visible()
    expect(page.locator("#hb-run-state")).to_have_attribute("data-state", "idle")
    artifact(page, "loaded")


def test_viewer_has_no_controls(open_page, artifact, console):
    page = open_page()
    expect(page.get_by_role("button", name="Unlock controls")).to_be_visible()
    for name in ("EMERGENCY STOP", "Start", "Home", "Reset device"):
        expect(page.get_by_role("button", name=name)).to_have_count(0)
    assert console.gate.operators() == frozenset()
    artifact(page, "viewer")


def test_token_gives_controls_to_that_browser_only(open_page, artifact, console):
    viewer, operator = open_page(), open_page()
    unlock(operator, "not-the-token-at-all")
    expect(operator.get_by_role("button", name="EMERGENCY STOP")).to_have_count(0)
    wait_for(lambda: console.gate._client_failures)
    # Wait out the one-second back-off, then the right token works.
    operator.wait_for_timeout(1100)
    unlock(operator, TOKEN)
    expect(operator.get_by_role("button", name="EMERGENCY STOP")).to_be_visible()
    expect(operator.get_by_role("button", name="Start", exact=True)).to_be_visible()
    expect(viewer.get_by_role("button", name="EMERGENCY STOP")).to_have_count(0)
    artifact(operator, "operator")


def test_start_makes_the_picked_counter_rise(open_page, artifact, fake_link):
    page = open_page()
    unlock(page)
    page.get_by_role("button", name="Start", exact=True).click()
    expect(page.locator("#hb-run-state")).to_have_attribute(
        "data-state", re.compile("starting|running")
    )
    expect(page.locator("#hb-picked")).not_to_have_text("0", timeout=20_000)
    assert _picked(page) >= 1 and fake_link.snapshot().counters.picked >= 1
    artifact(page, "running")


def test_emergency_stop_halts_the_arms_and_shows_it(open_page, artifact, fake_link):
    page = open_page()
    unlock(page)
    page.get_by_role("button", name="Start", exact=True).click()
    wait_for(lambda: any(a.speed_mm_s > 50 for a in fake_link.snapshot().arms))
    page.get_by_role("button", name="EMERGENCY STOP").click()
    expect(page.locator("#hb-run-state")).to_have_attribute("data-state", "estopped")
    snap = fake_link.snapshot()
    assert snap.run_state is RunState.ESTOPPED
    assert all(a.speed_mm_s == 0.0 for a in snap.arms)
    held = [a.position_mm for a in snap.arms]
    page.wait_for_timeout(500)
    assert [a.position_mm for a in fake_link.snapshot().arms] == held
    expect(page.locator("#hb-devices")).to_contain_text("emergency stop")
    artifact(page, "estopped")
