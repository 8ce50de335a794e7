"""One run lifecycle (docs/harvest.md): start, emergency stop, reset and start again (a new run or
the stopped one resumed), stop mid-pick, faults and bugs; the state, the counters and the records
agree at every step. Direct devices on a VirtualClock."""

from __future__ import annotations

import asyncio
import contextlib

import pytest
from scenario_kit import (
    RUN_TIMEOUT_S,
    arm_positions,
    db_rows,
    mid_pick,
    rig_with_watch,
    row_farm,
    running,
    sim_config,
    wire_config,
)

from harvestbot.control.navigator import NavState
from harvestbot.core.types import ArmId
from harvestbot.records import HarvestStore, summarise
from harvestbot.state import Command, CommandKind, RunState

#: Two image areas with enough ripe berries for both arms.
ROW_MM, ROW_SEED = 2400.0, 5
#: Simulated seconds within which every axis stands still after an emergency stop.
HALT_BOUND_S = 0.1


async def _until(rig, state: RunState, timeout_s: float = 3600.0) -> None:
    """Let simulated time pass until the run is in ``state``."""
    tracker = rig.coordinator.tracker
    deadline = rig.clock.now() + timeout_s
    while tracker.run_state is not state:
        assert rig.clock.now() < deadline, f"still {tracker.run_state}: {tracker.message}"
        await rig.clock.sleep(0.05)


def _send(rig, kind: CommandKind, **fields) -> None:
    rig.coordinator.submit(Command(kind, source="console:test", **fields))


def _summary(db, run_id):
    store = HarvestStore(db)
    try:
        return summarise(store, run_id)
    finally:
        store.close()


@contextlib.asynccontextmanager
async def _session(db, *, wire: bool = False, config=None):
    """The simulated robot on the usual row, its session running, waiting for commands: the
    rig, its watch and the session's task."""
    if config is None:
        config = wire_config() if wire else sim_config()
    farm = row_farm(config, ROW_MM, ROW_SEED)
    async with (
        rig_with_watch(config, farm, wire=wire, db=db, autostart=False) as (rig, watch),
        running(rig) as session,
    ):
        yield rig, watch, session


async def _homed(rig) -> None:
    """Home every axis (and let the homing finish)."""
    _send(rig, CommandKind.HOME)
    await rig.clock.sleep(30.0)


async def _shut_down(rig, session) -> None:
    rig.coordinator.request_shutdown("test over")
    await asyncio.wait_for(session, RUN_TIMEOUT_S)


def _still(rig) -> bool:
    return all(arm.status().speed_mm_s == 0.0 for arm in rig.coordinator.devices.arms.values())


async def _until_moving(rig, limit_s: float = 2.0) -> None:
    """Let simulated time pass until an axis moves (at most ``limit_s``)."""
    deadline = rig.clock.now() + limit_s
    while _still(rig):
        assert rig.clock.now() < deadline, "nothing moved"
        await rig.clock.sleep(0.005)


@pytest.mark.parametrize("after", ["stop", "wait_for_reset"])
async def test_after_a_device_fault_reset_resumes_the_run_only_when_the_config_says_so(
    tmp_path, after
):
    base = sim_config()
    config = base.model_copy(
        update={"faults": base.faults.model_copy(update={"after_device_fault": after})}
    )
    db = tmp_path / "fault.sqlite"
    async with _session(db, config=config) as (rig, _watch, session):
        coordinator = rig.coordinator
        _send(rig, CommandKind.START)

        async def trip(arm_id: ArmId) -> None:
            coordinator.devices.arms[arm_id].trip("y", "motor blocked (injected)")

        await mid_pick(rig, trip)
        await _until(rig, RunState.FAULTED)
        first = coordinator.run_id
        waiting = any("Reset resumes the run" in e.message for e in rig.events.recent(50))
        assert coordinator.snapshot().resumes_on_reset == waiting
        _send(rig, CommandKind.START)  # refused either way: a reset is due
        await rig.clock.sleep(1.0)
        assert coordinator.tracker.run_state is RunState.FAULTED
        _send(rig, CommandKind.RESET)
        if after == "stop":
            await _until(rig, RunState.IDLE)
            await rig.clock.sleep(5.0)  # nothing starts by itself
            assert coordinator.tracker.run_state is RunState.IDLE
            assert coordinator.run_id == first
        else:
            await _until(rig, RunState.COMPLETED)
        second = coordinator.run_id
        await _shut_down(rig, session)
    assert waiting == (after == "wait_for_reset")
    runs = {r["run_id"]: r for r in db_rows(db, "SELECT * FROM runs")}
    assert runs[first]["status"] == "faulted"
    assert "motor blocked (injected)" in runs[first]["stop_reason"]
    if after == "wait_for_reset":
        assert second != first
        assert runs[second]["status"] == "completed"
        assert runs[second]["resumed_from"] == first


@pytest.mark.parametrize("resume", [True, False])
async def test_start_after_an_emergency_stop_and_reset_begins_a_new_records_run(tmp_path, resume):
    db = tmp_path / "life.sqlite"
    async with _session(db) as (rig, watch, session):
        coordinator = rig.coordinator
        assert coordinator.tracker.run_state is RunState.IDLE
        _send(rig, CommandKind.START)
        await rig.clock.sleep(0.01)
        assert coordinator.tracker.run_state is RunState.STARTING

        async def estop(_arm: ArmId) -> None:
            _send(rig, CommandKind.EMERGENCY_STOP)

        await mid_pick(rig, estop)
        await _until(rig, RunState.ESTOPPED)
        first = coordinator.run_id
        await rig.clock.sleep(1.0)
        assert coordinator.resumable() is not None
        _send(rig, CommandKind.START)  # refused: a reset is due
        await rig.clock.sleep(1.0)
        assert coordinator.tracker.run_state is RunState.ESTOPPED
        assert any("reset it first" in e.message for e in rig.events.recent(50))
        _send(rig, CommandKind.RESET)
        await _until(rig, RunState.IDLE)
        _send(rig, CommandKind.START, resume=resume)
        await _until(rig, RunState.COMPLETED)
        second = coordinator.run_id
        counters = coordinator.tracker.counters()
        await _shut_down(rig, session)
    assert first is not None and second is not None and second != first
    runs = {r["run_id"]: r for r in db_rows(db, "SELECT * FROM runs")}
    assert runs[first]["status"] == "stopped"
    assert runs[first]["stop_reason"] == "emergency stop by console:test"
    assert runs[second]["status"] == "completed"
    assert runs[second]["resumed_from"] == (first if resume else None)
    areas = db_rows(db, "SELECT run_id, seq, status FROM image_areas ORDER BY area_id")
    first_done = {a["seq"] for a in areas if a["run_id"] == first and a["status"] == "done"}
    second_seqs = [a["seq"] for a in areas if a["run_id"] == second]
    if resume:  # the areas the first run finished are not harvested again
        assert not first_done & set(second_seqs)
    else:
        assert second_seqs == sorted(second_seqs) and second_seqs[0] == 0
    # The console's counters are the records' figures of the same run.
    summary = _summary(db, second)
    assert (counters.targets, counters.picked, counters.attempts, counters.image_areas) == (
        summary["targets"],
        summary["picked"],
        summary["attempts"],
        summary["image_areas"],
    )
    # The emergency stop cut an attempt short: recorded as interrupted, not as a failure.
    outcomes = [
        r["outcome"]
        for r in db_rows(db, "SELECT outcome FROM pick_attempts WHERE run_id = ?", (first,))
    ]
    assert "interrupted" in outcomes
    assert _summary(db, first)["interrupted_attempts"] == outcomes.count("interrupted")
    assert all(r.outcome.value != "failed" or r.cause is not None for r in watch.reports)


async def test_a_stop_mid_pick_records_the_attempt_as_interrupted_and_the_run_stopped(tmp_path):
    db = tmp_path / "stop.sqlite"
    async with _session(db) as (rig, _watch, session):
        coordinator = rig.coordinator
        _send(rig, CommandKind.START)

        async def stop(_arm: ArmId) -> None:
            _send(rig, CommandKind.STOP)

        await mid_pick(rig, stop)
        await _until(rig, RunState.STOPPED)
        await rig.clock.sleep(1.0)  # the records are closed
        run_id = coordinator.run_id
        counters = coordinator.tracker.counters()
        assert coordinator.resumable() is not None
        await _shut_down(rig, session)
    (row,) = db_rows(db, "SELECT status, stop_reason FROM runs")
    assert (row["status"], row["stop_reason"]) == ("stopped", "stopped by console:test")
    rows = db_rows(db, "SELECT outcome FROM pick_attempts WHERE run_id = ?", (run_id,))
    assert rows[-1]["outcome"] == "interrupted"
    summary = _summary(db, run_id)
    assert summary["interrupted_attempts"] >= 1
    assert counters.interrupted == summary["interrupted_attempts"]
    assert counters.attempts == summary["attempts"] == len(rows) - summary["interrupted_attempts"]


@pytest.mark.parametrize("command", [CommandKind.HOME, CommandKind.RESET])
async def test_the_emergency_stop_overtakes_home_and_reset(tmp_path, command):
    async with _session(tmp_path / "h.sqlite") as (rig, _watch, session):
        coordinator = rig.coordinator
        _send(rig, CommandKind.MANUAL, on=True)  # a jog first, so homing has a way to go
        await rig.clock.sleep(0.2)
        _send(rig, CommandKind.JOG, arm=ArmId.ARM1, delta_mm=(40.0, 40.0, 40.0))
        await rig.clock.sleep(2.0)
        _send(rig, CommandKind.MANUAL, on=False)
        await rig.clock.sleep(0.2)
        _send(rig, command)
        await _until_moving(rig)
        pressed = rig.clock.now()
        _send(rig, CommandKind.EMERGENCY_STOP)
        while not _still(rig) and rig.clock.now() - pressed < 2.0:
            await rig.clock.sleep(0.002)
        halted = rig.clock.now() - pressed
        assert halted <= HALT_BOUND_S, f"halted {halted * 1000:.0f} ms after the press"
        await rig.clock.sleep(1.0)
        assert coordinator.tracker.run_state is RunState.ESTOPPED
        before = {a: arm.status().position for a, arm in coordinator.devices.arms.items()}
        await rig.clock.sleep(30.0)  # the cancelled homing does not carry on
        assert before == {a: arm.status().position for a, arm in coordinator.devices.arms.items()}
        await _shut_down(rig, session)


async def test_the_emergency_stop_halts_a_jog(tmp_path):
    async with _session(tmp_path / "j.sqlite") as (rig, _watch, session):
        coordinator = rig.coordinator
        await _homed(rig)
        _send(rig, CommandKind.MANUAL, on=True)
        await rig.clock.sleep(0.1)
        assert coordinator.tracker.run_state is RunState.MANUAL
        _send(rig, CommandKind.JOG, arm=ArmId.ARM1, delta_mm=(0.0, 45.0, 0.0))
        await _until_moving(rig)
        pressed = rig.clock.now()
        _send(rig, CommandKind.EMERGENCY_STOP)
        while not _still(rig) and rig.clock.now() - pressed < 2.0:
            await rig.clock.sleep(0.002)
        assert rig.clock.now() - pressed <= HALT_BOUND_S
        y = coordinator.devices.arms[ArmId.ARM1].status().position.y
        assert 0.0 < y < 45.0  # stopped part of the way
        await rig.clock.sleep(0.5)
        assert coordinator.tracker.run_state is RunState.ESTOPPED
        await _shut_down(rig, session)


async def test_jogs_outside_manual_mode_or_the_limits_are_refused(tmp_path):
    async with _session(tmp_path / "j.sqlite") as (rig, _watch, session):
        await _homed(rig)
        _send(rig, CommandKind.JOG, arm=ArmId.ARM1, delta_mm=(1.0, 0.0, 0.0))
        await rig.clock.sleep(0.1)
        assert any("enter manual mode first" in e.message for e in rig.events.recent(20))
        _send(rig, CommandKind.MANUAL, on=True)
        for delta, words in (
            ((-5.0, 0.0, 0.0), "outside"),  # arm 1 is at x = 0, its lower limit
            ((float("nan"), 0.0, 0.0), "finite"),
            ((0.0, 0.0, 1e9), "at most"),
            ((0.0, 0.0, -5.0), "outside"),
        ):
            _send(rig, CommandKind.JOG, arm=ArmId.ARM1, delta_mm=delta)
            await rig.clock.sleep(0.1)
            assert any(words in e.message for e in rig.events.recent(5)), words
        assert _still(rig)
        await _shut_down(rig, session)


async def test_a_bug_in_the_harvest_ends_the_run_faulted_with_the_reason(tmp_path):
    db = tmp_path / "bug.sqlite"
    async with _session(db) as (rig, _watch, session):
        coordinator = rig.coordinator

        async def broken(*_args, **_kwargs):
            raise ZeroDivisionError("division by zero in a test")

        coordinator.perceiver.perceive = broken  # type: ignore[method-assign]
        _send(rig, CommandKind.START)
        await _until(rig, RunState.FAULTED)
        message = coordinator.tracker.message
        # The command loop lives on: a later command is still carried out.
        _send(rig, CommandKind.RESET)
        await _until(rig, RunState.IDLE)
        await _shut_down(rig, session)
    assert message == "internal error: ZeroDivisionError: division by zero in a test"
    (row,) = db_rows(db, "SELECT status, stop_reason FROM runs")
    assert (row["status"], row["stop_reason"]) == ("faulted", message)


async def test_a_shutdown_during_home_cancels_it_and_halts_every_axis(tmp_path):
    """Ctrl-C (SIGINT) while homing: the homing stops at once, not when it is done."""
    async with _session(tmp_path / "h.sqlite") as (rig, _watch, session):
        coordinator = rig.coordinator
        await _homed(rig)
        _send(rig, CommandKind.MANUAL, on=True)
        await rig.clock.sleep(0.1)
        _send(rig, CommandKind.JOG, arm=ArmId.ARM1, delta_mm=(0.0, 35.0, 35.0))
        await rig.clock.sleep(3.0)
        _send(rig, CommandKind.MANUAL, on=False)
        await rig.clock.sleep(0.1)
        _send(rig, CommandKind.HOME)
        await _until_moving(rig)
        pressed = rig.clock.now()
        coordinator.request_shutdown("stopped by SIGINT")
        while not _still(rig) and rig.clock.now() - pressed < 2.0:
            await rig.clock.sleep(0.002)
        assert rig.clock.now() - pressed <= HALT_BOUND_S
        await asyncio.wait_for(session, RUN_TIMEOUT_S)
        here = coordinator.devices.arms[ArmId.ARM1].status().position
        assert (here.y, here.z) != (0.0, 0.0)  # the homing stopped part of the way
        await rig.clock.sleep(30.0)
        assert coordinator.devices.arms[ArmId.ARM1].status().position == here


async def test_a_shutdown_during_homing_halts_the_wire_drives(tmp_path):
    """On the wire path the drive homes by itself once told to: cancelling the driver's
    coroutine alone would leave it moving. The shutdown halts it."""
    async with _session(tmp_path / "w.sqlite", wire=True) as (rig, _watch, session):
        coordinator = rig.coordinator
        _send(rig, CommandKind.HOME)
        await _until_moving(rig, limit_s=10.0)
        await rig.clock.sleep(0.5)
        coordinator.request_shutdown("stopped by SIGINT")
        await asyncio.wait_for(session, RUN_TIMEOUT_S)
        await rig.clock.sleep(0.5)  # the halt ramp and a status period
        here = arm_positions(rig)
        await rig.clock.sleep(5.0)
        assert arm_positions(rig) == here, "an axis went on homing after the shutdown"


async def test_a_pause_while_the_base_drives_holds_it_and_continue_drives_on(tmp_path):
    db = tmp_path / "drive.sqlite"
    async with _session(db) as (rig, _watch, session):
        coordinator = rig.coordinator
        navigator = coordinator.driver
        _send(rig, CommandKind.START)
        deadline = rig.clock.now() + 3600.0
        while not (coordinator.areas_done >= 1 and navigator.progress.state is NavState.DRIVING):
            assert rig.clock.now() < deadline, "the base never drove on after the first area"
            await rig.clock.sleep(0.05)
        await rig.clock.sleep(0.5)  # well under way
        _send(rig, CommandKind.PAUSE)
        await _until(rig, RunState.PAUSED)
        await rig.clock.sleep(2.0)  # the halt ramp
        held = rig.platform.pose()
        await rig.clock.sleep(20.0)
        assert rig.platform.pose() == held, "the base moved while paused"
        assert coordinator.tracker.run_state is RunState.PAUSED
        _send(rig, CommandKind.CONTINUE)
        await _until(rig, RunState.COMPLETED)
        await _shut_down(rig, session)
    (row,) = db_rows(db, "SELECT status FROM runs")
    assert row["status"] == "completed"
