"""What crosses between the controller and its observers (the console, records, the CLI).

Observers read frozen ``Event``s and snapshots and send ``Command``s through the controller's
command queue; they never call a driver or mutate controller state.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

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
