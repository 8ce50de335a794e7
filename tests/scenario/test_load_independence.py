"""The simulated world does not depend on how busy the machine is (DESIGN.md section 7, issue 16).

The same seeded wire run (the real CiA 402 driver against the drive emulators on the virtual CAN
bus, the real serial driver against the gripper firmware on a pty), once as it comes and once on a
machine made slow on purpose: the event loop blocked now and then inside the drive emulators'
physics tick, every byte the gripper firmware sends held back in real time before it reaches the
pty, and perception slowed in its worker thread. On the old ScaledClock each of these made events
late in simulated time (a heartbeat, an IR sample, a move's end); on the simulation's VirtualClock
simulated time waits, so both runs record the same attempts with the same simulated times and log
the same events at the same simulated instants. Each run ends after its first attempts (homing,
punnets, the drive to the area, perception and the first picks with their IR scans are in it),
to keep the test short.
"""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import pytest
from scenario_kit import db_rows, run_to_end, type_farm, wire_config

from harvestbot.app import SimOptions, simulated_robot
from harvestbot.control.area import AttemptReport, HarvestSettings
from harvestbot.core.clock import achieved_speed
from harvestbot.sim.can_emulator.hardware import EmulatedCanHardware
from harvestbot.sim.gripper_fw import PtyLink
from harvestbot.state import RunState
from harvestbot.vision.pipeline import Perception

#: The loop is blocked for STALL_S real seconds on every STALL_EVERY-th emulator tick (50 Hz
#: simulated): the emulators fall behind the controller by many of its 40 Hz status cycles.
STALL_EVERY = 40
STALL_S = 0.02
#: Real seconds each chunk of gripper bytes is held before it is written to the pty.
PTY_HOLD_S = 0.002
#: Real seconds perception is slowed by in its worker thread.
PERCEPTION_EXTRA_S = 0.1
#: Each run stops once this many attempts have been reported.
ATTEMPTS = 2


def _slow_machine(monkeypatch: pytest.MonkeyPatch) -> None:
    tick = EmulatedCanHardware.tick
    ticks = 0

    def stalling_tick(self: EmulatedCanHardware, now: float) -> None:
        nonlocal ticks
        ticks += 1
        if ticks % STALL_EVERY == 0:
            time.sleep(STALL_S)  # the loop blocked: CPU-bound work elsewhere in the process
        tick(self, now)

    flush = PtyLink._flush

    def held_flush(self: PtyLink) -> None:
        asyncio.get_running_loop().call_later(PTY_HOLD_S, flush, self)

    process = Perception.process

    def slow_process(self: Perception, *args: object, **kwargs: object) -> object:
        time.sleep(PERCEPTION_EXTRA_S)
        return process(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(EmulatedCanHardware, "tick", stalling_tick)
    monkeypatch.setattr(PtyLink, "_flush", held_flush)
    monkeypatch.setattr(Perception, "process", slow_process)


async def _wire_run(db: Path) -> tuple[list[tuple[object, ...]], list[tuple[object, ...]], float]:
    """One seeded wire run of a type-A cluster: its attempts, its events and its speed."""
    config = wire_config()
    options = SimOptions(
        seed=1, speed=None, wire=True, db_path=str(db), settings=HarvestSettings(arms=2)
    )
    async with simulated_robot(config, type_farm(config, "A", 1), options) as rig:
        coordinator = rig.coordinator
        sink, reports = coordinator.area.sink, []

        async def stop_after_a_few(report: AttemptReport) -> None:
            await sink(report)
            reports.append(report)
            if len(reports) == ATTEMPTS:
                coordinator.request_shutdown("the test has seen enough")

        coordinator.area.sink = stop_after_a_few
        await run_to_end(rig)
        assert coordinator.tracker.run_state is RunState.STOPPED, coordinator.tracker.message
        events = [(e.time_s, e.source, e.message) for e in rig.events.recent(1000)]
        speed = achieved_speed(rig.clock)
        assert speed is not None
    attempts = [
        tuple(r)
        for r in db_rows(
            db,
            "SELECT arm, target_key, attempt, outcome, failure_cause, berry_id, started_s, "
            "ended_s FROM pick_attempts ORDER BY attempt_id",
        )
    ]
    return attempts, events, speed


async def test_a_slow_machine_changes_nothing_in_the_simulated_world(tmp_path, monkeypatch):
    attempts, events, speed = await _wire_run(tmp_path / "as_it_comes.sqlite")
    _slow_machine(monkeypatch)
    slow_attempts, slow_events, slow_speed = await _wire_run(tmp_path / "slowed.sqlite")
    assert len(attempts) >= ATTEMPTS
    assert slow_attempts == attempts
    assert slow_events == events
    assert slow_speed < speed  # the machine was slower, and the clock says so
