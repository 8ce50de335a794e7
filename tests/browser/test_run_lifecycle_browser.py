"""The run lifecycle from the console, on the real simulated robot (not the fake link): start,
emergency stop, reset, start again (resuming), pause and continue, stop, then a new run to the
end. The badge, the counters and the records are checked at every step."""

from __future__ import annotations

import logging
import sqlite3
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import expect
from sim_console import STATE_TIMEOUT_MS, SimulatedConsole, operator_page

from harvestbot.records import HarvestStore, summarise
from harvestbot.records.yield_map import build_yield

pytestmark = pytest.mark.browser


@pytest.fixture
def sim_console(tmp_path) -> Iterator[SimulatedConsole]:
    with SimulatedConsole(tmp_path / "browser.sqlite") as sim:
        yield sim


def _runs(db: Path) -> list[sqlite3.Row]:
    con = sqlite3.connect(db)
    con.row_factory = sqlite3.Row
    try:
        return list(con.execute("SELECT * FROM runs ORDER BY run_id"))
    finally:
        con.close()


@pytest.mark.timeout(240)  # a whole run in the browser on a shared 2-core machine
def test_start_estop_reset_resume_pause_stop_and_a_new_run(
    sim_console, browser_context, artifact, caplog
):
    caplog.set_level(logging.ERROR)
    page, expect_state = operator_page(browser_context, sim_console.url)

    def click(name: str) -> None:
        page.get_by_role("button", name=name, exact=True).click()

    expect_state("idle")
    click("Start")
    expect_state("running")
    expect(page.locator("#hb-picked")).not_to_have_text("0", timeout=STATE_TIMEOUT_MS)
    expect(page.locator("#hb-speed")).to_contain_text("x")  # the speed the simulation reaches
    click("EMERGENCY STOP")
    expect_state("estopped")
    artifact(page, "estopped")
    click("Start")  # refused until a reset: the badge stays
    page.wait_for_timeout(1000)
    expect_state("estopped")
    click("Reset device")
    expect_state("idle")
    expect(page.locator("#hb-run-line")).to_contain_text("Start resumes run 1")
    click("Start")
    expect_state("running")
    expect(page.locator("#hb-run-line")).to_contain_text("run 2")
    click("Pause")
    expect_state("paused")
    click("Continue")
    expect_state("running")
    click("Stop")
    expect_state("stopped")
    artifact(page, "stopped")
    # The yield strip of the stopped run 2 and the run it resumed, as the records have it.
    store = HarvestStore(sim_console.db)
    try:
        stopped_yield = build_yield(store, [1, 2]).totals()
    finally:
        store.close()
    strip = page.locator("#hb-yield")
    expect(strip).to_have_attribute("data-picked", str(stopped_yield["picked"]), timeout=5000)
    expect(strip).to_have_attribute("data-left", str(stopped_yield["left"]))
    expect(page.get_by_text("run 2 (resuming 1)")).to_be_visible()
    assert stopped_yield["picked"] > 0
    click("Start a new run")
    expect(page.locator("#hb-run-line")).to_contain_text("run 3", timeout=STATE_TIMEOUT_MS)
    expect_state("completed")
    picked = int(page.locator("#hb-picked").inner_text())
    artifact(page, "completed")

    runs = _runs(sim_console.db)
    assert [(r["run_id"], r["status"], r["resumed_from"]) for r in runs] == [
        (1, "stopped", None),
        (2, "stopped", 1),
        (3, "completed", None),
    ]
    assert runs[0]["stop_reason"].startswith("emergency stop by console:")
    assert runs[1]["stop_reason"].startswith("stopped by console:")
    store = HarvestStore(sim_console.db)
    try:
        summary = summarise(store, 3)
        seqs = [
            (r["run_id"], r["seq"])
            for r in store.query("SELECT run_id, seq FROM image_areas ORDER BY area_id")
        ]
    finally:
        store.close()
    assert picked == summary["picked"]  # the console and the records agree
    assert len(seqs) == len(set(seqs))  # no run's image areas written twice
    assert not sim_console.errors
    assert not [r for r in caplog.records if r.name != "harvestbot" or "safety" not in r.message]
