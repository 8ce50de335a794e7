"""An emergency stop in the middle of a pick: every axis halts within a bounded time, the run
ends ESTOPPED, the records are closed, and nothing hangs."""

from __future__ import annotations

import asyncio

from scenario_kit import (
    arm_positions,
    assert_every_attempt_recorded,
    db_rows,
    live_run,
    mid_pick,
    row_farm,
    sim_config,
)

from harvestbot.core.types import ArmId
from harvestbot.state import Command, CommandKind, RunState

#: Simulated time within which every axis must stand still after the stop: the quick-stop ramp
#: from the fastest move (paper: 1.0 m/s at 10 m/s^2 decelerates in 0.1 s) plus one status tick.
HALT_BOUND_S = 0.5
#: Simulated time within which the run ends after the stop (quick stop, halt, records closed).
END_BOUND_S = 2.0
#: Real seconds the run may take to end after the emergency stop (a hang fails the test).
END_TIMEOUT_S = 10.0


async def test_emergency_stop_mid_pick_halts_every_axis_and_closes_the_records(tmp_path):
    config = sim_config()
    farm = row_farm(config, 2400.0, 5)
    db = tmp_path / "estop.sqlite"
    async with live_run(config, farm, db, wire=False) as (rig, watch, run):
        coordinator = rig.coordinator
        stopped: list[float] = []

        async def emergency_stop(arm: ArmId) -> None:
            assert coordinator.devices.arms[arm].status().speed_mm_s > 1.0
            stopped.append(rig.clock.now())
            await coordinator.commands.put(Command(CommandKind.EMERGENCY_STOP, source="test"))

        await mid_pick(rig, emergency_stop)
        await asyncio.wait_for(run, END_TIMEOUT_S)
        (stopped_at,) = stopped

        assert coordinator.tracker.run_state is RunState.ESTOPPED
        assert "emergency stop by test" in coordinator.tracker.message
        ended_at = rig.clock.now()
        # Watch a while longer: every axis stood still within the bound and stays still.
        await rig.clock.sleep(HALT_BOUND_S + 2.0)
        still = watch.positions_since(stopped_at + HALT_BOUND_S)
        assert len(still) > 100, "too few samples after the stop"
        assert len({tuple(sorted(p.items())) for p in still}) == 1, "an axis moved after the stop"
        assert ended_at - stopped_at < END_BOUND_S
        before = arm_positions(rig)
        station = rig.extras["robot"].station
        lift_mm, pose = station.position_mm, rig.platform.pose()
        await rig.clock.sleep(2.0)
        assert arm_positions(rig) == before
        assert station.position_mm == lift_mm and rig.platform.pose() == pose
        for arm in coordinator.devices.arms.values():
            assert arm.status().speed_mm_s == 0.0
        run_id = coordinator.run_id
        assert run_id is not None
    assert_every_attempt_recorded(db, run_id, watch)
    (row,) = db_rows(db, "SELECT status, stop_reason, ended_utc FROM runs")
    assert row["status"] == "stopped" and row["ended_utc"] is not None
    assert "emergency stop" in row["stop_reason"]
    # The area being harvested is closed as aborted, never left "started".
    areas = db_rows(db, "SELECT status FROM image_areas ORDER BY seq")
    assert areas and areas[-1]["status"] == "aborted"
    assert "started" not in {a["status"] for a in areas}


async def test_moves_failed_by_the_emergency_stop_read_as_the_stop_not_as_a_fault(tmp_path):
    """The base takes a while to stop, so the quick stop's failed moves end the run before the
    stop cancels it: the run still ends ESTOPPED with the stop's reason."""
    config = sim_config()
    farm = row_farm(config, 2400.0, 5)
    db = tmp_path / "estop.sqlite"
    async with live_run(config, farm, db, wire=False) as (rig, _watch, run):
        coordinator = rig.coordinator
        platform = coordinator.devices.platform
        assert platform is not None
        halt = platform.stop

        async def slow_stop() -> None:
            await rig.clock.sleep(0.5)
            await halt()

        platform.stop = slow_stop  # type: ignore[method-assign]

        async def emergency_stop(arm: ArmId) -> None:
            await coordinator.commands.put(Command(CommandKind.EMERGENCY_STOP, source="test"))

        await mid_pick(rig, emergency_stop)
        await asyncio.wait_for(run, END_TIMEOUT_S)
        assert coordinator.tracker.run_state is RunState.ESTOPPED, coordinator.tracker.message
        assert coordinator.tracker.message == "emergency stop by test"
    (row,) = db_rows(db, "SELECT status, stop_reason FROM runs")
    assert (row["status"], row["stop_reason"]) == ("stopped", "emergency stop by test")
