"""The coordinator: the top-level sequence of the harvest (paper section 9.2, Figure 15).

Start-up and homing; punnets from the station with sensor verification; then for every image
area of the tour: drive there, read sunlight, perceive, order, pick with both arms concurrently
(``AreaHarvester``), and drive on; at the end park the arms and return to the station.

Operator commands arrive through ``submit`` (console, CLI, signals). The emergency stop never
waits: it is carried out at once, from any state, and cancels a Home, Reset or jog in progress;
every other command is queued and carried out in order. Pause/continue halt and resume every axis;
stop ends the run safely. A device fault stops the run, halts everything that still answers and
says why; every record written so far stays written.

The run lifecycle (``state.RUN_TRANSITIONS``, docs/harvest.md): idle -> starting -> running <->
paused, waiting (for a restock of the punnet station) -> stopping -> stopped | completed |
faulted, and estopped. After a run has ended, Start begins a new run or resumes the stopped one
(``Command.resume``); a new records row either way, never a finished run's rows.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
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
from harvestbot.control.fault_watch import FaultWatch
from harvestbot.control.incidents import Incident, IncidentLog
from harvestbot.control.manual import JOG_SPEED_MM_S, jog_target
from harvestbot.control.picker import ArmWorker
from harvestbot.control.punnets import PunnetHandler
from harvestbot.control.rail_guard import RailGuard, watch
from harvestbot.control.tracker import Tracker
from harvestbot.core.clock import Clock
from harvestbot.core.errors import DeviceError, HarvestbotError, PlanningError, SafetyError
from harvestbot.core.types import ArmId, DeviceHealth
from harvestbot.devices import Arm, Camera, Gripper, Platform, PunnetStation
from harvestbot.navigation.routing import Leg, Route
from harvestbot.navigation.tour import ImageStop, Tour
from harvestbot.records.incidents import IncidentRecord, record_incident
from harvestbot.records.store import AsyncHarvestStore, AttemptRecord, ResumePoint
from harvestbot.state import (
    ACTIVE_STATES,
    Command,
    CommandKind,
    RunState,
    Snapshot,
)
from harvestbot.vision.pipeline import Perception

_LOG = logging.getLogger(__name__)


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

    def plan(self, goal: str) -> Route:
        """The route from where the base is to ``goal``."""
        ...

    def hold(self) -> None:
        """Pause: halt the base; a leg in progress goes on after ``release``."""
        ...

    def release(self) -> None:
        """Continue after ``hold``."""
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
    # Called when the robot starts waiting for a restock (the simulated farm hand listens).
    restock_hooks: list[Callable[[], None]] = field(default_factory=list)
    # Called when the station is restocked (the simulated world loads its empty punnets).
    on_restock: Callable[[], None] | None = None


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
        self.tracker.tour_stops = tuple((s.node, s.row) for s in tour.stops)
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
        self.incidents = IncidentLog(clock, events, self._record_incident)
        first = min(devices.grippers)
        self.perceiver = Perceiver(
            devices.camera,
            perception,
            devices.grippers[first],
            clock,
            outage_s=config.camera.outage_timeout_s,
            incidents=self.incidents,
        )
        self.area = AreaHarvester(
            config, self.perceiver, self.workers, clock, events, judge, self._on_report, settings
        )
        self.area.on_targets = self.tracker.new_area
        self.area.on_active = self.tracker.active
        self.area.stopping = lambda: self._estop_reason is not None or self._stop_reason is not None
        self.punnet_fill: dict[ArmId, float] = {}
        self.punnet_ids: dict[ArmId, int] = {}
        self.punnet_berries: dict[ArmId, int] = {}
        self.run_id: int | None = None
        self.area_id: int | None = None
        self.done_seqs: set[int] = set()
        self.areas_done = 0
        self._run_task: asyncio.Task[None] | None = None
        self._command_task: asyncio.Task[None] | None = None
        self._estop_task: asyncio.Task[None] | None = None
        self._estop_reason: str | None = None
        self._stopped_early = False
        self._stop_reason: str | None = None
        self._final_state = RunState.STOPPED
        self._paused_from = RunState.RUNNING  # the state Continue returns to
        self._before_wait = RunState.RUNNING  # the state a restock returns to
        self._resume_from: int | None = None
        # The device whose fault ended the run, when the operator's Reset is to resume it
        # (``faults.after_device_fault = "wait_for_reset"``).
        self._resume_on_reset: str | None = None
        self._closed_abandoned = False
        self._closing = False
        # The run Start would resume: (its records id, the tour positions done); set whenever a
        # run ends unfinished, cleared when one completes.
        self._resumable: tuple[int | None, frozenset[int]] | None = (
            (options.resume.run_id, frozenset(options.resume.done_seqs)) if options.resume else None
        )
        self.punnets.on_wait = self._waiting_for_restock
        self.punnets.on_restocked = self._restock_done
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
        stock = self.punnets.stock
        out["station"] = h.value if stock is None else f"{h.value}, {stock} empty punnets"
        # Incidents (recovered faults) of this run: devices without a health line get one.
        for device in self.incidents.devices():
            out.setdefault(device, "normal")
        return {name: text + self.incidents.health_note(name) for name, text in out.items()}

    def snapshot(self) -> Snapshot:
        """Freeze the current state (cheap; called at the console's rate)."""
        return self.tracker.snapshot(
            self.devices.arms,
            self.workers,
            self.device_health(),
            self.devices.platform,
            self.config.rail.safety_distance_mm,
            self.punnet_fill,
            run_id=self.run_id,
            resumable=self.resumable(),
            done_seqs=frozenset(self.done_seqs),
            run_areas_done=self.areas_done,
            resumes_on_reset=self._resume_on_reset is not None,
        )

    def resumable(self) -> str | None:
        """What Start would resume, in words (None: Start begins a new run)."""
        if self._resumable is None or self._run_active():
            return None
        run_id, done = self._resumable
        areas = len(self.tour.stops)
        name = f"run {run_id}" if run_id is not None else "the stopped run"
        return f"{name}: {len(done)} of {areas} image areas done"

    # The session --------------------------------------------------------------------------------

    async def run(self) -> None:
        """Handle commands and run the harvest until it ends (headless) or is cancelled."""
        commands = asyncio.create_task(self._command_loop(), name="commands")
        try:
            if self.options.autostart:
                self._start(resume=self._resumable is not None)
            await self.finished.wait()
        finally:
            commands.cancel()
            await asyncio.wait({commands})
            await self._cancel_command("the controller is shutting down")
            await self._cancel_run("the controller is shutting down")
            if self._estop_task is not None:
                await asyncio.wait({self._estop_task})

    def submit(self, cmd: Command) -> None:
        """Take an operator command (call on the controller's loop; the console's link does so
        with ``call_soon_threadsafe``). An emergency stop starts at once, overtaking whatever
        command is being carried out; everything else is queued."""
        if cmd.kind is CommandKind.EMERGENCY_STOP:
            self._begin_emergency_stop(f"emergency stop by {cmd.source}")
        else:
            self.commands.put_nowait(cmd)

    def request_shutdown(self, reason: str) -> None:
        """End the session (SIGINT, SIGTERM, the console's quit): the run stops safely first."""

        async def shutdown() -> None:
            await self._cancel_command(reason)
            await self._cancel_run(reason)
            self.finished.set()

        self._shutdown = asyncio.get_running_loop().create_task(shutdown(), name="shutdown")

    def _run_active(self) -> bool:
        return self._run_task is not None and not self._run_task.done()

    def _start(self, resume: bool | None) -> None:
        """Begin a run: a new one, or the stopped one continued (``resume``; None: continue one
        when there is one). Refused, with the reason, while a run is active or a reset is due."""
        state = self.tracker.run_state
        if self._run_active():
            self.events.warning("commands", "start: a run is already in progress")
            return
        if state in (RunState.ESTOPPED, RunState.FAULTED):
            self.events.warning("commands", f"start: the robot is {state.value}: reset it first")
            return
        if state is RunState.MANUAL:
            self.events.warning("commands", "start: leave manual mode first")
            return
        resumed = self._resumable if (resume is not False) else None
        if resume and resumed is None:
            self.events.warning("commands", "start: there is no stopped run to resume")
            return
        self._resume_from, done = resumed if resumed is not None else (None, frozenset())
        self.done_seqs = set(done)
        self.run_id = self.area_id = None
        self.areas_done = 0
        self._stop_reason = self._estop_reason = None
        self._stopped_early = False
        self._final_state = RunState.STOPPED
        self.tracker.new_run()
        self.tracker.set_state(
            RunState.STARTING,
            f"resuming {self.resumable()}" if resumed is not None else "starting a new run",
        )
        self._run_task = asyncio.create_task(self._harvest(), name="harvest")
        if self.options.autostart:
            self._run_task.add_done_callback(lambda _task: self.finished.set())

    async def _command_loop(self) -> None:
        """Carry out queued commands one at a time, each in a task of its own that the
        emergency stop can cancel; no exception ends the loop."""
        while True:
            cmd = await self.commands.get()
            if cmd.kind is CommandKind.EMERGENCY_STOP:  # queued directly, not through submit
                self._begin_emergency_stop(f"emergency stop by {cmd.source}")
                continue
            task = asyncio.create_task(self._carry_out(cmd), name=f"command-{cmd.kind.value}")
            self._command_task = task
            await asyncio.wait({task})
            self._command_task = None

    async def _carry_out(self, cmd: Command) -> None:
        try:
            await self.handle(cmd)
        except asyncio.CancelledError:
            self.events.warning("commands", f"{cmd.kind.value}: cancelled")
            raise
        except HarvestbotError as e:
            self.events.error("commands", f"{cmd.kind.value}: {e}")
        except Exception as e:  # a bug must not kill the command loop: say so and go on
            _LOG.debug("command %s failed", cmd.kind.value, exc_info=True)
            self.events.error("commands", f"{cmd.kind.value}: internal error: {e!r}")

    async def handle(self, cmd: Command) -> None:
        """Carry out one operator command."""
        kind = cmd.kind
        self.events.info("commands", f"{kind.value} from {cmd.source}")
        state = self.tracker.run_state
        if kind is CommandKind.START:
            self._start(cmd.resume)
        elif kind is CommandKind.PAUSE:
            await self._pause(cmd.source)
        elif kind is CommandKind.CONTINUE:
            await self._continue()
        elif kind is CommandKind.STOP:
            if not self._run_active():
                self.events.warning("commands", "stop: no run in progress")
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
            if state in ACTIVE_STATES:
                self.events.warning("commands", "home: not while a run is in progress")
                return
            await self._home()
        elif kind is CommandKind.RESTOCK:
            self.punnets.restock(cmd.source)
            if self.options.on_restock is not None:
                self.options.on_restock()
        elif kind is CommandKind.MANUAL:
            self._manual(bool(cmd.on))
        elif kind is CommandKind.JOG and cmd.arm is not None and cmd.delta_mm is not None:
            await self._jog(cmd.arm, cmd.delta_mm)
        elif kind is CommandKind.DRIVE_EDGE and cmd.node is not None:
            await self._drive_edge(cmd.node)
        else:
            self.events.warning("commands", f"{kind.value} is not available in this mode")

    async def _pause(self, source: str) -> None:
        state = self.tracker.run_state
        if state not in (RunState.STARTING, RunState.RUNNING, RunState.WAITING):
            self.events.warning("commands", f"pause: nothing to pause (the robot is {state})")
            return
        self._paused_from = state
        await self._all_arms(lambda a: a.pause())
        if self.driver is not None:
            self.driver.hold()  # halts the base; a drive in progress goes on after continue
        elif self.devices.platform is not None:
            await self.devices.platform.stop()
        self.tracker.set_state(RunState.PAUSED, f"paused by {source}")

    async def _continue(self) -> None:
        if self.tracker.run_state is not RunState.PAUSED:
            self.events.warning("commands", "continue: the run is not paused")
            return
        await self._all_arms(lambda a: a.resume())
        if self.driver is not None:
            self.driver.release()
        self.tracker.set_state(self._paused_from)

    def _manual(self, on: bool) -> None:
        state = self.tracker.run_state
        if on and state in (RunState.IDLE, RunState.STOPPED, RunState.COMPLETED):
            self.tracker.set_state(RunState.MANUAL, "manual mode: jog an arm, drive one edge")
        elif not on and state is RunState.MANUAL:
            self.tracker.set_state(RunState.IDLE, "manual mode left")
        else:
            self.events.warning(
                "commands", f"manual {'on' if on else 'off'}: not possible while {state.value}"
            )

    async def _jog(self, arm_id: ArmId, delta_mm: tuple[float, float, float]) -> None:
        if self.tracker.run_state is not RunState.MANUAL:
            self.events.warning("commands", "jog: enter manual mode first")
            return
        target = jog_target(self.config, self.devices.arms, arm_id, delta_mm)
        worker = self.workers[arm_id]
        worker.activity = "jog"
        try:
            await self.devices.arms[arm_id].move_to(target, JOG_SPEED_MM_S)
        finally:
            worker.activity = "idle"
            self.guard.place(arm_id, self.devices.arms[arm_id].status().position.x)

    async def _drive_edge(self, goal: str) -> None:
        if self.tracker.run_state is not RunState.MANUAL or self.driver is None:
            self.events.warning("commands", "drive edge: enter manual mode first")
            return
        legs = self.driver.plan(goal).legs
        if legs:
            await self.driver.follow(legs[:1])

    async def _all_arms(self, action: Callable[[Arm], Awaitable[None]]) -> None:
        results = await asyncio.gather(
            *(action(a) for a in self.devices.arms.values()), return_exceptions=True
        )
        for r in results:
            if isinstance(r, Exception):
                self.events.error("arms", str(r))

    def _begin_emergency_stop(self, reason: str) -> None:
        if self._estop_task is not None and not self._estop_task.done():
            return  # one is under way; a second press changes nothing
        self._estop_task = asyncio.get_running_loop().create_task(
            self.emergency_stop(reason), name="emergency-stop"
        )

    async def emergency_stop(self, reason: str) -> None:
        """Quick stop of every axis (the arms' and the station's) and the base at once, whatever
        the robot is doing, then
        cancel the command in progress (Home, Reset, a jog) and end the run; reset needed."""
        # Set first: moves in flight now fail with "quick stop" and must not read as a fault.
        self._estop_reason = reason
        platform = self.devices.platform
        stops: list[Awaitable[object]] = [
            self._all_arms(lambda a: a.quick_stop()),
            self.devices.station.quick_stop(),
        ]
        if platform is not None:
            stops.append(platform.stop())
        await asyncio.gather(*stops, return_exceptions=True)
        self.tracker.set_state(RunState.ESTOPPED, reason)
        self.events.error("safety", reason)
        await self._cancel_command(reason)
        await self._cancel_run(reason, final=RunState.ESTOPPED)

    async def _cancel_command(self, reason: str) -> None:
        """Cancel the command being carried out (Home, Reset, a jog) and halt every axis: a
        drive goes on homing or moving by itself when only its coroutine is cancelled."""
        task = self._command_task
        if task is not None and not task.done():
            self.events.warning("commands", f"command in progress cancelled: {reason}")
            task.cancel()
            await asyncio.wait({task})
            if self._estop_reason is None:  # the emergency stop quick-stopped them already
                await self._safe_halt()

    async def _cancel_run(self, reason: str, final: RunState = RunState.STOPPED) -> None:
        task = self._run_task
        if task is None or task.done():
            return
        if self._closing:  # the run is ending already: let it write its records
            await asyncio.wait({task})
            return
        self._stop_reason = reason
        self._final_state = final
        if final is RunState.STOPPED:
            self.tracker.set_state(RunState.STOPPING, reason)
        task.cancel()
        await asyncio.wait({task})

    async def _reset(self, device: str | None) -> None:
        if self._run_active():
            self.events.warning("commands", "reset: stop the run first")
            return
        for arm_id, arm in self.devices.arms.items():
            if device in (None, arm_id.label):
                await arm.reset()
                await arm.home()
        if device in (None, "station"):
            await self.devices.station.reset()
            await self.devices.station.home()
        for arm_id, arm in self.devices.arms.items():
            self.guard.place(arm_id, arm.status().position.x)
        if self.tracker.run_state in (RunState.ESTOPPED, RunState.FAULTED):
            faulted = self._resume_on_reset
            if faulted is not None and device is not None and not faulted.startswith(device):
                self.events.warning("commands", f"reset {device}: the run waits for {faulted}")
                return
            self._estop_reason = self._resume_on_reset = None
            self.tracker.set_state(RunState.IDLE, "reset: ready to start")
            if faulted is not None and self._resumable is not None:
                self.events.info("coordinator", f"reset after the {faulted} fault: resuming")
                self._start(resume=True)

    async def _home(self) -> None:
        await asyncio.gather(
            *(a.home() for a in self.devices.arms.values()), self.devices.station.home()
        )
        for arm_id, arm in self.devices.arms.items():
            self.guard.place(arm_id, arm.status().position.x)

    # Waiting for punnets ------------------------------------------------------------------------

    def _waiting_for_restock(self, reason: str) -> None:
        if self.tracker.run_state in (RunState.STARTING, RunState.RUNNING):
            self._before_wait = self.tracker.run_state
            self.tracker.set_state(RunState.WAITING, f"{reason}: restock the punnet station")
        for hook in self.options.restock_hooks:
            hook()

    def _restock_done(self) -> None:
        state = self.tracker.run_state
        if state is RunState.WAITING:
            self.tracker.set_state(self._before_wait)
        elif state is RunState.PAUSED and self._paused_from is RunState.WAITING:
            self._paused_from = self._before_wait  # Continue goes back to work, not to waiting

    async def _restock_if_low(self) -> None:
        """Before an image area: with fewer empty punnets on the station than active arms (a
        punnet may fill in the area), drive back to the station and wait there for a restock,
        when the config asks for it; the tour then goes on where it was."""
        stock = self.punnets.stock
        if (
            stock is None
            or stock >= len(self._active_arms())
            or not self.config.punnet_station.return_to_restock
            or self.driver is None
        ):
            return
        station = self.tour.finish
        self.events.info("station", f"{stock} empty punnet(s) left: back to {station} to restock")
        await self.driver.go_to(station)
        self.tracker.base_node = station
        if self.punnets.stock == stock:
            await self.punnets.wait_for_restock(f"{stock} empty punnet(s) left")

    # The harvest --------------------------------------------------------------------------------

    async def _harvest(self) -> None:
        status, reason = "completed", None
        fault_device: str | None = None  # whose incidents did not recover
        self._faults: FaultWatch | None = None
        try:
            await self._open_run()
            self.tracker.set_state(RunState.STARTING, "homing and picking punnets")
            await self._home()
            # A known gripper state to start from: a stop may have left the fingers closed (the
            # firmware reads sunlight and the fingers' IR only with them open).
            await asyncio.gather(
                *(self.devices.grippers[a].set_fingers(True) for a in self._active_arms())
            )
            for arm_id in self._active_arms():
                await self._fetch_punnet(arm_id)
            self.tracker.set_state(RunState.RUNNING)
            async with asyncio.TaskGroup() as tg:
                guard = tg.create_task(
                    watch(
                        self.devices.arms,
                        self.config.rail.safety_distance_mm,
                        self._rail_violation,
                        max_speed_mm_s=self.config.motion.max_velocity_mm_s,
                    ),
                    name="rail-watch",
                )
                self._faults = self._fault_watch()
                faults = tg.create_task(self._faults.run(), name="fault-watch")
                await self._tour()
                guard.cancel()
                faults.cancel()
            await self._finish()
            if self._stopped_early:  # --max-areas: not the whole tour, so it can be resumed
                status, reason = "stopped", f"stopped after {self.areas_done} image area(s)"
                self.tracker.set_state(RunState.STOPPED, reason)
            else:
                self.tracker.set_state(RunState.COMPLETED, "tour completed")
        except asyncio.CancelledError:
            status, reason = "stopped", self._stop_reason or "cancelled"
            self.tracker.set_state(
                RunState.STOPPED if self._final_state is RunState.STOPPED else self._final_state,
                reason,
            )
            await self._safe_halt()
            raise
        except Exception as caught:
            status, reason = self._ended_by(caught)
            if status == "faulted":
                fault_device = getattr(first_fault(caught), "device", None)
            await self._safe_halt()
        finally:
            self._closing = True  # a stop arriving now waits for the records instead of cutting
            try:
                if self._faults is not None:
                    await self._faults.poll_once()  # what the drivers counted since the last poll
                await self.incidents.finish(fault_device, reason or "")
                await self._close_run(status, reason)
            finally:
                self._closing = False

    def _ended_by(self, caught: Exception) -> tuple[str, str]:
        """How an exception ended the run: the emergency stop (its failed moves), a device,
        safety or planning fault, or a bug; the state and event say which."""
        if self._estop_reason is not None:
            self.tracker.set_state(RunState.ESTOPPED, self._estop_reason)
            return "stopped", self._estop_reason
        err = first_fault(caught)
        if err is not None:
            reason = str(err)
        else:  # anything else is a bug: the run still ends as faulted, with the reason
            _LOG.debug("the harvest task failed", exc_info=caught)
            leaf = _first_leaf(caught)
            reason = f"internal error: {type(leaf).__name__}: {leaf}"
        self.tracker.set_state(RunState.FAULTED, reason)
        self.events.error("coordinator", f"run stopped: {reason}")
        if self._waits_for_reset(err):
            self._resume_on_reset = err.device  # type: ignore[union-attr]
            self.events.warning("coordinator", "waiting for reset: Reset resumes the run")
        return "faulted", reason

    def _waits_for_reset(self, err: HarvestbotError | None) -> bool:
        """Whether the operator's Reset is to resume the run this fault ended: only a device's
        fault, with an operator to press it, when the config asks for it."""
        return (
            isinstance(err, DeviceError)
            and self.config.faults.after_device_fault == "wait_for_reset"
            and not self.options.autostart
        )

    def _active_arms(self) -> list[ArmId]:
        return sorted(self.devices.arms)[: self.settings.arms]

    async def _rail_violation(self, gap_mm: float) -> None:
        await self._all_arms(lambda a: a.quick_stop())

    def _fault_watch(self) -> FaultWatch:
        d = self.devices
        sources = [*d.arms.values(), d.station, *d.grippers.values(), d.camera, d.platform]
        watch = FaultWatch(
            d.arms, d.station, self.clock, self.incidents, self._device_fault, sources
        )
        watch.own_stop = lambda: self._estop_reason is not None
        return watch

    async def _device_fault(self, device: str, reason: str) -> None:
        """A fault on any axis, moving or not: quick stop of the faulted arm, halt of the others
        and the base, then the watch raises it into the run (which ends faulted)."""
        arms = self.devices.arms
        await asyncio.gather(
            *(a.quick_stop() if i.label == device else a.pause() for i, a in arms.items()),
            return_exceptions=True,
        )
        if self.devices.platform is not None:
            with contextlib.suppress(HarvestbotError):
                await self.devices.platform.stop()
        self.events.error(device, f"fault: {reason}: arms and base halted", device=device)

    async def _record_incident(self, inc: Incident) -> None:
        if self.store is None or self.run_id is None or inc.ended_s is None:
            return
        rec = IncidentRecord(
            self.run_id,
            inc.device,
            inc.kind,
            inc.started_s,
            inc.ended_s,
            bool(inc.recovered),
            inc.count,
            inc.detail,
        )
        await asyncio.shield(self.store.call(record_incident, self.store.store, rec))

    async def _safe_halt(self) -> None:
        """Leave the hardware safe: halt every axis that still answers, stop the base."""
        await self._all_arms(lambda a: a.pause())
        if self.devices.platform is not None:
            with contextlib.suppress(HarvestbotError):
                await self.devices.platform.stop()

    async def _open_run(self) -> None:
        if self.store is None:
            return
        if not self._closed_abandoned:  # once per process: runs a killed process left open
            self._closed_abandoned = True
            closed = await self.store.call(self.store.store.close_abandoned_runs)
            for run_id in closed:
                self.events.warning(
                    "records", f"run {run_id} was left running by a killed process: stopped"
                )
        self.run_id = await self.store.call(
            self.store.store.start_run,
            robot=self.options.robot,
            source=self.options.source,
            arms=self.settings.arms,
            seed=self.options.seed,
            resumed_from=self._resume_from,
        )
        # Punnets a stopped run left on the grippers are carried into this run's records.
        for arm_id in list(self.punnet_ids):
            self.punnet_ids[arm_id] = await self.store.call(
                self.store.store.punnet_attached, self.run_id, arm_id, self.clock.now()
            )
            self.punnet_berries[arm_id] = 0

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
            for pid in self.punnet_ids.values():  # still on a gripper: released from this run
                await self.store.call(self.store.store.punnet_released, pid, self.clock.now())
            await self.store.call(self.store.store.end_run, self.run_id, status, reason)
        self._resumable = (
            None if status == "completed" else (self.run_id, frozenset(self.done_seqs))
        )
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
            if stop is not None:
                await self._restock_if_low()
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
        self.tracker.area_started(seq)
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
                    detail=r.detail()
                    | ({"swallowed": list(report.swallowed)} if report.swallowed else {}),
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


def _first_leaf(error: BaseException) -> BaseException:
    """The first exception inside ``error`` that is not a group (the one that says what broke)."""
    while isinstance(error, BaseExceptionGroup) and error.exceptions:
        error = error.exceptions[0]
    return error
