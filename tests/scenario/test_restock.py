"""Punnets that run out are normal: the robot waits for a restock (the simulated farm hand's, or
the operator's "Station restocked") instead of faulting, and finishes the harvest."""

from __future__ import annotations

import asyncio

from scenario_kit import (
    RUN_TIMEOUT_S,
    db_rows,
    rig_with_watch,
    row_farm,
    run_to_end,
    sim_config,
)

from harvestbot.config import RobotConfig
from harvestbot.state import Command, CommandKind, RunState

#: Two image areas with enough ripe berries for both arms (the scenario tests' usual row).
ROW_MM, ROW_SEED = 2400.0, 5


def _config(capacity: int, *, return_to_restock: bool = True) -> RobotConfig:
    config = sim_config()
    station = config.punnet_station.model_copy(
        update={"capacity_punnets": capacity, "return_to_restock": return_to_restock}
    )
    return config.model_copy(update={"punnet_station": station})


async def test_an_empty_station_is_restocked_by_the_farm_hand_and_the_run_completes(tmp_path):
    config = _config(1, return_to_restock=False)
    farm = row_farm(config, ROW_MM, ROW_SEED)
    db = tmp_path / "stock.sqlite"
    async with rig_with_watch(config, farm, wire=False, db=db, arms=2) as (rig, _watch):
        await run_to_end(rig)
        tracker = rig.coordinator.tracker
        assert tracker.run_state is RunState.COMPLETED, tracker.message
        messages = [e.message for e in rig.events.recent(500)]
        # Arm 2 found the station empty, said so and waited; nobody blamed its gripper.
        assert "no empty punnet left for arm2: waiting for a restock" in messages
        assert any(m.startswith("restocked by the farm hand") for m in messages)
        assert not [m for m in messages if "not attached" in m]
    (row,) = db_rows(db, "SELECT status FROM runs")
    assert row["status"] == "completed"
    assert sorted(p["arm"] for p in db_rows(db, "SELECT arm FROM punnets")) == [1, 2]


async def test_without_a_farm_hand_the_run_waits_until_the_operator_restocks(tmp_path):
    config = _config(1, return_to_restock=False)
    farm = row_farm(config, ROW_MM, ROW_SEED)
    db = tmp_path / "stock.sqlite"
    async with rig_with_watch(config, farm, wire=False, db=db, arms=2, restock_delay_s=None) as (
        rig,
        _watch,
    ):
        coordinator = rig.coordinator
        run = asyncio.create_task(coordinator.run())
        for _ in range(2000):
            if coordinator.tracker.run_state is RunState.WAITING:
                break
            await rig.clock.sleep(0.5)
        assert coordinator.tracker.run_state is RunState.WAITING
        assert "restock the punnet station" in coordinator.tracker.message
        waited_from = rig.clock.now()
        await rig.clock.sleep(600.0)  # nobody comes: it still waits, nothing faults
        assert coordinator.tracker.run_state is RunState.WAITING
        coordinator.submit(Command(CommandKind.RESTOCK, source="console:operator"))
        await asyncio.wait_for(run, RUN_TIMEOUT_S)
        assert coordinator.tracker.run_state is RunState.COMPLETED, coordinator.tracker.message
        assert rig.clock.now() - waited_from > 600.0
        assert rig.world.station_empty == config.punnet_station.capacity_punnets - 1


async def test_a_low_station_sends_the_base_back_to_restock_before_the_next_area(tmp_path):
    config = _config(2)
    farm = row_farm(config, ROW_MM, ROW_SEED)
    db = tmp_path / "stock.sqlite"
    async with rig_with_watch(config, farm, wire=False, db=db, arms=2) as (rig, _watch):
        await run_to_end(rig)
        assert rig.coordinator.tracker.run_state is RunState.COMPLETED
        messages = [e.message for e in rig.events.recent(500)]
    # Both punnets taken at the start left none for a swap: back to the station first.
    assert any("0 empty punnet(s) left: back to station to restock" in m for m in messages)
    assert db_rows(db, "SELECT status FROM runs")[0]["status"] == "completed"
