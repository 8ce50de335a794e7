"""Camera hiccups are ridden out: a 3 s stall is retried with back-off, the image area perceived
once the camera is back, and the harvest goes on; an outage longer than
``camera.outage_timeout_s`` (60 s here, against the default 30 s) ends the run FAULTED naming the
camera and how long it was tried. Both are device incidents in the EventLog and the records
(direct devices on the VirtualClock: the camera path is the same on the wire)."""

from __future__ import annotations

import asyncio

from scenario_kit import RUN_TIMEOUT_S, db_rows, rig_with_watch, running, sim_config, type_farm

from harvestbot.sim.fault_plan import FaultPlan
from harvestbot.state import RunState


async def _run_with(plan: str, db):
    config = sim_config()
    async with (
        rig_with_watch(config, type_farm(config, "A", 1), wire=False, db=db) as (rig, watch),
        running(rig) as run,
    ):
        faults = FaultPlan.parse(plan)
        rig.coordinator.options.hooks.append(faults.hook(rig.clock, camera=rig.camera))
        try:
            await asyncio.wait_for(run, RUN_TIMEOUT_S)
        finally:
            await faults.cancel()
        events = list(rig.events.recent(500))
        health = rig.coordinator.device_health()
        return rig.coordinator, watch, events, health, faults


def _incidents(db):
    return db_rows(db, "SELECT device, kind, recovered, count, detail FROM device_incidents")


async def test_a_3_s_camera_stall_is_ridden_out_and_the_harvest_goes_on(tmp_path):
    db = tmp_path / "stall.sqlite"
    coordinator, watch, events, health, faults = await _run_with("camera-stall:3@0", db)
    assert faults.injected, "the stall was not injected"
    assert coordinator.tracker.run_state is RunState.COMPLETED, coordinator.tracker.message
    assert watch.reports, "the area was not harvested after the stall"
    assert coordinator.perceiver.frames >= 1
    messages = [(e.level.value, e.source, e.message) for e in events]
    assert any(s == "camera" and "camera outage" in m and lv == "warning" for lv, s, m in messages)
    assert any(s == "camera" and "recovered" in m for _lv, s, m in messages)
    assert "1 incident this run" in health["camera"]
    (row,) = [r for r in _incidents(db) if r["kind"] == "camera_outage"]
    assert row["device"] == "camera" and row["recovered"] == 1 and row["count"] >= 1


async def test_a_60_s_camera_outage_is_a_clear_fault(tmp_path):
    db = tmp_path / "outage.sqlite"
    coordinator, _watch, events, health, _faults = await _run_with("camera-stall:60@0", db)
    tracker = coordinator.tracker
    assert tracker.run_state is RunState.FAULTED
    assert tracker.message.startswith("camera: no frame within")
    assert (
        "still gone after" in tracker.message and "camera.outage_timeout_s = 30" in tracker.message
    )
    rows = [dict(r) for r in _incidents(db) if r["kind"] == "camera_outage"]
    assert len(rows) == 1 and rows[0]["recovered"] == 0, rows
    (run,) = db_rows(db, "SELECT status, stop_reason FROM runs")
    assert run["status"] == "faulted" and "camera" in run["stop_reason"]
    assert any(
        e.source == "camera" and e.level.value == "error" and "not recovered" in e.message
        for e in events
    )
    assert "1 incident this run" in health["camera"]
