"""The coordinator: the top-level sequence of the harvest (paper section 9.2, Figure 15).

Start-up and homing; punnets from the station with sensor verification; then for every image
area of the tour: drive there, read sunlight, perceive, order, pick with both arms concurrently
(``AreaHarvester``), and drive on; at the end park the arms and return to the station.

Operator commands arrive on ``commands`` (console, CLI, signals) and are handled concurrently:
pause/continue halt and resume every axis; stop ends the run safely; emergency stop quick-stops
every axis and the base. A device fault stops the run, halts everything that still answers and
says why; every record written so far stays written.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field, replace
from typing import Protocol

from harvestbot.config.models import RobotConfig
from harvestbot.control.area import (
    AreaHarvester,
    AttemptJudge,
    AttemptReport,
    HarvestSettings,
    Perceiver,
)
from harvestbot.control.events import EventLog
from harvestbot.control.picker import ArmWorker
from harvestbot.control.punnets import PunnetHandler
from harvestbot.control.rail_guard import RailGuard, watch
from harvestbot.control.tracker import Tracker
from harvestbot.core.clock import Clock
from harvestbot.core.errors import DeviceError, HarvestbotError, PlanningError, SafetyError
from harvestbot.core.types import ArmId, DeviceHealth
from harvestbot.devices import Arm, Camera, Gripper, Platform, PunnetStation
from harvestbot.navigation.routing import Leg
from harvestbot.navigation.tour import ImageStop, Tour
from harvestbot.records.store import AsyncHarvestStore, AttemptRecord, ResumePoint
from harvestbot.state import Command, CommandKind, RunState, Snapshot
from harvestbot.vision.pipeline import Perception


class Driver(Protocol):
    """Drives the base along legs of the tour (the navigator)."""

    @property
    def node(self) -> str | None:
        """The node the base is at (None while between nodes)."""
        ...

    async def follow(self, legs: tuple[Leg, ...]) -> None:
        """Drive these legs in order; returns at the last node."""
        ...

    async def go_to(self, goal: str) -> object:
        """Drive the shortest route to ``goal``."""
        ...


@dataclass
class HarvestDevices:
    """Every device the controller commands, behind its Protocol."""

    camera: Camera
    arms: dict[ArmId, Arm]
    grippers: dict[ArmId, Gripper]
    station: PunnetStation
    platform: Platform | None = None


@dataclass
class RunOptions:
    """How this run was asked for."""

    source: str
    seed: int | None = None
    autostart: bool = True
    resume: ResumePoint | None = None
    robot: str = "harvestbot"
    max_areas: int | None = None  # stop after this many image areas (tests, demos)
    hooks: list[Callable[[ImageStop], Awaitable[None]]] = field(default_factory=list)


class Coordinator:
    """Owns the run: its task, its state, its records."""

    def __init__(
        self,
        config: RobotConfig,
        devices: HarvestDevices,
        perception: Perception,
        tour: Tour,
        driver: Driver | None,
        store: AsyncHarvestStore | None,
        clock: Clock,
        events: EventLog,
        settings: HarvestSettings,
        judge: AttemptJudge,
        options: RunOptions,
    ) -> None:
        self.config = config
        self.devices = devices
        self.tour = tour
        self.driver = driver
        self.store = store
        self.clock = clock
        self.events = events
        self.settings = settings
        self.options = options
        self.commands: asyncio.Queue[Command] = asyncio.Queue()
        self.tracker = Tracker(clock, events, arms_mode=settings.arms)
        limits = {a.id: (a.x.min_mm, a.x.max_mm) for a in config.arms}
        self.guard = RailGuard(config.rail.safety_distance_mm, limits)
        self.workers = {
            arm_id: ArmWorker(
                arm,
                devices.grippers[arm_id],
                config,
                self.guard,
                clock,
                events,
                separation_rule=settings.separation_rule,
                scan_to_target=settings.scan_to_target,
                plan_reservations=settings.plan_reservations,
            )
            for arm_id, arm in devices.arms.items()
        }
        self.punnets = PunnetHandler(
            devices.station, clock, events, config.punnet_station.capacity_punnets
        )
        first = min(devices.grippers)
        self.perceiver = Perceiver(devices.camera, perception, devices.grippers[first], clock)
        self.area = AreaHarvester(
            config, self.perceiver, self.workers, clock, events, judge, self._on_report, settings
        )
        self.area.on_targets = self.tracker.new_area
        self.area.on_active = self.tracker.active
        self.punnet_fill: dict[ArmId, float] = {}
        self.punnet_ids: dict[ArmId, int] = {}
        self.punnet_berries: dict[ArmId, int] = {}
        self.run_id: int | None = None
        self.area_id: int | None = None
        self.done_seqs: set[int] = set(options.resume.done_seqs) if options.resume else set()
        self.areas_done = 0
        self._run_task: asyncio.Task[None] | None = None
        self._estop_reason: str | None = None
        self._stopped_early = False
        self._stop_reason: str | None = None
        self.finished = asyncio.Event()

    # Observers ----------------------------------------------------------------------------------

    def device_health(self) -> dict[str, str]:
        """Device name -> health text for the console."""
        out = {}
        for arm_id, arm in self.devices.arms.items():
            s = arm.status()
            out[arm_id.label] = (
                f"faulted: {s.fault_reason}" if s.health is DeviceHealth.FAULTED else s.health.value
            )
        h = self.devices.station.health
        out["station"] = h.value
        return out

    def snapshot(self) -> Snapshot:
        """Freeze the current state (cheap; called at the console's rate)."""
        return self.tracker.snapshot(
            self.devices.arms,
            self.workers,
            self.device_health(),
            self.devices.platform,
            self.config.rail.safety_distance_mm,
            self.punnet_fill,
        )

    # The session --------------------------------------------------------------------------------

    async def run(self) -> None:
        """Handle commands and run the harvest until it ends (headless) or is cancelled."""
        commands = asyncio.create_task(self._command_loop(), name="commands")
        try:
            if self.options.autostart:
                self._start()
            await self.finished.wait()
        finally:
            commands.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await commands
            await self._cancel_run("the controller is shutting down")

    def request_shutdown(self, reason: str) -> None:
        """End the session (SIGINT, SIGTERM, the console's quit): the run stops safely first."""

        async def shutdown() -> None:
            await self._cancel_run(reason)
            self.finished.set()

        self._shutdown = asyncio.get_running_loop().create_task(shutdown(), name="shutdown")

    def _start(self) -> None:
        if self._run_task is not None and not self._run_task.done():
            return
        self._stop_reason = None
        self._run_task = asyncio.create_task(self._harvest(), name="harvest")
        if self.options.autostart:
            self._run_task.add_done_callback(lambda _task: self.finished.set())

    async def _command_loop(self) -> None:
        while True:
            cmd = await self.commands.get()
            try:
                await self.handle(cmd)
            except HarvestbotError as e:
                self.events.error("commands", f"{cmd.kind.value}: {e}")

    async def handle(self, cmd: Command) -> None:
        """Carry out one operator command."""
        kind = cmd.kind
        self.events.info("commands", f"{kind.value} from {cmd.source}")
        if kind is CommandKind.START:
            self._start()
        elif kind is CommandKind.PAUSE:
            await self._all_arms(lambda a: a.pause())
            if self.devices.platform is not None:
                await self.devices.platform.stop()
            self.tracker.set_state(RunState.PAUSED, f"paused by {cmd.source}")
        elif kind is CommandKind.CONTINUE:
            await self._all_arms(lambda a: a.resume())
            self.tracker.set_state(RunState.RUNNING)
        elif kind is CommandKind.STOP:
            await self._cancel_run(f"stopped by {cmd.source}")
        elif kind is CommandKind.EMERGENCY_STOP:
            await self.emergency_stop(f"emergency stop by {cmd.source}")
        elif kind is CommandKind.SET_ARMS and cmd.arms in (1, 2):
            self.settings = replace(self.settings, arms=cmd.arms)
            self.area.settings = self.settings
            self.tracker.arms_mode = cmd.arms
        elif kind is CommandKind.RESET:
            await self._reset(cmd.device)
        elif kind is CommandKind.HOME:
            await self._home()
        else:
            self.events.warning("commands", f"{kind.value} is not available in this mode")

    async def _all_arms(self, action: Callable[[Arm], Awaitable[None]]) -> None:
        results = await asyncio.gather(
            *(action(a) for a in self.devices.arms.values()), return_exceptions=True
        )
        for r in results:
            if isinstance(r, Exception):
                self.events.error("arms", str(r))

    async def emergency_stop(self, reason: str) -> None:
        """Quick stop of every axis and the base, then end the run; reset needed afterwards."""
        # Set first: moves in flight now fail with "quick stop" and must not read as a fault.
        self._estop_reason = reason
        await self._all_arms(lambda a: a.quick_stop())
        if self.devices.platform is not None:
            with contextlib.suppress(HarvestbotError):
                await self.devices.platform.stop()
        self.tracker.set_state(RunState.ESTOPPED, reason)
        self.events.error("safety", reason)
        await self._cancel_run(reason, final=RunState.ESTOPPED)

    async def _cancel_run(self, reason: str, final: RunState = RunState.STOPPED) -> None:
        task = self._run_task
        if task is None or task.done():
            return
        self._stop_reason = reason
        self._final_state = final
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task

    async def _reset(self, device: str | None) -> None:
        for arm_id, arm in self.devices.arms.items():
            if device in (None, arm_id.label):
                await arm.reset()
                await arm.home()
        if device in (None, "station"):
            await self.devices.station.home()
        if self.tracker.run_state in (RunState.ESTOPPED, RunState.FAULTED):
            self.tracker.set_state(RunState.IDLE, "reset: ready to start")

    async def _home(self) -> None:
        await asyncio.gather(
            *(a.home() for a in self.devices.arms.values()), self.devices.station.home()
        )
        for arm_id, arm in self.devices.arms.items():
            self.guard.place(arm_id, arm.status().position.x)

    # The harvest --------------------------------------------------------------------------------

    async def _harvest(self) -> None:
        status, reason = "completed", None
        self._estop_reason = None
        self._stopped_early = False
        self._final_state = RunState.STOPPED
        try:
            await self._open_run()
            self.tracker.set_state(RunState.STARTING, "homing and picking punnets")
            await self._home()
            for arm_id in self._active_arms():
                await self._fetch_punnet(arm_id)
            self.tracker.set_state(RunState.RUNNING)
            async with asyncio.TaskGroup() as tg:
                guard = tg.create_task(
                    watch(
                        self.devices.arms, self.config.rail.safety_distance_mm, self._rail_violation
                    ),
                    name="rail-watch",
                )
                await self._tour()
                guard.cancel()
            await self._finish()
            if self._stopped_early:  # --max-areas: not the whole tour, so it can be resumed
                status, reason = "stopped", f"stopped after {self.areas_done} image area(s)"
                self.tracker.set_state(RunState.STOPPED, reason)
            else:
                self.tracker.set_state(RunState.COMPLETED, "tour completed")
        except asyncio.CancelledError:
            status, reason = "stopped", self._stop_reason or "cancelled"
            self.tracker.set_state(self._final_state, reason)
            await self._safe_halt()
            raise
        except (DeviceError, SafetyError, PlanningError, ExceptionGroup) as caught:
            err = first_fault(caught)
            if err is None:
                raise
            if self._estop_reason is not None:
                status, reason = "stopped", self._estop_reason
                self.tracker.set_state(RunState.ESTOPPED, reason)
            else:
                status, reason = "faulted", str(err)
                self.tracker.set_state(RunState.FAULTED, reason)
                self.events.error("coordinator", f"run stopped: {reason}")
            await self._safe_halt()
        finally:
            await self._close_run(status, reason)

    def _active_arms(self) -> list[ArmId]:
        return sorted(self.devices.arms)[: self.settings.arms]

    async def _rail_violation(self, gap_mm: float) -> None:
        await self._all_arms(lambda a: a.quick_stop())

    async def _safe_halt(self) -> None:
        """Leave the hardware safe: halt every axis that still answers, stop the base."""
        await self._all_arms(lambda a: a.pause())
        if self.devices.platform is not None:
            with contextlib.suppress(HarvestbotError):
                await self.devices.platform.stop()

    async def _open_run(self) -> None:
        if self.store is None or self.run_id is not None:
            return
        resumed = self.options.resume.run_id if self.options.resume else None
        self.run_id = await self.store.call(
            self.store.store.start_run,
            robot=self.options.robot,
            source=self.options.source,
            arms=self.settings.arms,
            seed=self.options.seed,
            resumed_from=resumed,
        )

    async def _close_run(self, status: str, reason: str | None) -> None:
        if self.store is not None and self.run_id is not None:
            if self.area_id is not None:
                await self.store.call(
                    self.store.store.end_area,
                    self.area_id,
                    time_s=self.clock.now(),
                    detections=0,
                    status="aborted",
                )
                self.area_id = None
            await self.store.call(self.store.store.end_run, self.run_id, status, reason)
        self.events.info("coordinator", f"run {status}" + (f": {reason}" if reason else ""))

    async def _fetch_punnet(self, arm_id: ArmId) -> None:
        worker = self.workers[arm_id]
        if (await worker.gripper.punnet()).attached and arm_id in self.punnet_fill:
            return  # still holding this run's punnet (a restart after a stop or an e-stop)
        await self.punnets.fetch(worker)
        self.punnet_fill[arm_id] = 0.0
        self.punnet_berries[arm_id] = 0
        if self.store is not None and self.run_id is not None:
            self.punnet_ids[arm_id] = await self.store.call(
                self.store.store.punnet_attached, self.run_id, arm_id, self.clock.now()
            )

    async def _tour(self) -> None:
        segments = self.tour.segments()
        stops = [s.stop for s in segments if s.stop is not None]
        for seq, segment in enumerate(segments):
            stop = segment.stop
            if stop is not None and seq in self.done_seqs:
                continue  # harvested before a stop or a resume: do not even drive there
            if self.options.max_areas is not None and self.areas_done >= self.options.max_areas:
                self._stopped_early = True
                break
            self.tracker.tour_ahead = tuple(s.node for s in stops[seq:])
            await self._drive(segment.legs, stop.node if stop is not None else self.tour.finish)
            if stop is None:
                break
            self.tracker.base_node = stop.node
            for hook in self.options.hooks:
                await hook(stop)
            await self._harvest_area(seq, stop)

    async def _drive(self, legs: tuple[Leg, ...], goal: str) -> None:
        """Follow the tour's legs when the base is where they start; otherwise (a restart, a
        resume, skipped areas) take the shortest route to the goal."""
        if self.driver is None:
            return
        if legs and self.driver.node == legs[0].source:
            await self.driver.follow(legs)
        elif self.driver.node != goal:
            await self.driver.go_to(goal)

    async def _harvest_area(self, seq: int, stop: ImageStop) -> None:
        if self.store is not None and self.run_id is not None:
            self.area_id = await self.store.call(
                self.store.store.start_area,
                self.run_id,
                seq,
                stop.node,
                row=stop.row,
                offset_mm=stop.offset_mm,
                time_s=self.clock.now(),
            )
        result = await self.area.harvest(f"a{seq}")
        if result.perception is not None:
            self.tracker.sunlight = result.sunlight
            w = result.perception.window
            self.tracker.thresholds = {
                "s_lo": w.s_lo,
                "s_hi": w.s_hi,
                "v_lo": w.v_lo,
                "v_hi": w.v_hi,
                "h_lo": w.hue_lo,
                "h_hi": w.hue_hi,
            }
            self.tracker.frame_id = result.perception.frame_id
        if self.store is not None and self.area_id is not None:
            await self.store.call(
                self.store.store.end_area,
                self.area_id,
                time_s=self.clock.now(),
                detections=result.detections,
            )
            self.area_id = None
        self.done_seqs.add(seq)
        self.areas_done += 1

    async def _on_report(self, report: AttemptReport) -> None:
        r = report.result
        self.tracker.report(report)
        if self.store is not None and self.run_id is not None and self.area_id is not None:
            t = report.target
            # Shielded: an attempt the tracker has counted is written even when the run is
            # cancelled meanwhile (an e-stop or a sibling arm's fault during the write).
            write = self.store.call(
                self.store.store.record_attempt,
                AttemptRecord(
                    run_id=self.run_id,
                    area_id=self.area_id,
                    arm=r.arm,
                    target_key=r.target_id,
                    attempt=r.attempt,
                    outcome=report.outcome,
                    started_s=r.started_s,
                    ended_s=r.ended_s,
                    failure_cause=report.cause,
                    berry_id=report.berry_id,
                    position_mm=t.position.as_tuple(),
                    diameter_mm=t.diameter_mm,
                    detail=r.detail(),
                ),
            )
            await asyncio.shield(write)
        if r.punnet_fill is not None:
            self.punnet_fill[r.arm] = r.punnet_fill
        if r.cut_verified:
            self.punnet_berries[r.arm] = self.punnet_berries.get(r.arm, 0) + 1
            pid = self.punnet_ids.get(r.arm)
            if self.store is not None and pid is not None:
                await self.store.call(
                    self.store.store.punnet_filled,
                    pid,
                    self.punnet_berries[r.arm],
                    self.punnet_fill.get(r.arm, 0.0),
                )
        worker = self.workers[r.arm]
        if await self.punnets.swap_if_full(worker, r.punnet_fill):
            self.tracker.punnets_filled += 1
            pid = self.punnet_ids.pop(r.arm, None)
            if self.store is not None and pid is not None:
                await self.store.call(self.store.store.punnet_released, pid, self.clock.now())
            self.punnet_fill[r.arm] = 0.0
            self.punnet_berries[r.arm] = 0
            if self.store is not None and self.run_id is not None:
                self.punnet_ids[r.arm] = await self.store.call(
                    self.store.store.punnet_attached, self.run_id, r.arm, self.clock.now()
                )

    async def _finish(self) -> None:
        """Park the arms; the last tour segment already drove back to the station."""
        await asyncio.gather(*(w.park() for w in self.workers.values()))


def first_fault(error: BaseException) -> HarvestbotError | None:
    """The first device, safety or planning error inside ``error`` (maybe an exception group)."""
    if isinstance(error, DeviceError | SafetyError | PlanningError):
        return error
    if isinstance(error, BaseExceptionGroup):
        for inner in error.exceptions:
            found = first_fault(inner)
            if found is not None:
                return found
    return None
