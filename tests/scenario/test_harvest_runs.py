"""Whole runs of the simulated robot with direct devices on a VirtualClock: two arms and one arm
harvest a short row, every attempt is recorded as the coordinator reported it, and the arms never
come closer than the safety distance."""

from __future__ import annotations

from scenario_kit import (
    assert_every_attempt_recorded,
    assert_no_rail_violation,
    completed_run,
    db_rows,
    row_farm,
    sim_config,
)

from harvestbot.core.types import ArmId
from harvestbot.records import HarvestStore, summarise

#: A 2.4 m row segment (two image areas) with enough ripe berries for both arms to work side by
#: side (seed 5: eight ripe berries, some failures and second attempts).
ROW_MM, ROW_SEED = 2400.0, 5


def _image_stops(rig) -> int:
    return sum(1 for s in rig.coordinator.tour.segments() if s.stop is not None)


async def test_two_arm_run_completes_with_every_attempt_recorded_and_rail_kept(tmp_path):
    config = sim_config()
    farm = row_farm(config, ROW_MM, ROW_SEED)
    db = tmp_path / "two.sqlite"
    async with completed_run(config, farm, db, arms=2) as (rig, watch, run_id):
        coordinator = rig.coordinator
        stops = _image_stops(rig)
        assert_no_rail_violation(rig, watch)
        # Both arms worked, concurrently sharing the rail.
        arms_used = {r.result.arm for r in watch.reports}
        assert arms_used == {ArmId.ARM1, ArmId.ARM2}
    assert_every_attempt_recorded(db, run_id, watch)
    assert len(watch.reports) >= farm.ripe_berries() // 2
    (run,) = db_rows(db, "SELECT * FROM runs")
    assert run["status"] == "completed" and run["arms"] == 2
    areas = db_rows(db, "SELECT seq, status FROM image_areas ORDER BY seq")
    assert [a["seq"] for a in areas] == list(range(stops))
    assert {a["status"] for a in areas} == {"done"}
    # No target got more than two attempts; a second attempt only after a failed first one, or
    # at a berry the second frame showed for the first time (its key says so).
    firsts = {(r.result.target_id): r.outcome.value for r in watch.reports if r.result.attempt == 1}
    for r in watch.reports:
        if r.result.attempt == 2:
            first_seen_late = "-again-" in r.result.target_id
            assert first_seen_late != (r.result.target_id in firsts)
            assert first_seen_late or firsts[r.result.target_id] == "failed"
    keys = [(r.result.target_id, r.result.attempt) for r in watch.reports]
    assert len(keys) == len(set(keys))
    store = HarvestStore(db)
    try:
        summary = summarise(store, run_id)
    finally:
        store.close()
    assert summary["picked"] == coordinator.tracker.counters().picked
    assert summary["attempts"] == len(watch.reports)
    assert summary["picked"] > 0


async def test_one_arm_run_leaves_the_second_arm_parked(tmp_path):
    config = sim_config()
    farm = row_farm(config, ROW_MM, ROW_SEED)
    db = tmp_path / "one.sqlite"
    async with completed_run(config, farm, db, arms=1) as (rig, watch, run_id):
        assert_no_rail_violation(rig, watch)
    assert watch.reports
    assert {r.result.arm for r in watch.reports} == {ArmId.ARM1}
    # After homing, arm 2 never moves: from the first attempt's start to the end of the run.
    first_start = min(r.result.started_s for r in watch.reports)
    arm2 = {p[ArmId.ARM2] for p in watch.positions_since(first_start)}
    assert len(arm2) == 1
    assert_every_attempt_recorded(db, run_id, watch)
    (run,) = db_rows(db, "SELECT * FROM runs")
    assert run["status"] == "completed" and run["arms"] == 1
    punnets = db_rows(db, "SELECT arm FROM punnets")
    assert {p["arm"] for p in punnets} == {1}
