"""A device fault seen and cleared from the console, on the real simulated robot: a drive faults
mid-run; the console shows the faulted state, the device, the reason in the event log and
"Reset resumes run 1" (``faults.after_device_fault = "wait_for_reset"``); the operator's Reset
resumes the run; the records hold the faulted run, its incident and the resumed run."""

from __future__ import annotations

import logging
import sqlite3
from collections.abc import Iterator

import pytest
from playwright.sync_api import expect
from sim_console import SimulatedConsole, operator_page

from harvestbot.config import load_config
from harvestbot.core.types import ArmId

pytestmark = pytest.mark.browser

REASON = "motor blocked (injected)"


@pytest.fixture
def sim_console(tmp_path) -> Iterator[SimulatedConsole]:
    base = load_config(None)
    config = base.model_copy(
        update={"faults": base.faults.model_copy(update={"after_device_fault": "wait_for_reset"})}
    )
    with SimulatedConsole(tmp_path / "fault.sqlite", config) as sim:
        yield sim


def _rows(db, sql: str) -> list[sqlite3.Row]:
    con = sqlite3.connect(db)
    con.row_factory = sqlite3.Row
    try:
        return list(con.execute(sql))
    finally:
        con.close()


@pytest.mark.timeout(180)
def test_a_drive_fault_shows_in_the_console_and_reset_resumes_the_run(
    sim_console, browser_context, artifact, caplog
):
    caplog.set_level(logging.ERROR)
    page, expect_state = operator_page(browser_context, sim_console.url)
    expect_state("idle")
    page.get_by_role("button", name="Start", exact=True).click()
    expect_state("running")
    sim_console.call(lambda rig: rig.coordinator.devices.arms[ArmId.ARM2].trip("y", REASON))
    expect_state("faulted")
    expect(page.locator("#hb-events")).to_contain_text(REASON)
    expect(page.locator("#hb-devices")).to_contain_text("faulted")
    expect(page.locator("#hb-run-line")).to_contain_text("Reset resumes run 1")
    artifact(page, "faulted-waiting-for-reset")
    page.get_by_role("button", name="Reset device", exact=True).click()
    expect_state("running")
    expect(page.locator("#hb-run-line")).to_contain_text("run 2")
    page.get_by_role("button", name="Stop", exact=True).click()
    expect_state("stopped")

    runs = _rows(sim_console.db, "SELECT run_id, status, stop_reason, resumed_from FROM runs")
    assert [(r["run_id"], r["status"], r["resumed_from"]) for r in runs] == [
        (1, "faulted", None),
        (2, "stopped", 1),
    ]
    assert REASON in runs[0]["stop_reason"]
    incidents = _rows(sim_console.db, "SELECT run_id, device, recovered FROM device_incidents")
    assert any(i["run_id"] == 1 and i["device"].startswith("arm2") for i in incidents), incidents
    assert not sim_console.errors
