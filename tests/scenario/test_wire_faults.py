"""Faults on the wire path: the real CiA 402 driver against the drive emulators on the virtual CAN
bus and the real serial driver against the gripper firmware on a pty, on the simulation's paced
VirtualClock (``harvestbot.app.make_clock``).

- a drive faults during a pick: the run ends FAULTED naming the device, axis and reason, every
  completed attempt stays recorded, both arms stand still;
- a gripper's serial port is lost mid-run: the driver reopens the port when it comes back within
  its reconnect timeout and the run goes on; when it never comes back the run stops FAULTED with
  the gripper's error, every completed attempt recorded, both arms still.
"""

from __future__ import annotations

import asyncio

from scenario_kit import (
    RUN_TIMEOUT_S,
    assert_every_attempt_recorded,
    assert_no_rail_violation,
    db_rows,
    live_run,
    mid_pick,
    type_farm,
    wire_config,
)

from harvestbot.core.types import ArmId, Axis
from harvestbot.sim.can_emulator.drive import EMCY_MOTOR_BLOCKED
from harvestbot.state import RunState

#: Real seconds the run may take to end once faulted.
END_TIMEOUT_S = 20.0
#: Simulated seconds the arms may take to come to rest once the run has ended (the quick-stop
#: ramp; the emergency-stop scenario allows as much). Simulated time does not move between the
#: run's end and this test's look, so the ramp may still be running then.
SETTLE_S = 0.5
#: Simulated seconds after that over which no arm axis may move.
STILL_S = 2.0
#: The port comes back after this many simulated seconds (within the driver's reconnect timeout).
REPLUG_AFTER_S = 0.3

ARM_AXES = [(arm, axis) for arm in (ArmId.ARM1, ArmId.ARM2) for axis in (Axis.X, Axis.Y, Axis.Z)]


def _wire_run(db):
    """A wire-path run of one type-A cluster (``live_run``), for a wire fault to strike mid-pick."""
    config = wire_config()
    return live_run(config, type_farm(config, "A", 1), db, wire=True)


def _physical(hw) -> dict[tuple[ArmId, Axis], float]:
    return {(a, x): hw.axis_position_mm(a, x) for a, x in ARM_AXES}


async def _assert_arms_still(rig) -> None:
    hw = rig.extras["can"]
    await rig.clock.sleep(SETTLE_S)
    before = _physical(hw)
    await rig.clock.sleep(STILL_S)
    after = _physical(hw)
    assert after == before, "an arm axis moved after the run ended"
    for a, x in ARM_AXES:
        assert hw.drive(a, x).velocity == 0.0


def _assert_interrupted_attempt_recorded(db, arm: ArmId, device: str) -> None:
    """The attempt the fault interrupted is the last of its arm, failed with a device fault."""
    rows = db_rows(
        db,
        "SELECT outcome, failure_cause, detail FROM pick_attempts WHERE arm = ? "
        "ORDER BY attempt_id",
        (int(arm),),
    )
    assert rows, "the interrupted attempt was not recorded"
    last = rows[-1]
    assert (last["outcome"], last["failure_cause"]) == ("failed", "device_fault")
    assert device in last["detail"]


async def test_drive_fault_during_a_pick_stops_the_run_and_names_the_axis(tmp_path):
    db = tmp_path / "fault.sqlite"
    async with _wire_run(db) as (rig, watch, run):
        coordinator = rig.coordinator
        hw = rig.extras["can"]

        async def fault(arm: ArmId) -> None:
            hw.drive(arm, Axis.Y).fault(EMCY_MOTOR_BLOCKED, hw.clock.now())

        arm = await mid_pick(rig, fault)
        axis = f"{arm.label}.y"
        await asyncio.wait_for(run, END_TIMEOUT_S)

        tracker = coordinator.tracker
        assert tracker.run_state is RunState.FAULTED, tracker.message
        assert axis in tracker.message and "motor blocked" in tracker.message
        await _assert_arms_still(rig)
        assert_no_rail_violation(rig, watch)
        run_id = coordinator.run_id
        assert run_id is not None
    assert_every_attempt_recorded(db, run_id, watch)
    _assert_interrupted_attempt_recorded(db, arm, axis)
    (row,) = db_rows(db, "SELECT status, stop_reason FROM runs")
    assert row["status"] == "faulted"
    assert axis in row["stop_reason"] and "motor blocked" in row["stop_reason"]
    assert "started" not in {a["status"] for a in db_rows(db, "SELECT status FROM image_areas")}


async def test_gripper_port_lost_and_back_the_run_goes_on(tmp_path):
    db = tmp_path / "replug.sqlite"
    async with _wire_run(db) as (rig, watch, run):
        coordinator = rig.coordinator
        links = rig.extras["links"]

        async def unplug(arm: ArmId) -> None:
            await links[arm].unplug(replug_after_s=REPLUG_AFTER_S)

        arm = await mid_pick(rig, unplug)
        link = links[arm]
        await asyncio.wait_for(run, RUN_TIMEOUT_S)
        tracker = coordinator.tracker
        assert tracker.run_state is RunState.COMPLETED, tracker.message
        gripper = coordinator.devices.grippers[arm]
        assert link.unplugs == 1 and gripper.stats.reconnects >= 1
        assert_no_rail_violation(rig, watch)
        run_id = coordinator.run_id
        assert run_id is not None
    assert_every_attempt_recorded(db, run_id, watch)
    assert watch.reports
    (row,) = db_rows(db, "SELECT status FROM runs")
    assert row["status"] == "completed"


async def test_gripper_port_lost_for_good_stops_the_run_with_a_gripper_error(tmp_path):
    db = tmp_path / "unplug.sqlite"
    async with _wire_run(db) as (rig, watch, run):
        coordinator = rig.coordinator
        links = rig.extras["links"]

        async def unplug(arm: ArmId) -> None:
            await links[arm].unplug()

        arm = await mid_pick(rig, unplug)
        device = f"gripper{int(arm)}"
        await asyncio.wait_for(run, END_TIMEOUT_S + rig.config.gripper.reconnect_timeout_s)
        tracker = coordinator.tracker
        assert tracker.run_state is RunState.FAULTED, tracker.message
        assert device in tracker.message
        await _assert_arms_still(rig)
        run_id = coordinator.run_id
        assert run_id is not None
    assert_every_attempt_recorded(db, run_id, watch)
    _assert_interrupted_attempt_recorded(db, arm, device)
    (row,) = db_rows(db, "SELECT status, stop_reason FROM runs")
    assert row["status"] == "faulted" and device in row["stop_reason"]
