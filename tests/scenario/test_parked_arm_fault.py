"""A fault on an arm that is not moving ends the run at once: in one-arm mode arm 2 stays parked;
a stall fault on its y axis while arm 1 harvests stops the run FAULTED naming arm2.y within one
40 Hz status period (simulated), arm 1 halted, not at arm 2's next move (the final park)."""

from __future__ import annotations

import asyncio

from scenario_kit import RUN_TIMEOUT_S, rig_with_watch, running, sim_config, type_farm

from harvestbot.core.types import ArmId
from harvestbot.navigation.tour import ImageStop
from harvestbot.state import RunState

#: One status period of the direct arms (40 Hz) plus the reaction's own scheduling.
WITHIN_S = 0.05


async def test_a_fault_on_the_parked_arm_stops_the_run_at_once(tmp_path):
    config = sim_config()
    db = tmp_path / "parked.sqlite"
    async with (
        rig_with_watch(config, type_farm(config, "A", 1), wire=False, db=db, arms=1) as (rig, _w),
        running(rig) as run,
    ):
        parked = rig.coordinator.devices.arms[ArmId.ARM2]
        tripped: list[float] = []

        async def trip(_stop: ImageStop) -> None:
            tripped.append(rig.clock.now())
            parked.trip("y", "motor blocked (injected)")

        rig.coordinator.options.hooks.append(trip)
        faulted_at: list[float] = []

        def watch_state(event) -> None:
            if event.source == "arm2" and event.level.value == "error" and not faulted_at:
                faulted_at.append(rig.clock.now())

        rig.events.add_listener(watch_state)
        await asyncio.wait_for(run, RUN_TIMEOUT_S)
        tracker = rig.coordinator.tracker
        arm1 = rig.coordinator.devices.arms[ArmId.ARM1].status()
    assert tripped and faulted_at
    assert tracker.run_state is RunState.FAULTED
    assert tracker.message == "arm2.y: motor blocked (injected)"
    assert faulted_at[0] - tripped[0] <= WITHIN_S
    assert arm1.speed_mm_s == 0.0
