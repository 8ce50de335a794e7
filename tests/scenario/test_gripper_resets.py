"""A gripper firmware reset at each phase of a pick (approach, search, scan, cut, retreat), on the
wire path (the real serial driver against the firmware emulator on a pty): every attempt either
picks its berry with the fingers closed at the cut (the world's record of every cut) or fails
with the reset as its cause; the resets are incidents in the EventLog and the records."""

from __future__ import annotations

import asyncio

import pytest
from fault_kit import loaded_machine_config
from scenario_kit import RUN_TIMEOUT_S, db_rows, rig_with_watch, row_farm, running

from harvestbot.core.types import ArmId, PickOutcome
from harvestbot.state import Command, CommandKind, RunState

#: One phase per attempt, in this order (the activity names of ``control.picker``).
PHASES = ("approach", "search", "scan", "cut", "retreat")
APPROACH = {"approach", "push", "offset"}
#: Real seconds after the CUT request went out before the reset (the cutter is closing).
CUT_RESET_DELAY_S = 0.01


async def _inject(rig, arm: ArmId, fired: list[tuple[str, str]]) -> None:
    """Reset the arm's gripper firmware once per attempt, at the next phase of PHASES."""
    worker = rig.coordinator.workers[arm]
    firmware = rig.extras["links"][arm].firmware
    gripper = worker.gripper
    original_cut = gripper.cut

    async def cut() -> bool:
        task = asyncio.ensure_future(original_cut())
        target = worker.current_target or "?"
        if len(fired) < len(PHASES) and PHASES[len(fired)] == "cut" and target not in done_targets:
            await asyncio.sleep(CUT_RESET_DELAY_S)
            fired.append(("cut", target))
            firmware.reset()
        return await task

    gripper.cut = cut  # type: ignore[method-assign]
    done_targets: set[str] = set()
    while len(fired) < len(PHASES):
        phase = PHASES[len(fired)]
        target = worker.current_target
        activity = worker.activity
        hit = activity in APPROACH if phase == "approach" else activity == phase
        if phase != "cut" and hit and target is not None and target not in done_targets:
            moving = worker.arm.status().speed_mm_s > 1.0
            if moving or phase in ("search", "scan"):
                fired.append((phase, target))
                done_targets.add(target)
                firmware.reset()
        await asyncio.sleep(0.001)


@pytest.mark.timeout(200)  # a whole wire run on a shared 2-core machine: 25-40 s, more loaded
async def test_a_firmware_reset_at_each_phase_of_a_pick(tmp_path):
    db = tmp_path / "resets.sqlite"
    config = loaded_machine_config()
    farm = row_farm(config, 2400.0, 3)
    fired: list[tuple[str, str]] = []
    async with (
        rig_with_watch(config, farm, wire=True, db=db, arms=1) as (rig, watch),
        running(rig) as run,
    ):
        await asyncio.wait_for(_inject(rig, ArmId.ARM1, fired), RUN_TIMEOUT_S * 3)
        # The last reset's attempt reported: enough; stop the run (the rest is other tests').
        last = fired[-1][1]
        for _ in range(int(RUN_TIMEOUT_S / 0.01)):
            if run.done() or any(r.target.target_id == last for r in watch.reports):
                break
            await asyncio.sleep(0.01)
        rig.coordinator.commands.put_nowait(Command(CommandKind.STOP, source="test"))
        await asyncio.wait_for(run, RUN_TIMEOUT_S)
        coordinator = rig.coordinator
        tracker = coordinator.tracker
        world = rig.world
        gripper = coordinator.devices.grippers[ArmId.ARM1]
        events = [e.message for e in rig.events.recent(500)]
        run_id = coordinator.run_id
    attempts = [(r.target.target_id, r.outcome.value, r.result.reason) for r in watch.reports]
    assert [p for p, _ in fired] == list(PHASES), f"phases reached: {fired}; {attempts}"
    # Every cut of the arm happened with the fingers closed: nothing cut loose and dropped.
    assert world.cuts and not [c for c in world.cuts if c.fingers_open]
    by_target = {}
    for r in watch.reports:
        by_target.setdefault(r.target.target_id, []).append(r)
    for phase, target in fired:
        reports = by_target.get(target, [])
        assert reports, f"no attempt reported for {target} (reset during {phase})"
        r = reports[0]
        reset_caused = "firmware reset" in r.result.reason
        assert r.outcome is PickOutcome.PICKED or reset_caused or r.cause is not None, (
            phase,
            r,
        )
        if r.outcome is PickOutcome.PICKED:
            assert r.result.cut_verified
    assert gripper.stats.resets_seen == len(PHASES)
    assert gripper.restores >= 1  # the reset during the CUT: fingers closed again, verified
    # The run went on (a restored gripper is not a fault) and every reset is an incident.
    assert tracker.run_state is RunState.STOPPED, tracker.message
    assert any("firmware reset" in m for m in events)
    rows = db_rows(
        db,
        "SELECT device, kind, recovered, count FROM device_incidents WHERE run_id = ?",
        (run_id,),
    )
    resets = [r for r in rows if (r["device"], r["kind"]) == ("gripper1", "firmware_reset")]
    assert resets and sum(r["count"] for r in resets) == len(PHASES)
    assert all(r["recovered"] == 1 for r in resets)
