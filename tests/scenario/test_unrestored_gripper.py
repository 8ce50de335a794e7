"""A gripper that cannot be restored after a firmware reset (the serial driver's
``ResetNotRestored``: the request was not sent) fails the attempt it interrupts, not the run; a
second such attempt in a row on the same arm means the gripper is not coming back and ends the
run faulted. Direct devices on a VirtualClock, the driver's error injected at the cut."""

from __future__ import annotations

import asyncio

import pytest
from scenario_kit import RUN_TIMEOUT_S, db_rows, rig_with_watch, row_farm, running, sim_config

from harvestbot.core.errors import ResetNotRestored
from harvestbot.core.types import ArmId, FailureCause, PickOutcome
from harvestbot.state import RunState

REASON = "firmware reset during CUT: could not restore the gripper (injected)"


def _unrestorable_cuts(rig, arm: ArmId, times: int) -> list[str]:
    """The arm's next ``times`` cuts fail as the driver fails an unrestored request; returns
    the targets they failed on."""
    worker = rig.coordinator.workers[arm]
    gripper = worker.gripper
    original_cut = gripper.cut
    failed: list[str] = []

    async def cut() -> bool:
        if len(failed) < times:
            failed.append(worker.current_target or "?")
            raise ResetNotRestored(f"gripper{int(arm)}", REASON)
        return await original_cut()

    gripper.cut = cut  # type: ignore[method-assign]
    return failed


@pytest.mark.parametrize("times", [1, 2])
async def test_an_unrestored_gripper_fails_the_attempt_and_twice_running_the_run(tmp_path, times):
    config = sim_config()
    db = tmp_path / "unrestored.sqlite"
    async with (
        rig_with_watch(config, row_farm(config, 2400.0, 3), wire=False, db=db, arms=1) as (
            rig,
            watch,
        ),
        running(rig) as run,
    ):
        failed = _unrestorable_cuts(rig, ArmId.ARM1, times)
        await asyncio.wait_for(run, RUN_TIMEOUT_S)
        tracker = rig.coordinator.tracker
    assert len(failed) == times
    first = next(r for r in watch.reports if r.target.target_id == failed[0])
    assert first.outcome is PickOutcome.FAILED and first.cause is FailureCause.DEVICE_FAULT
    assert REASON in first.result.reason
    rows = db_rows(db, "SELECT outcome, failure_cause, detail FROM pick_attempts")
    unrestored = [r for r in rows if REASON in (r["detail"] or "")]
    assert len(unrestored) == times and {r["failure_cause"] for r in unrestored} == {"device_fault"}
    if times == 1:  # the run went on past the failed attempt to the end of the row
        assert tracker.run_state is RunState.COMPLETED, tracker.message
        assert len(rows) > 1 and any(r["outcome"] == "picked" for r in rows)
    else:
        assert tracker.run_state is RunState.FAULTED
        assert REASON in tracker.message
