"""What crosses between the controller and its observers (the console, records, the CLI).

Observers read frozen ``Event``s and snapshots and send ``Command``s through the controller's
command queue; they never call a driver or mutate controller state.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol

import numpy as np
import numpy.typing as npt

from harvestbot.core.types import ArmId


class CommandKind(StrEnum):
    """Everything an operator (console or CLI) may ask of the running robot."""

    START = "start"
    PAUSE = "pause"
    CONTINUE = "continue"
    STOP = "stop"
    EMERGENCY_STOP = "emergency_stop"
    HOME = "home"
    RESET = "reset"  # reset a faulted device, named by ``device``
    SET_ARMS = "set_arms"  # one-arm or two-arm mode, ``arms`` = 1 or 2
    MANUAL = "manual"  # enter (``on`` True) or leave manual mode
    JOG = "jog"  # manual: move ``arm`` by ``delta_mm`` (x, y, z)
    DRIVE_EDGE = "drive_edge"  # manual: drive the base one edge towards ``node``
    LOAD_SCENE = "load_scene"  # simulation only: the scene or farm to run, ``path``
    RESTOCK = "restock"  # the operator loaded empty punnets on the station


@dataclass(frozen=True, slots=True)
class Command:
    """One operator request; fields beyond ``kind`` are used only by the kinds that need them."""

    kind: CommandKind
    source: str = "cli"
    device: str | None = None
    arm: ArmId | None = None
    arms: int | None = None
    on: bool | None = None
    delta_mm: tuple[float, float, float] | None = None
    node: str | None = None
    path: str | None = None
    # START only: True continues the stopped run, False begins a new one, None resumes when there
    # is a stopped run to resume (the console says which before the operator presses).
    resume: bool | None = None


class EventLevel(StrEnum):
    """Severity of an event in the operator's log."""

    INFO = "info"
    WARNING = "warning"
    ERROR = "error"


@dataclass(frozen=True, slots=True)
class Event:
    """A line in the event log: when (Clock seconds), how serious, which device or task, what."""

    time_s: float
    level: EventLevel
    source: str
    message: str
    data: dict[str, float | int | str | bool | None] = field(default_factory=dict)


class RunState(StrEnum):
    """Where the harvest run is in its lifecycle (shown at the top of the console)."""

    IDLE = "idle"  # started, waiting for the operator's start
    STARTING = "starting"  # homing, picking punnets
    RUNNING = "running"
    PAUSED = "paused"
    WAITING = "waiting"  # for the operator or a restock of the punnet station; ``message`` says
    MANUAL = "manual"  # the joystick fallback: jog one arm, drive one edge at a time
    STOPPING = "stopping"
    STOPPED = "stopped"  # stopped by the operator or a signal, safely
    ESTOPPED = "estopped"  # emergency stop: every axis quick-stopped, reset needed
    FAULTED = "faulted"  # a device fault stopped the run; the reason is in ``message``
    COMPLETED = "completed"


#: The run lifecycle every observer shares (docs/harvest.md "Run lifecycle"): the states each
#: state may go to. An emergency stop and a fault may come from anywhere.
RUN_TRANSITIONS: dict[RunState, frozenset[RunState]] = {
    RunState.IDLE: frozenset({RunState.STARTING, RunState.MANUAL}),
    RunState.STARTING: frozenset(
        {RunState.RUNNING, RunState.PAUSED, RunState.WAITING, RunState.STOPPING}
    ),
    RunState.RUNNING: frozenset(
        {
            RunState.PAUSED,
            RunState.WAITING,
            RunState.STOPPING,
            RunState.STOPPED,
            RunState.COMPLETED,
        }
    ),
    RunState.PAUSED: frozenset(
        {RunState.RUNNING, RunState.STARTING, RunState.WAITING, RunState.STOPPING}
    ),
    RunState.WAITING: frozenset(
        {RunState.STARTING, RunState.RUNNING, RunState.PAUSED, RunState.STOPPING}
    ),
    RunState.STOPPING: frozenset({RunState.STOPPED}),
    RunState.STOPPED: frozenset({RunState.STARTING, RunState.MANUAL, RunState.IDLE}),
    RunState.COMPLETED: frozenset({RunState.STARTING, RunState.MANUAL, RunState.IDLE}),
    RunState.FAULTED: frozenset({RunState.IDLE}),
    RunState.ESTOPPED: frozenset({RunState.IDLE}),
    RunState.MANUAL: frozenset({RunState.IDLE}),
}
#: States with a run in progress.
ACTIVE_STATES = frozenset(
    {RunState.STARTING, RunState.RUNNING, RunState.PAUSED, RunState.WAITING, RunState.STOPPING}
)


class IllegalTransition(ValueError):
    """A run-state change the lifecycle does not allow (a controller bug, never operator input)."""


def check_transition(old: RunState, new: RunState) -> None:
    """Raise ``IllegalTransition`` unless the lifecycle allows ``old -> new``."""
    if new in (RunState.ESTOPPED, RunState.FAULTED) or new is old:
        return
    if new not in RUN_TRANSITIONS[old]:
        raise IllegalTransition(f"run state {old.value} -> {new.value} is not allowed")


class TargetState(StrEnum):
    """What became of a perceived target in the current image area."""

    PENDING = "pending"
    ACTIVE = "active"  # an arm is picking it now
    PICKED = "picked"
    FAILED = "failed"  # failed twice, or failed once and no second attempt is possible
    RETRY = "retry"  # failed once, waits for its second attempt
    SKIPPED = "skipped"  # unreachable or not attempted


@dataclass(frozen=True, slots=True)
class TargetView:
    """One target of the current image area as the console draws it (arm frame, mm)."""

    key: str
    arm: ArmId | None
    position_mm: tuple[float, float, float]
    diameter_mm: float
    state: TargetState
    attempts: int = 0
    # The twelve block occupancies (top then bottom, BlockName order) and the planned gripper
    # path from the start point through P, O, M to the swallow lift.
    blocks_top: tuple[bool, ...] = ()
    blocks_bottom: tuple[bool, ...] = ()
    path_mm: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True, slots=True)
class ArmView:
    """One arm: its 40 Hz status and what it is doing."""

    arm: ArmId
    position_mm: tuple[float, float, float]
    speed_mm_s: float
    health: str
    fault_reason: str | None
    activity: str  # idle, approach, push, search, scan, cut, punnet, park, wait, jog
    target_key: str | None
    punnet_fill: float
    picked: int


@dataclass(frozen=True, slots=True)
class Counters:
    """The numbers the operator watches."""

    picked: int = 0
    targets: int = 0
    attempts: int = 0
    first_attempt_rate: float | None = None  # fraction 0-1 of targets picked at the first try
    two_attempt_rate: float | None = None  # fraction 0-1 picked within two attempts
    seconds_per_berry: dict[str, float] = field(default_factory=dict)
    punnets_filled: int = 0
    sunlight: float | None = None
    thresholds: dict[str, float] = field(default_factory=dict)
    image_areas: int = 0
    interrupted: int = 0  # attempts a stop cut short (not in the rates)


@dataclass(frozen=True, slots=True)
class Progress:
    """How far the run has got along its tour, and what is left (what the operator asks first).

    ``expected`` and ``remaining_s`` are extrapolated from the image areas done so far (the robot
    cannot know the berries of areas it has not seen); None until one area is done."""

    row: int  # 1-based position of the current row in the tour, 0 before the first area
    rows: int
    row_name: str | None
    area: int  # 1-based position of the current image area in the tour, 0 before the first
    areas: int
    areas_done: int  # including areas a resumed run did before
    done_nodes: tuple[str, ...]  # the map nodes of the image areas done
    picked: int
    attempted: int  # targets attempted at least once
    expected: int | None  # targets the whole tour should give, extrapolated
    punnets: int  # punnets filled this run
    elapsed_s: float  # run time on the controller's clock since Start
    remaining_s: float | None  # extrapolated run time left

    def line(self) -> str:
        """The figures in one line (the headless progress line; the console shows the same)."""
        row = f"row {self.row} of {self.rows}" if self.row else f"{self.rows} row(s)"
        if self.row_name:
            row += f" ({self.row_name})"
        area = f"image area {self.area} of {self.areas}" if self.area else f"{self.areas} areas"
        expected = "" if self.expected is None else f", ~{self.expected} expected"
        left = "" if self.remaining_s is None else f", ~{clock(self.remaining_s)} left"
        return (
            f"{row} · {area} ({self.areas_done} done) · {self.picked} picked of "
            f"{self.attempted} attempted{expected} · {self.punnets} punnet(s) filled · "
            f"run time {clock(self.elapsed_s)}{left}"
        )


def clock(seconds: float) -> str:
    """A duration as h:mm:ss, or m:ss under an hour."""
    s = max(0, round(seconds))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


@dataclass(frozen=True, slots=True)
class Snapshot:
    """Everything an observer may know about the robot at one moment. Immutable: observers can
    keep it, compare it or render it from another thread without locks."""

    time_s: float
    run_state: RunState
    message: str
    arms_mode: int
    arms: tuple[ArmView, ...]
    devices: dict[str, str]  # device name -> normal / paused / faulted: reason / offline
    counters: Counters
    targets: tuple[TargetView, ...]
    base_pose: tuple[float, float, float]  # x_m, y_m, yaw_rad (world frame)
    base_node: str | None
    tour_ahead: tuple[str, ...]
    rail_gap_mm: float | None  # x distance between the arms' carriages
    rail_violation: bool
    cycle_times: tuple[tuple[float, int, float], ...]  # (time_s, arm, seconds per pick)
    events: tuple[Event, ...]  # the newest events, oldest first
    frame_id: int | None = None
    # time.monotonic() when the snapshot was taken (``time_s`` is on the controller's clock, which
    # in simulation runs faster than real time): observers measure their latency against it.
    sampled_at_s: float | None = None
    run_id: int | None = None  # the records' run id of the current (or last) run
    # What Start would resume ("run 3: 12 of 40 image areas done"), None when Start begins anew.
    resumable: str | None = None
    # A device fault ended the run and the config waits for reset: Reset itself resumes it.
    resumes_on_reset: bool = False
    progress: Progress | None = None
    # time.time() when the snapshot was taken and, per event in ``events``, when it was logged:
    # the console shows wall-clock times beside run times (``time_s`` may run faster in simulation).
    wall_time_s: float | None = None
    event_wall_s: tuple[float | None, ...] = ()
    run_started_s: float | None = None  # controller clock at the run's Start
    # Controller-clock seconds per real second over the last few seconds: the speed a
    # simulation actually reaches (1.0 on the real robot; None before it is known).
    speed: float | None = None


@dataclass(frozen=True, slots=True)
class BerryView:
    """A berry of the world as the console draws it. On the real robot only perceived berries
    exist; in simulation the world's berries with their true ripeness and state."""

    berry_id: str
    position_mm: tuple[float, float, float]  # row frame (SceneView.base_offset_mm)
    diameter_mm: float
    ripeness: float
    state: str  # hanging, target, picked, failed, skipped
    anchor_mm: tuple[float, float, float] | None = None  # where the peduncle joins the plant


@dataclass(frozen=True, slots=True)
class BoxView:
    """An axis-aligned box in the row frame (mm): the gutter, the punnet station."""

    name: str
    center_mm: tuple[float, float, float]
    size_mm: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class PlantView:
    """A plant of the world as the console draws it: its crown and leaf centres (row frame, mm)."""

    plant_id: str
    crown_mm: tuple[float, float, float]
    leaves_mm: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True, slots=True)
class MapView:
    """The topological map for the base view (world frame, metres)."""

    nodes: tuple[tuple[str, float, float, str], ...]  # name, x_m, y_m, kind
    edges: tuple[tuple[str, str, str], ...]  # from, to, action
    rows: tuple[tuple[str, str, str], ...] = ()  # row name, start node, end node


@dataclass(frozen=True, slots=True)
class SceneView:
    """What changes slowly: the plants of the row and the map. ``version`` increases whenever
    any of it changes, so observers look again only then (and redraw only the parts that did).

    Boxes, berries and plants are in the row frame: ``x_arm = x_row - base_offset_mm``
    (docs/conventions.md), so the base driving along the row changes only ``base_offset_mm``."""

    version: int
    boxes: tuple[BoxView, ...]
    berries: tuple[BerryView, ...]
    map: MapView
    plants: tuple[PlantView, ...] = ()
    base_offset_mm: float = 0.0


@dataclass(frozen=True, slots=True, eq=False)
class FrameView:
    """The newest camera image (BGR, possibly downscaled) with the detections drawn from it and a
    decimated point cloud in the arm frame (N x 3 mm, N x 3 uint8 RGB)."""

    frame_id: int
    time_s: float
    image_bgr: npt.NDArray[np.uint8]
    scale: float  # image pixels per original pixel
    # (bbox (x0, y0, x1, y1) in original pixels as core.Detection.bbox_px, score)
    detections: tuple[tuple[tuple[int, int, int, int], float], ...]
    points_mm: npt.NDArray[np.float32]
    colors_rgb: npt.NDArray[np.uint8]


class RobotLink(Protocol):
    """The console's only handle on the robot. Safe to call from any thread."""

    def snapshot(self) -> Snapshot:
        """The newest snapshot (never blocks)."""
        ...

    def scene(self) -> SceneView:
        """The newest scene view (never blocks)."""
        ...

    def frame(self) -> FrameView | None:
        """The newest camera frame, if any (never blocks)."""
        ...

    def send(self, command: Command) -> None:
        """Queue a command for the controller (thread-safe; never runs it in the caller)."""
        ...
