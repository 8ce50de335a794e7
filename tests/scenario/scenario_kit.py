"""Shared helpers of the scenario tests: small farms, a rig with a status sampler and a report
recorder, and the checks every scenario makes on the records (a uniquely named module, not a
conftest, so it can be imported beside other test folders' helpers)."""

from __future__ import annotations

import asyncio
import contextlib
import sqlite3
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path

from harvestbot.app import RESTOCK_DELAY_S, SimOptions, SimRig, simulated_robot
from harvestbot.config import RobotConfig, load_config
from harvestbot.control.area import AttemptReport, HarvestSettings
from harvestbot.control.picker import ArmWorker
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId
from harvestbot.sim.farm import SimFarm, scene_farm
from harvestbot.sim.scenegen import generate_row, generate_type_scene
from harvestbot.state import RunState

ROOT = Path(__file__).resolve().parents[2]

#: Simulated period at which ``during_move`` looks for the arm's speed once its move began.
MOVE_POLL_S = 0.002
#: Simulated period of the arm-status sampler (the arms publish at 40 Hz; sample finer).
SAMPLE_PERIOD_S = 0.01
#: Real seconds a whole scenario may take before the test gives up (a hang is a failure).
RUN_TIMEOUT_S = 40.0
#: Speed-up of the wire scenarios: the emulators keep up on a loaded 2-core machine. At 20x they
#: fell behind on a slower draw of this machine type (homing not done within its 18 s on the
#: clock, 2 s real); 10x is also the speed of ``make run``.
WIRE_SPEED = 10.0
#: Heartbeat consumer timeout (real s) for the wire scenarios: the default 0.5 s trips on a loop
#: stall of a shared, overloaded test machine; these tests are about other faults.
WIRE_HEARTBEAT_TIMEOUT_S = 3.0
#: Real seconds to wait for an arm to be mid-pick (homing and punnets take ~60 s simulated, ~6 s
#: real at 10x on the wire path; a loaded machine renders and perceives slowly).
MID_PICK_TIMEOUT_S = 30.0
#: The moves of a pick's fast approach (``mid_pick`` strikes while the arm travels under the
#: berry).
APPROACH = {"approach", "push", "offset"}


def sim_config() -> RobotConfig:
    """The default (simulation) robot config."""
    return load_config(None)


def wire_config() -> RobotConfig:
    """The config for wire scenarios: a heartbeat timeout tolerant of a loaded test machine."""
    cfg = sim_config()
    can = cfg.can.model_copy(update={"heartbeat_timeout_s": WIRE_HEARTBEAT_TIMEOUT_S})
    return cfg.model_copy(update={"can": can})


def row_farm(config: RobotConfig, length_mm: float, seed: int) -> SimFarm:
    """A one-row tunnel holding a generated row segment (1200 mm per image area)."""
    return scene_farm(generate_row(length_mm, seed), config)


def type_farm(config: RobotConfig, growth: str, seed: int) -> SimFarm:
    """A one-row tunnel holding one image area with one cluster of a growth type."""
    return scene_farm(generate_type_scene(growth, seed), config)


@dataclass
class Watch:
    """What the scenario saw while the run went on."""

    reports: list[AttemptReport] = field(default_factory=list)
    gaps_mm: list[float] = field(default_factory=list)
    positions: list[dict[ArmId, tuple[float, float, float]]] = field(default_factory=list)
    times_s: list[float] = field(default_factory=list)

    def positions_since(self, t_s: float) -> list[dict[ArmId, tuple[float, float, float]]]:
        """The sampled positions from clock time ``t_s`` on."""
        return [p for t, p in zip(self.times_s, self.positions, strict=True) if t >= t_s]

    @property
    def min_gap_mm(self) -> float:
        """Smallest sampled x distance between the carriages."""
        return min(self.gaps_mm)


@contextlib.asynccontextmanager
async def rig_with_watch(
    config: RobotConfig,
    farm: SimFarm,
    *,
    wire: bool,
    db: Path,
    arms: int = 2,
    speed: float | None = None,
    max_areas: int | None = None,
    autostart: bool = True,
    restock_delay_s: float | None = RESTOCK_DELAY_S,
) -> AsyncIterator[tuple[SimRig, Watch]]:
    """A simulated robot whose attempt reports are recorded and arm statuses sampled.

    Direct devices run on a VirtualClock unless ``speed`` is given; the wire path runs at
    ``speed`` (default ``WIRE_SPEED``) times real time at most (the paced VirtualClock)."""
    if wire and speed is None:
        speed = WIRE_SPEED
    options = SimOptions(
        seed=1,
        speed=speed,
        wire=wire,
        db_path=str(db),
        autostart=autostart,
        settings=HarvestSettings(arms=arms),
        max_areas=max_areas,
        restock_delay_s=restock_delay_s,
    )
    async with simulated_robot(config, farm, options) as rig:
        watch = Watch()
        sink = rig.coordinator.area.sink

        async def recording_sink(report: AttemptReport) -> None:
            watch.reports.append(report)
            await sink(report)

        rig.coordinator.area.sink = recording_sink
        sampler = asyncio.create_task(_sample(rig, watch), name="scenario-sampler")
        try:
            yield rig, watch
        finally:
            sampler.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await sampler


async def _sample(rig: SimRig, watch: Watch) -> None:
    while True:
        pos = arm_positions(rig)
        watch.positions.append(pos)
        watch.times_s.append(rig.clock.now())
        if ArmId.ARM1 in pos and ArmId.ARM2 in pos:
            watch.gaps_mm.append(pos[ArmId.ARM2][0] - pos[ArmId.ARM1][0])
        await rig.clock.sleep(SAMPLE_PERIOD_S)


async def run_to_end(rig: SimRig, timeout_s: float = RUN_TIMEOUT_S) -> None:
    """Run the coordinator until the harvest ends (a hang fails the test)."""
    await asyncio.wait_for(rig.coordinator.run(), timeout_s)


@contextlib.asynccontextmanager
async def completed_run(
    config: RobotConfig, farm: SimFarm, db: Path, *, arms: int
) -> AsyncIterator[tuple[SimRig, Watch, int]]:
    """A whole run with direct devices, run to its end, which must be COMPLETED: the rig (still
    open), what was watched, and the run's id in the records ``db``."""
    async with rig_with_watch(config, farm, wire=False, db=db, arms=arms) as (rig, watch):
        await run_to_end(rig)
        coordinator = rig.coordinator
        assert coordinator.tracker.run_state is RunState.COMPLETED, coordinator.tracker.message
        run_id = coordinator.run_id
        assert run_id is not None
        yield rig, watch, run_id


def db_rows(db: Path, sql: str, params: tuple[object, ...] = ()) -> list[sqlite3.Row]:
    """Rows of a query on a records database, from a connection of its own."""
    con = sqlite3.connect(db)
    con.row_factory = sqlite3.Row
    try:
        return list(con.execute(sql, params).fetchall())
    finally:
        con.close()


def attempt_keys(db: Path, run_id: int) -> list[tuple[object, ...]]:
    """Every recorded attempt of a run as comparable tuples, in order."""
    return [
        (r["arm"], r["target_key"], r["attempt"], r["outcome"], r["failure_cause"], r["berry_id"])
        for r in db_rows(
            db,
            "SELECT arm, target_key, attempt, outcome, failure_cause, berry_id "
            "FROM pick_attempts WHERE run_id = ? ORDER BY attempt_id",
            (run_id,),
        )
    ]


def report_keys(reports: list[AttemptReport]) -> list[tuple[object, ...]]:
    """The coordinator's attempt reports in the records' shape."""
    return [
        (
            int(r.result.arm),
            r.result.target_id,
            r.result.attempt,
            r.outcome.value,
            r.cause.value if r.cause else None,
            r.berry_id,
        )
        for r in reports
    ]


def assert_every_attempt_recorded(db: Path, run_id: int, watch: Watch) -> None:
    """The records hold exactly the attempts the coordinator reported, in the same order."""
    assert attempt_keys(db, run_id) == report_keys(watch.reports)


def assert_no_rail_violation(rig: SimRig, watch: Watch) -> None:
    """The arms were never closer than the safety distance and the live guard never tripped."""
    safety = rig.config.rail.safety_distance_mm
    if watch.gaps_mm:
        assert watch.min_gap_mm >= safety, f"arms {watch.min_gap_mm:.0f} mm apart"
    assert not [e for e in rig.events.recent(500) if e.source == "rail"]
    assert not any("rail:" in e.message for e in rig.events.recent(500))


def arm_positions(rig: SimRig) -> dict[ArmId, tuple[float, float, float]]:
    """Every arm's position from its latest status."""
    return {a: arm.status().position.as_tuple() for a, arm in rig.coordinator.devices.arms.items()}


@contextlib.asynccontextmanager
async def running(rig: SimRig) -> AsyncIterator[asyncio.Task[None]]:
    """The coordinator's session as a task; cancelled (never leaked) if the test fails first."""
    task = asyncio.create_task(rig.coordinator.run(), name="scenario-run")
    try:
        yield task
    finally:
        if not task.done():
            task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


@contextlib.asynccontextmanager
async def live_run(
    config: RobotConfig, farm: SimFarm, db: Path, *, wire: bool
) -> AsyncIterator[tuple[SimRig, Watch, asyncio.Task[None]]]:
    """A rig with its watch (``rig_with_watch``) and its session running as a task
    (``running``), for a test that acts during the run (``mid_pick``) and then awaits its end."""
    async with (
        rig_with_watch(config, farm, wire=wire, db=db) as (rig, watch),
        running(rig) as run,
    ):
        yield rig, watch, run


async def mid_pick(rig: SimRig, action: Callable[[ArmId], Awaitable[object]]) -> ArmId:
    """Run ``action(arm)`` while an arm is in a pick's fast approach (``during_move`` of
    ``APPROACH``, waiting up to ``MID_PICK_TIMEOUT_S``); returns that arm."""
    return await during_move(rig, APPROACH, action, MID_PICK_TIMEOUT_S)


async def during_move(
    rig: SimRig,
    activities: set[str],
    action: Callable[[ArmId], Awaitable[object]],
    timeout_s: float,
) -> ArmId:
    """Run ``action(arm)`` while an arm is moving in one of ``activities`` (the first such move of
    either arm that the status shows in motion); waits at most ``timeout_s`` real seconds for it
    and returns that arm.

    The action runs from inside the worker's move, so a loaded machine cannot make the test miss
    a short move by polling too late; either arm will do, as which arm picks first depends on
    the perceived targets.
    """
    coordinator = rig.coordinator
    fired: list[ArmId] = []
    moves: list[str] = []

    def wrap(worker: ArmWorker) -> None:
        original = worker._move

        async def move(to: Vec3, speed_mm_s: float, activity: str) -> None:
            if fired or activity not in activities:
                await original(to, speed_mm_s, activity)
                return
            moves.append(f"{worker.label} {activity}")
            task = asyncio.ensure_future(original(to, speed_mm_s, activity))
            while not task.done() and worker.arm.status().speed_mm_s <= 1.0:
                await rig.clock.sleep(MOVE_POLL_S)
            if not task.done() and not fired:
                fired.append(worker.arm_id)
                await action(worker.arm_id)
            await task

        worker._move = move  # type: ignore[method-assign]

    for worker in coordinator.workers.values():
        wrap(worker)

    async def wait() -> None:
        while not fired:
            if coordinator.finished.is_set():
                tracker = coordinator.tracker
                raise AssertionError(
                    f"the run ended ({tracker.run_state.value}: {tracker.message}) before an arm "
                    f"was seen moving in {sorted(activities)}; moves: {moves}"
                )
            await asyncio.sleep(0.005)

    try:
        await asyncio.wait_for(wait(), timeout_s)
    except TimeoutError:
        tracker = coordinator.tracker
        raise AssertionError(
            f"no arm moved in {sorted(activities)} within {timeout_s} s real; the run is "
            f"{tracker.run_state.value} ({tracker.message}); moves: {moves}"
        ) from None
    return fired[0]
