"""Every fault the robot rides out is an incident, and the one that stops it too: one wire-path
run with a fault plan (line noise, CAN error frames, dropped status frames, a firmware reset, a
serial port pulled and back, in the first image area; an EMCY on arm 2's y in the second, while
that arm may be idle) ends FAULTED naming arm2.y, and each fault appears in the EventLog (the
console's log), in the device panel's health text and in the records' ``device_incidents``."""

from __future__ import annotations

import asyncio

import pytest
from fault_kit import loaded_machine_config
from scenario_kit import RUN_TIMEOUT_S, db_rows, rig_with_watch, row_farm, running

from harvestbot.records.incidents import incident_summary
from harvestbot.records.store import HarvestStore
from harvestbot.sim.fault_plan import FaultPlan
from harvestbot.state import RunState

PLAN = (
    "gripper-garbage:1@0,can-errors:40@0,status-drop:arm1.x@0,gripper-reset:1@0,"
    "gripper-unplug:2@0,drive-emcy:arm2.y@1"
)
#: (device, kind) of every incident the plan must leave, and whether it recovered.
EXPECTED = {
    ("gripper1", "corrupt_frames"): 1,
    ("can", "error_frame_bursts"): 1,
    ("arm1", "incomplete_status"): 1,
    ("gripper1", "firmware_reset"): 1,
    ("gripper2", "port_lost"): 1,
    ("arm2", "fault"): 0,
}


@pytest.mark.timeout(150)  # a whole wire run on a shared 2-core machine
async def test_each_fault_kind_is_an_event_a_health_note_and_an_incident_row(tmp_path):
    db = tmp_path / "incidents.sqlite"
    config = loaded_machine_config()
    farm = row_farm(config, 2400.0, 1)
    async with (
        rig_with_watch(config, farm, wire=True, db=db) as (rig, _watch),
        running(rig) as run,
    ):
        plan = FaultPlan.parse(PLAN)
        rig.coordinator.options.hooks.append(
            plan.hook(
                rig.clock, camera=rig.camera, can=rig.extras["can"], links=rig.extras["links"]
            )
        )
        try:
            await asyncio.wait_for(run, RUN_TIMEOUT_S * 2)
        finally:
            await plan.cancel()
        tracker = rig.coordinator.tracker
        events = [(e.source, e.level.value, e.message) for e in rig.events.recent(500)]
        health = rig.coordinator.device_health()
        run_id = rig.coordinator.run_id
    assert len(plan.injected) == 6, plan.injected
    assert tracker.run_state is RunState.FAULTED
    assert tracker.message.startswith("arm2.y: "), tracker.message
    rows = db_rows(db, "SELECT * FROM device_incidents WHERE run_id = ?", (run_id,))
    got = {(r["device"], r["kind"]): r["recovered"] for r in rows}
    for key, recovered in EXPECTED.items():
        assert key in got, f"no incident {key}: {sorted(got)}"
        assert got[key] == recovered, (key, got[key])
        device, kind = key
        assert any(s == device and kind.replace("_", " ") in m for s, _lv, m in events), key
        assert "incident" in health[device], (device, health[device])
    store = HarvestStore(db)
    try:
        summary = incident_summary(store, run_id)
    finally:
        store.close()
    assert summary["arm2 fault"]["recovered"] == 0
    assert summary["gripper1 firmware_reset"]["count"] >= 1
