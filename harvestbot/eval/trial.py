"""One trial: a fresh simulated robot (direct devices, VirtualClock) harvesting one scene, and its
outcome reduced to plain data (picklable for worker processes, JSON-ready for the report).

Per target of a growth-type scene the protocol keeps at most two attempts (section 11.2):
- the attempts at a target are the controller's attempts the referee assigns to that berry,
  in the order they started, while the berry still hung on the plant (an attempt started after the
  berry was already severed, e.g. at a second detection of the same berry, is not an attempt at
  it); the first two count;
- a target never detected gets two failures ``not_detected`` (as the paper counts Table 3); when
  the detection of its touching ripe partner covered it too (one blob for two fruits), the first
  failure is ``touching_pair_not_segmented`` instead (Table 3 B(2));
- a second attempt the controller could not make because the berry was not found again in the new
  frame is ``not_detected`` (the camera's failure, whatever the berry's motion);
- a target severed by a failed attempt (an unripe berry swallowed with it) gets no second attempt:
  it is unpicked, with that attempt's cause.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import socket
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from harvestbot.app import SimOptions, simulated_robot
from harvestbot.config.models import RobotConfig
from harvestbot.control.area import AttemptReport
from harvestbot.core.types import FailureCause, PickOutcome
from harvestbot.eval.configs import CONFIGS, EvalConfig
from harvestbot.eval.protocol import TrialSpec, scene_for
from harvestbot.sim.farm import scene_farm
from harvestbot.sim.referee import merged_pair
from harvestbot.sim.scene import BerrySpec, Scene
from harvestbot.sim.world import CutRecord

#: A trial whose simulated time passes this is stopped as hung (s; a type scene takes ~60 s,
#: an 8-berry test area ~150 s, of which ~25 s are driving and punnets).
TRIAL_SIM_LIMIT_S = 1800.0
#: A trial whose real time passes this is stopped (s; one trial takes about 1 s of CPU).
TRIAL_WALL_LIMIT_S = 240.0


@dataclass(frozen=True, slots=True)
class Attempt:
    """One counted attempt at a target."""

    attempt: int
    outcome: str
    cause: str | None
    duration_s: float
    arm: int


@dataclass(frozen=True, slots=True)
class TargetResult:
    """One target berry of a growth-type scene and its (at most two) attempts.

    ``dx_mm`` is the berry's offset along the row from its plant's crown, ``dz_mm`` its height
    relative to the gutter's top (negative: below), for the plot of where failures happen.
    """

    berry_id: str
    diameter_mm: float
    dx_mm: float
    dz_mm: float
    attempts: tuple[Attempt, ...]

    @property
    def first_ok(self) -> bool:
        """Picked on the first attempt."""
        return bool(self.attempts) and self.attempts[0].outcome == PickOutcome.PICKED.value

    @property
    def two_ok(self) -> bool:
        """Picked within two attempts."""
        return any(a.outcome == PickOutcome.PICKED.value for a in self.attempts[:2])


@dataclass(frozen=True, slots=True)
class TrialResult:
    """What one trial produced (see the module docstring for how targets are counted)."""

    spec: TrialSpec
    run_state: str
    message: str
    targets: tuple[TargetResult, ...] = ()
    pick_times_s: tuple[float, ...] = ()  # durations of every successful attempt of the trial
    fail_times_s: tuple[float, ...] = ()  # durations of every failed (not skipped) attempt
    ripe_in_view: int = 0
    picked: int = 0
    manipulation_s: float | None = None  # Table 4: first attempt's start to last attempt's end
    attempts_made: int = 0
    sim_time_s: float = 0.0
    cpu_s: float = field(default=0.0, compare=False)
    # Where and when it ran (for the run's timing: the gaps between a worker's trials are the
    # scheduling and transfer overhead); never part of the result proper.
    wall_s: float = field(default=0.0, compare=False)  # real time the trial took where it ran
    started_at: float = field(default=0.0, compare=False)  # time.time() at its start
    worker: str = field(default="", compare=False)  # host:pid of the process that ran it
    from_cache: bool = field(default=False, compare=False)  # read from the results cache

    def marked_cached(self) -> TrialResult:
        """The same result, marked as read from the results cache."""
        return replace(self, from_cache=True)

    @property
    def per_berry_s(self) -> float | None:
        """Manipulation time per successfully picked berry (Table 4)."""
        if self.manipulation_s is None or self.picked == 0:
            return None
        return self.manipulation_s / self.picked

    def as_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        d = asdict(self)
        d["per_berry_s"] = self.per_berry_s
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrialResult:
        """The result ``as_dict`` described (the results cache stores that form)."""
        targets = tuple(
            TargetResult(
                t["berry_id"],
                t["diameter_mm"],
                t["dx_mm"],
                t["dz_mm"],
                tuple(Attempt(**a) for a in t["attempts"]),
            )
            for t in d["targets"]
        )
        return cls(
            TrialSpec(**d["spec"]),
            d["run_state"],
            d["message"],
            targets,
            tuple(d["pick_times_s"]),
            tuple(d["fail_times_s"]),
            d["ripe_in_view"],
            d["picked"],
            d["manipulation_s"],
            d["attempts_made"],
            d["sim_time_s"],
            d["cpu_s"],
            d.get("wall_s", 0.0),
            d.get("started_at", 0.0),
            d.get("worker", ""),
        )


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """The controller logs every warning; a bulk evaluation keeps its output for the tables."""
    log = logging.getLogger("harvestbot")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        log.setLevel(level)


def run_trial(spec: TrialSpec, robot: RobotConfig, config: EvalConfig | None = None) -> TrialResult:
    """Run one trial to completion in a fresh event loop (a worker process or the caller's).

    ``config`` is the evaluation configuration (default: the one ``spec.config`` names). The
    result depends on nothing else: every random draw is seeded from ``spec.scene_seed`` and
    the clock is virtual."""
    t0, w0, started = time.process_time(), time.perf_counter(), time.time()
    with _quiet():
        result = asyncio.run(_run(spec, robot, CONFIGS[spec.config] if config is None else config))
    return replace(
        result,
        cpu_s=time.process_time() - t0,
        wall_s=time.perf_counter() - w0,
        started_at=started,
        worker=f"{socket.gethostname()}:{os.getpid()}",
    )


async def _run(spec: TrialSpec, robot: RobotConfig, config: EvalConfig) -> TrialResult:
    scene = scene_for(spec)
    farm = scene_farm(scene, robot)
    options = SimOptions(
        seed=spec.scene_seed,
        speed=None,
        wire=False,
        settings=config.with_arms(spec.arms),
        segmentation=config.segmentation,
        threshold_mode=config.threshold_mode,
    )
    reports: list[AttemptReport] = []
    async with simulated_robot(robot, farm, options) as rig:
        area = rig.coordinator.area
        forward = area.sink

        async def collect(report: AttemptReport) -> None:
            reports.append(report)
            await forward(report)

        area.sink = collect
        run = asyncio.create_task(rig.coordinator.run(), name="eval-run")
        limit = asyncio.create_task(rig.clock.sleep(TRIAL_SIM_LIMIT_S), name="eval-limit")
        done, _ = await asyncio.wait(
            {run, limit}, timeout=TRIAL_WALL_LIMIT_S, return_when=asyncio.FIRST_COMPLETED
        )
        hung = run not in done
        for task in (run, limit):
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        snap = rig.coordinator.snapshot()
        state, message = snap.run_state.value, snap.message
        if hung:
            state = "aborted"
            message = (
                f"stopped after {rig.clock.now():.0f} s simulated "
                f"(limits {TRIAL_SIM_LIMIT_S:.0f} s simulated, {TRIAL_WALL_LIMIT_S:.0f} s real)"
            )
        cuts = list(rig.world.cuts)
        sim_time = rig.clock.now()
        offset_mm = rig.world.base_offset_mm  # one image area: the arm frame's offset on the row
    made = [r for r in reports if r.outcome is not PickOutcome.SKIPPED]
    picks = tuple(round(r.result.duration_s, 3) for r in made if r.outcome is PickOutcome.PICKED)
    fails = tuple(
        round(r.result.duration_s, 3)
        for r in made
        if r.outcome is PickOutcome.FAILED and r.result.duration_s > 0
    )
    span = None
    if made:
        span = max(r.result.ended_s for r in made) - min(r.result.started_s for r in made)
    ripe = sum(b.ripe for p in scene.plants for b in p.berries)
    targets = _targets(scene, reports, cuts, offset_mm) if spec.kind == "type" else ()
    return TrialResult(
        spec,
        state,
        message,
        targets,
        picks,
        fails,
        ripe,
        sum(r.outcome is PickOutcome.PICKED for r in reports),
        None if span is None else round(span, 3),
        len(made),
        round(sim_time, 3),
    )


def _severed_at(berry_id: str, cuts: list[CutRecord]) -> float | None:
    times = [c.time_s for c in cuts if berry_id in c.severed]
    return min(times) if times else None


def _not_found_again(report: AttemptReport) -> bool:
    r = report.result
    return r.cause is FailureCause.NOT_DETECTED and r.ended_s <= r.started_s


def _never_targeted(
    berry: BerrySpec, scene: Scene, reports: list[AttemptReport], offset_mm: float, attempt: int
) -> Attempt:
    """The failed attempt of a target the controller did not go for: merged into its touching
    partner's detection (Table 3 B(2)) or not detected."""
    cause = (
        FailureCause.NOT_SEGMENTED
        if _merged_into_other(berry, scene, reports, offset_mm)
        else FailureCause.NOT_DETECTED
    )
    return Attempt(attempt, PickOutcome.FAILED.value, cause.value, 0.0, 0)


def _merged_into_other(
    berry: BerrySpec, scene: Scene, reports: list[AttemptReport], offset_mm: float
) -> bool:
    """True when a first-pass detection aimed at another ripe berry touching ``berry`` also
    covered ``berry``: one blob for two fruits (the referee's merge rule, seen from this side)."""
    others = {b.id: b for p in scene.plants for b in p.berries if b.ripe and b.id != berry.id}
    for r in reports:
        partner = others.get(r.berry_id or "")
        if partner is None or r.result.attempt != 1:
            continue
        p = r.target.position
        centre = (p.x + offset_mm, p.y, p.z)
        if merged_pair(
            math.dist(berry.center_mm, partner.center_mm),
            math.dist(centre, berry.center_mm),
            partner.diameter_mm,
            berry.diameter_mm,
            r.target.diameter_mm,
        ):
            return True
    return False


def _targets(
    scene: Scene, reports: list[AttemptReport], cuts: list[CutRecord], offset_mm: float = 0.0
) -> tuple[TargetResult, ...]:
    out = []
    top_z = scene.table.top_z_mm
    for plant in scene.plants:
        for berry in plant.berries:
            if not berry.target:
                continue
            gone_s = _severed_at(berry.id, cuts)
            mine = sorted(
                (r for r in reports if r.berry_id == berry.id),
                key=lambda r: (r.result.started_s, r.result.attempt),
            )
            counted: list[Attempt] = []
            if mine and mine[0].result.attempt > 1:
                # First seen in the second frame (revealed by a neighbour's pick): the first
                # pass missed it, so its first attempt failed as never targeted.
                counted.append(_never_targeted(berry, scene, reports, offset_mm, 1))
            for r in mine:
                if len(counted) == 2:
                    break
                if gone_s is not None and r.result.started_s > gone_s + 1e-6:
                    break  # the berry is no longer on the plant
                cause = r.cause.value if r.cause is not None else None
                if _not_found_again(r):
                    cause = FailureCause.NOT_DETECTED.value
                counted.append(
                    Attempt(
                        len(counted) + 1,
                        r.outcome.value,
                        cause,
                        round(r.result.duration_s, 3),
                        int(r.result.arm),
                    )
                )
                if r.outcome is PickOutcome.PICKED:
                    break
            if (
                len(counted) == 1
                and counted[0].cause == FailureCause.UNREACHABLE.value
                and gone_s is None
            ):
                # Out of reach stays out of reach: the paper counts it twice (Table 3, (5)).
                counted.append(replace(counted[0], attempt=2, duration_s=0.0))
            if not counted:
                # Never a target of its own: merged into its touching partner's detection
                # (Table 3 B(2)) or not detected at all. Either way the controller never went
                # for it, so the second attempt is "not detected" too (section 11.2 counts both).
                counted = [
                    _never_targeted(berry, scene, reports, offset_mm, 1),
                    Attempt(2, PickOutcome.FAILED.value, FailureCause.NOT_DETECTED.value, 0.0, 0),
                ]
            out.append(
                TargetResult(
                    berry.id,
                    round(berry.diameter_mm, 1),
                    round(berry.center_mm[0] - plant.crown_mm[0], 1),
                    round(berry.center_mm[2] - top_z, 1),
                    tuple(counted),
                )
            )
    return tuple(out)
