"""The run lifecycle from the console, on the real simulated robot (not the fake link): start,
emergency stop, reset, start again (resuming), pause and continue, stop, then a new run to the
end. The badge, the counters and the records are checked at every step."""

from __future__ import annotations

import asyncio
import logging
import sqlite3
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from browser_helpers import LOAD_TIMEOUT_MS, TOKEN, unlock
from playwright.sync_api import expect

from harvestbot.app import SimOptions, SimRig, simulated_robot
from harvestbot.config import load_config
from harvestbot.config.models import ConsoleConfig
from harvestbot.control.area import HarvestSettings
from harvestbot.link import ControllerLink, running
from harvestbot.records import HarvestStore, summarise
from harvestbot.sim.farm import scene_farm
from harvestbot.sim.scene_view import world_view
from harvestbot.sim.scenegen import generate_row
from web.console import Console

pytestmark = pytest.mark.browser

#: Simulated speed: the steps are seconds of wall time apart, several image areas long.
SPEED = 40.0
#: Real seconds a state may take to show in the browser (a whole image area at SPEED).
STATE_TIMEOUT_MS = 40_000


class SimulatedConsole:
    """The simulated robot with its console, on a loop of its own in a thread."""

    def __init__(self, db: Path) -> None:
        self.db = db
        self.url = ""
        self.rig: SimRig | None = None
        self._ready = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread = threading.Thread(target=lambda: asyncio.run(self._main()), daemon=True)
        self.errors: list[str] = []

    def __enter__(self) -> SimulatedConsole:
        self._thread.start()
        assert self._ready.wait(60), "the simulated robot did not come up"
        return self

    def __exit__(self, *_exc: object) -> None:
        assert self._loop is not None and self.rig is not None
        self._loop.call_soon_threadsafe(self.rig.coordinator.request_shutdown, "test over")
        self._thread.join(60)

    async def _main(self) -> None:
        config = load_config(None)
        farm = scene_farm(generate_row(3600.0, 5), config)
        options = SimOptions(
            seed=1,
            speed=SPEED,
            wire=False,
            db_path=str(self.db),
            autostart=False,
            settings=HarvestSettings(arms=2),
        )
        async with simulated_robot(config, farm, options) as rig:
            self.rig = rig
            rig.events.add_listener(
                lambda e: self.errors.append(e.message) if "internal error" in e.message else None
            )
            link = ControllerLink(
                rig.coordinator, rig.clock, farm.map, lambda: world_view(rig.world)
            )
            console = Console(
                link, ConsoleConfig(host="127.0.0.1", port=0), token=TOKEN, render_hz=8.0
            )
            async with running(link):
                console.start()
                self.url = console.url
                self._loop = asyncio.get_running_loop()
                self._ready.set()
                try:
                    await rig.coordinator.run()
                finally:
                    console.stop()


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
    page = browser_context.new_page()
    page.goto(sim_console.url, timeout=LOAD_TIMEOUT_MS)
    page.locator("#hb-run-state").wait_for(timeout=LOAD_TIMEOUT_MS)
    unlock(page)
    state = page.locator("#hb-run-state")

    def click(name: str) -> None:
        page.get_by_role("button", name=name, exact=True).click()

    def expect_state(value: str) -> None:
        expect(state).to_have_attribute("data-state", value, timeout=STATE_TIMEOUT_MS)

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
