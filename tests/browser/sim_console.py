"""The real simulated robot (not the fake link) with its console, on a loop of its own in a
thread (``harvestbot.cli.bench_view.SimConsole``), set up for browser tests that drive it as an
operator does: a 3.6 m row (three image areas), the operator token of these tests."""

from __future__ import annotations

from pathlib import Path

from browser_helpers import LOAD_TIMEOUT_MS, TOKEN, unlock
from playwright.sync_api import expect

from harvestbot.cli.bench_view import SimConsole
from harvestbot.config.models import RobotConfig

#: Simulated speed. The row's three image areas take about 10 s of wall time at this speed, so
#: an operator's clicks (pause, continue, stop) land before a resumed run can finish (at 40x a
#: quiet machine finished it first).
SPEED = 15.0
#: Real seconds a state may take to show in the browser (a whole image area at SPEED).
STATE_TIMEOUT_MS = 40_000
ROW_MM = 3600.0


class SimulatedConsole(SimConsole):
    """The simulated robot with its console for the browser tests (``db``, ``url``, ``rig``,
    ``errors``: internal errors logged)."""

    def __init__(self, db: Path, config: RobotConfig | None = None) -> None:
        super().__init__(db, speed=SPEED, render_hz=8.0, config=config, token=TOKEN, row_mm=ROW_MM)


def operator_page(browser_context, url: str):  # type: ignore[no-untyped-def]
    """A page of the console, unlocked for an operator; (the page, a function waiting until
    the run state badge says a state)."""
    page = browser_context.new_page()
    page.goto(url, timeout=LOAD_TIMEOUT_MS)
    state = page.locator("#hb-run-state")
    state.wait_for(timeout=LOAD_TIMEOUT_MS)
    unlock(page)
    # The controls come a moment after the token is taken: a click before could miss them.
    expect(page.get_by_role("button", name="EMERGENCY STOP")).to_be_visible()

    def expect_state(value: str) -> None:
        expect(state).to_have_attribute("data-state", value, timeout=STATE_TIMEOUT_MS)

    return page, expect_state
