"""Harvesting one image area (paper section 9.2, Figure 15, the inner loop).

Read sunlight and update the thresholds; perceive; order the targets for the arms; run both arm
workers concurrently; then perceive again and give every failed target its second (and last)
attempt, together with the ripe berries the new frame shows for the first time (revealed by a
neighbour's pick, or split from a touching partner they were merged with: "the second attempt was
regarded as a Type A situation", section 11.2). The paper's robot takes that second frame only
when an attempt failed; with ``sweep_after_pass`` it is taken after every pass that picked
something, so a berry hidden behind a picked one is not left on the plant. With
``reperceive_each_pick`` (an improvement over the paper's open-loop top level) each target's
position is refreshed from a new frame just before it is picked, so neighbours that a pick pushed
are picked where they are now; a target that moved since its last frame still swings on its
peduncle, so it is watched for one swing and picked at the centre of its swing.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field, replace
from typing import Literal, Protocol

from harvestbot.config.models import RobotConfig
from harvestbot.control.events import EventLog
from harvestbot.control.incidents import IncidentLog
from harvestbot.control.picker import ArmWorker, PickResult
from harvestbot.core.clock import Clock
from harvestbot.core.errors import DeviceError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId, Detection, FailureCause, PickOutcome, RgbdFrame, Target
from harvestbot.devices import Camera, Gripper
from harvestbot.planning.order import plan_order
from harvestbot.vision.pipeline import Perception, PerceptionResult

#: A detection within this distance (mm) of a target in a new frame is the same berry.
MATCH_RADIUS_MM = 30.0
#: Failure causes an attempt reports when a stop's quick stop failed its moves.
_STOP_CAUSES = (FailureCause.DEVICE_FAULT, None)
#: At most this many attempts per berry (more would damage the fruit, section 11.2).
MAX_ATTEMPTS = 2
#: A target that moved more than this (mm) since its last frame was disturbed by a pick nearby.
STILL_MM = 5.0
#: A disturbed target is watched over this many frames this far apart (s): together about one
#: swing of a berry on a 130 mm peduncle (period 2 pi sqrt(L / g) = 0.72 s), whose mean position
#: is the point it swings about.
SWING_FRAMES = 4
SWING_FRAME_INTERVAL_S = 0.24
#: An arm's follow-up after its queue takes at most this many new frames (each may show berries
#: that the berries it picked hid).
FOLLOW_UP_FRAMES = 2
#: A capture that fails is tried again after this pause, doubled each time up to the cap, until
#: ``camera.outage_timeout_s`` has passed: a USB reset or a stalled driver takes 1-3 s.
CAPTURE_RETRY_FIRST_S = 0.25
CAPTURE_RETRY_MAX_S = 2.0


@dataclass(frozen=True, slots=True)
class HarvestSettings:
    """What differs between the paper's robot and harvestbot's improvements (issue 9)."""

    arms: int = 2
    order: Literal["paper", "optimal"] = "paper"
    separation_rule: Literal["paper", "improved"] = "paper"
    reperceive_each_pick: bool = False
    sweep_after_pass: bool = False
    scan_to_target: bool = False
    plan_reservations: bool = False
    follow_up_without_waiting: bool = False

    @classmethod
    def from_config(
        cls, config: RobotConfig, *, arms: int | None = None, order: str | None = None
    ) -> HarvestSettings:
        """The settings the robot's ``[planning]`` section asks for (command-line overrides of
        the number of arms and the order method win)."""
        p = config.planning
        return cls(
            arms or p.arms,
            order or p.order,  # type: ignore[arg-type]
            p.separation_rule,
            p.reperceive_each_pick,
            p.sweep_after_pass,
            p.scan_to_target,
            p.plan_reservations,
            p.follow_up_without_waiting,
        )


@dataclass(frozen=True, slots=True)
class Verdict:
    """The judge's account of one attempt: which berry, how it really ended and why."""

    berry_id: str | None
    outcome: PickOutcome
    cause: FailureCause | None
    # Other berries the attempt's cut severed with it (ids of the judge's world), if it knows.
    swallowed: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class AttemptReport:
    """A finished attempt with what the judge concluded, for records and counters."""

    result: PickResult
    target: Target
    berry_id: str | None
    outcome: PickOutcome
    cause: FailureCause | None
    swallowed: tuple[str, ...] = ()  # what the cut took along (the judge's ids)


class AttemptJudge(Protocol):
    """Names the berry an attempt was at and why it failed. The controller alone only knows
    what it observed; in simulation a referee with ground truth refines it (an unripe berry
    swallowed with the target makes a "picked" attempt a failure, as in Table 3)."""

    def perceived(self, targets: list[Target]) -> None:
        """The targets of a fresh frame (called after every perception)."""
        ...

    def judge(self, target: Target, result: PickResult) -> Verdict:
        """The verdict on a finished attempt."""
        ...


class ObservedJudge:
    """The real robot's judge: what the controller observed, no berry id."""

    def perceived(self, targets: list[Target]) -> None:
        """Nothing to remember."""

    def judge(self, target: Target, result: PickResult) -> Verdict:
        """What the controller saw."""
        return Verdict(None, result.outcome, result.cause)


@dataclass
class AreaResult:
    """Everything that happened in one image area."""

    detections: int = 0
    targets: dict[str, Target] = field(default_factory=dict)
    reports: list[AttemptReport] = field(default_factory=list)
    sunlight: float | None = None
    perception: PerceptionResult | None = None
    # Targets that had their second-pass attempt already (an arm's follow-up).
    followed_up: set[str] = field(default_factory=set)

    def outcome(self, key: str) -> PickOutcome | None:
        """Final outcome of a target (picked wins over earlier failures)."""
        outcomes = [r.outcome for r in self.reports if r.target.target_id == key]
        if PickOutcome.PICKED in outcomes:
            return PickOutcome.PICKED
        return outcomes[-1] if outcomes else None


class Perceiver:
    """Capture, sunlight and perception in one place (perception runs in a worker thread)."""

    def __init__(
        self,
        camera: Camera,
        perception: Perception,
        light_gripper: Gripper,
        clock: Clock,
        *,
        outage_s: float = 0.0,
        incidents: IncidentLog | None = None,
    ) -> None:
        self.camera = camera
        self.perception = perception
        self.light_gripper = light_gripper
        self.clock = clock
        self.outage_s = outage_s
        self.incidents = incidents
        self._lock = asyncio.Lock()
        self.last: PerceptionResult | None = None
        self.last_sunlight: float | None = None
        self.frames = 0
        self.last_frame: RgbdFrame | None = None

    async def sunlight(self) -> float:
        """The gripper's IR reading with the emitters off (section 5.2)."""
        self.last_sunlight = await self.light_gripper.sunlight()
        return self.last_sunlight

    async def perceive(self, sunlight: float | None) -> PerceptionResult:
        """One fresh frame through the pipeline."""
        async with self._lock:
            frame = await self._capture()
            self.frames += 1
            # A VirtualClock running free (--speed max) must not jump ahead while the worker
            # thread computes: that would make perception take arbitrary simulated time.
            async with self.clock.busy():
                self.last = await asyncio.to_thread(self.perception.process, frame, sunlight)
            self.last_frame = frame
            return self.last

    async def _capture(self) -> RgbdFrame:
        """A frame, riding out a camera that is gone for up to ``outage_s`` (retries with
        back-off); then the camera's error, saying how long it was tried."""
        start = self.clock.now()
        pause = CAPTURE_RETRY_FIRST_S
        tries = 0
        while True:
            tries += 1
            try:
                frame = await self.camera.capture()
            except DeviceError as e:
                gone_s = self.clock.now() - start
                if gone_s + pause > self.outage_s:
                    if self.incidents is not None:
                        await self.incidents.end(
                            e.device, "camera_outage", recovered=False, detail=e.reason
                        )
                    if tries == 1:
                        raise
                    raise DeviceError(
                        e.device,
                        f"{e.reason}; still gone after {gone_s:.1f} s ({tries} tries, "
                        f"camera.outage_timeout_s = {self.outage_s:g})",
                        axis=e.axis,
                    ) from None
                if self.incidents is not None:
                    self.incidents.note(e.device, "camera_outage", e.reason, ends_when_quiet=False)
                await self.clock.sleep(pause)
                pause = min(pause * 2, CAPTURE_RETRY_MAX_S)
                continue
            if self.incidents is not None and tries > 1:
                await self.incidents.end("camera", "camera_outage", recovered=True)
            return frame


def targets_from(detections: list[Detection], prefix: str) -> list[Target]:
    """Localised detections as planning targets with stable keys ``{prefix}-t{i}``."""
    out = []
    for i, d in enumerate(detections):
        if d.xyz_mm is None or d.diameter_mm is None or d.blocks is None:
            continue
        out.append(Target(f"{prefix}-t{i}", d.xyz_mm, d.diameter_mm, d.blocks))
    return out


def nearest(target: Target, candidates: list[Target]) -> Target | None:
    """The candidate nearest to ``target`` within MATCH_RADIUS_MM (None: no such candidate)."""
    best, best_d = None, math.inf
    for c in candidates:
        d = c.position.distance_to(target.position)
        if d < best_d:
            best, best_d = c, d
    return best if best_d <= MATCH_RADIUS_MM else None


def match(target: Target, candidates: list[Target]) -> Target | None:
    """The candidate nearest to ``target`` within MATCH_RADIUS_MM, carrying ``target``'s key."""
    best = nearest(target, candidates)
    return None if best is None else replace(best, target_id=target.target_id)


def key_of(target: Target) -> str:
    """The area part of a target key (``a3-t1`` -> ``a3``)."""
    return target.target_id.split("-t")[0]


ReportSink = Callable[[AttemptReport], Awaitable[None]]


class AreaHarvester:
    """Runs the inner loop of Figure 15 for one image area."""

    def __init__(
        self,
        config: RobotConfig,
        perceiver: Perceiver,
        workers: dict[ArmId, ArmWorker],
        clock: Clock,
        events: EventLog,
        judge: AttemptJudge,
        sink: ReportSink,
        settings: HarvestSettings,
    ) -> None:
        self.config = config
        self.perceiver = perceiver
        self.workers = workers
        self.clock = clock
        self.events = events
        self.judge = judge
        self.sink = sink
        self.settings = settings
        # Observers of the area's progress (the coordinator's tracker); they must not block.
        self.on_targets: Callable[[dict[str, Target]], None] | None = None
        self.on_active: Callable[[str, ArmId], None] | None = None
        # True while the operator's stop or emergency stop is under way (the coordinator's).
        self.stopping: Callable[[], bool] | None = None

    def _active(self) -> list[ArmId]:
        ids = sorted(self.workers)
        return ids[: self.settings.arms]

    async def harvest(self, key: str) -> AreaResult:
        """Pick every ripe berry of the area in view (at most two attempts each)."""
        area = AreaResult()
        area.sunlight = await self.perceiver.sunlight()
        targets = await self._perceive(area, key)
        seen = self.perceiver.last
        assert seen is not None
        area.perception = seen
        area.detections = len(seen.detections)
        area.targets = {t.target_id: t for t in targets}
        if self.on_targets is not None:
            self.on_targets(dict(area.targets))
        self.events.info(
            "perception",
            f"{key}: {len(targets)} ripe berries (sunlight {area.sunlight:.0f})",
            detections=len(seen.detections),
        )
        if not targets:
            return area
        await self._pass(area, targets, attempt=1)
        retry = [
            area.targets[k]
            for k in area.targets
            if area.outcome(k) is PickOutcome.FAILED and k not in area.followed_up
        ]
        picked_some = any(r.outcome is PickOutcome.PICKED for r in area.reports)
        if retry or (self.settings.sweep_after_pass and picked_some):
            second = await self._second_targets(area, key, retry)
            if second:
                await self._pass(area, second, attempt=2)
        return area

    async def _second_targets(
        self, area: AreaResult, key: str, retry: list[Target]
    ) -> list[Target]:
        """The second pass from a new frame: each failed target where it is now (reported as not
        found when the frame has lost it) and every ripe berry the first frame did not show."""
        again = await self._perceive(area, f"{key}-again")
        unpicked = [t for k, t in area.targets.items() if area.outcome(k) is not PickOutcome.PICKED]
        retry_ids = {t.target_id for t in retry}
        claimed: set[str] = set()  # candidates that are berries of the first frame
        second: list[Target] = []
        for t in unpicked:
            found = nearest(t, again)
            if found is not None:
                claimed.add(found.target_id)
            if t.target_id not in retry_ids:
                continue  # skipped as out of reach: it still is
            if found is None:
                await self._report(area, t, self._missing(t))
            else:
                moved = replace(found, target_id=t.target_id)
                area.targets[t.target_id] = moved
                second.append(moved)
        new = [c for c in again if c.target_id not in claimed]
        for c in new:
            area.targets[c.target_id] = c
        if new:
            self.events.info(
                "perception", f"{key}: {len(new)} ripe berries seen for the first time"
            )
            if self.on_targets is not None:
                self.on_targets(dict(area.targets))
        return second + new

    def _missing(self, target: Target) -> PickResult:
        """The second attempt at a target the camera no longer finds."""
        now = self.clock.now()
        worker = self.workers[self._active()[0]]
        return PickResult(
            worker.arm_id,
            target.target_id,
            2,
            PickOutcome.FAILED,
            FailureCause.NOT_DETECTED,
            now,
            now,
            worker.arm.status().position,
            reason="not found again in the new frame",
        )

    async def _pass(self, area: AreaResult, targets: list[Target], attempt: int) -> None:
        active = self._active()
        starts = {a: self.workers[a].arm.status().position for a in active}
        plan = plan_order(
            targets,
            len(active),
            self.config,
            self.settings.order,
            starts,
            rule=self.settings.separation_rule,
        )
        by_id = {t.target_id: t for t in targets}
        for u in plan.unreachable:
            now = self.clock.now()
            worker = self.workers[active[0]]
            result = PickResult(
                worker.arm_id,
                u.target_id,
                attempt,
                PickOutcome.SKIPPED,
                FailureCause.UNREACHABLE,
                now,
                now,
                worker.arm.status().position,
                reason=u.reason,
            )
            await self._report(area, by_id[u.target_id], result)
        async with asyncio.TaskGroup() as tg:
            for arm_id in active:
                order = [by_id[k] for k in plan.order(arm_id)]
                if order:
                    tg.create_task(
                        self._run_arm(area, arm_id, order, attempt), name=f"{arm_id.label}-picks"
                    )

    async def _run_arm(
        self, area: AreaResult, arm_id: ArmId, order: list[Target], attempt: int
    ) -> None:
        worker = self.workers[arm_id]
        for target in order:
            if self.settings.reperceive_each_pick and attempt == 1:
                target = await self._refreshed(area, target)
                area.targets[target.target_id] = target
            await self._attempt(area, arm_id, target, attempt)
        if attempt == 1 and self.settings.follow_up_without_waiting:
            await self._follow_up(area, arm_id, key_of(order[0]))
        # Out of the other arm's way: an idle arm in the middle of the rail would block it.
        await worker.park()

    async def _follow_up(self, area: AreaResult, arm_id: ArmId, key: str) -> None:
        """Second attempts at this arm's own failures and first attempts at berries a new frame
        shows on its side of the rail, without waiting for the other arm's queue to end."""
        worker = self.workers[arm_id]
        for _ in range(FOLLOW_UP_FRAMES):
            # The arm stands under the plant it just worked on: out of the camera's way first.
            await worker.out_of_view()
            again = await self._perceive(area, f"{key}-{arm_id.label}-again")
            work = self._follow_up_targets(area, arm_id, again)
            if not work:
                return
            for target in work:
                area.followed_up.add(target.target_id)
                area.targets[target.target_id] = target
            if self.on_targets is not None:
                self.on_targets(dict(area.targets))
            for target in work:
                if self.settings.reperceive_each_pick:
                    # A berry its own failed attempt just disturbed may still swing.
                    target = await self._refreshed(area, target)
                    area.targets[target.target_id] = target
                await self._attempt(area, arm_id, target, 2)

    async def _attempt(self, area: AreaResult, arm_id: ArmId, target: Target, attempt: int) -> None:
        """One attempt at ``target`` by ``arm_id``, reported; the attempt a device fault
        interrupted is reported too (cause device_fault) before the fault goes on up."""
        if self.on_active is not None:
            self.on_active(target.target_id, arm_id)
        worker = self.workers[arm_id]
        started_s = self.clock.now()
        try:
            result = await worker.pick(target, attempt)
        except DeviceError as e:
            interrupted = getattr(e, "pick_result", None)
            if isinstance(interrupted, PickResult):
                await self._report(area, target, interrupted)
            raise
        except asyncio.CancelledError:  # the run was stopped mid-attempt: record it as such
            cut_short = PickResult(
                arm_id,
                target.target_id,
                attempt,
                PickOutcome.INTERRUPTED,
                None,
                started_s,
                self.clock.now(),
                worker.arm.status().position,
                reason="cut short: the run stopped or another device faulted",
            )
            report = AttemptReport(cut_short, target, None, PickOutcome.INTERRUPTED, None)
            area.reports.append(report)
            await self.sink(report)
            raise
        await self._report(area, target, result)

    def _follow_up_targets(
        self, area: AreaResult, arm_id: ArmId, again: list[Target]
    ) -> list[Target]:
        """This arm's failed targets where the new frame shows them and the ripe berries the
        frame shows for the first time on this arm's side. A failed target the frame does not
        show is left to the final frame: right after the failed attempt it may still be swinging
        out of its place, or hidden by the other arm."""
        mine = {
            r.target.target_id
            for r in area.reports
            if r.result.arm == arm_id and r.result.attempt == 1
        }
        work: list[Target] = []
        for k in sorted(mine):
            if area.outcome(k) is not PickOutcome.FAILED or k in area.followed_up:
                continue
            found = nearest(area.targets[k], again)
            if found is not None:
                work.append(replace(found, target_id=k))
        known = list(area.targets.values())
        worker = self.workers[arm_id]
        here = worker.arm.status().position.x
        others = [self.workers[a].arm.status().position.x for a in self._active() if a != arm_id]
        for c in again:
            if nearest(c, known) is not None:
                continue  # a berry the area already knows
            if any(abs(c.position.x - x) < abs(c.position.x - here) for x in others):
                continue  # nearer the other arm: left for it or for the final pass
            if not worker.reaches(c):
                continue  # the final pass plans it for an arm that can
            work.append(c)
        work.sort(key=lambda t: abs(t.position.x - here))
        return work

    async def _refreshed(self, area: AreaResult, target: Target) -> Target:
        """``target`` from a new frame; a target that moved since its last frame (pushed by a
        neighbour's pick, now swinging) at the mean of its positions over one swing."""
        key = f"{key_of(target)}-fresh"
        found = match(target, await self._perceive(area, key))
        if found is None:
            return target
        moved = found.position.distance_to(target.position)
        if moved <= STILL_MM:
            return found
        seen = [found.position]
        for _ in range(SWING_FRAMES - 1):
            await self.clock.sleep(SWING_FRAME_INTERVAL_S)
            again = match(found, await self._perceive(area, key))
            if again is None:
                break
            seen.append(again.position)
        n = len(seen)
        centre = Vec3(
            sum(p.x for p in seen) / n, sum(p.y for p in seen) / n, sum(p.z for p in seen) / n
        )
        self.events.info(
            "perception",
            f"{target.target_id} moved {moved:.0f} mm since "
            f"its last frame: picked at the centre of its swing ({n} frames)",
        )
        return replace(found, position=centre)

    async def _perceive(self, area: AreaResult, prefix: str) -> list[Target]:
        seen = await self.perceiver.perceive(area.sunlight)
        targets = targets_from(seen.detections, prefix)
        self.judge.perceived(targets)
        return targets

    async def _report(self, area: AreaResult, target: Target, result: PickResult) -> None:
        v = self.judge.judge(target, result)
        outcome, cause = v.outcome, v.cause
        stopped = self.stopping is not None and self.stopping()
        if stopped and outcome is PickOutcome.FAILED and cause in _STOP_CAUSES:
            # The operator's stop cut this attempt short (its moves failed with "quick stop"):
            # not a failure of the method, kept apart from Tables 2-3.
            outcome, cause = PickOutcome.INTERRUPTED, None
        report = AttemptReport(result, target, v.berry_id, outcome, cause, v.swallowed)
        area.reports.append(report)
        await self.sink(report)
