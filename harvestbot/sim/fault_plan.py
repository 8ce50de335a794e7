"""Faults injected into a simulated run on a schedule: ``camera-stall:3@1`` stalls the camera for
3 simulated seconds when the base arrives at the second image area (areas count from 0).

A plan is a comma-separated list of ``KIND[:ARG]@AREA``:

| kind | arg | what |
|---|---|---|
| ``camera-stall`` | seconds | the camera delivers no frame for that long |
| ``gripper-reset`` | arm (1, 2) | that gripper's firmware resets (wire path) |
| ``gripper-unplug`` | arm | its serial port vanishes and comes back after 0.3 s real (wire) |
| ``gripper-garbage`` | arm | 64 bytes of line noise to the driver (wire) |
| ``drive-emcy`` | ``arm2.y`` | that drive faults (EMCY 0x1000; wire) |
| ``drive-silence`` | ``arm1.x`` | that drive stops sending and receiving for good (wire) |
| ``can-errors`` | count | that many CAN error frames (wire) |
| ``status-drop`` | ``arm1.x`` | that drive's next 5 status frames are lost (wire) |

``FaultPlan.hook(...)`` gives the coroutine the coordinator calls at every image stop
(``RunOptions.hooks``); faults that last (a stall) run in a task of their own on the clock, so the
harvest meets them as it would in the field.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from harvestbot.core.clock import Clock
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import ArmId, Axis
from harvestbot.drivers.can.codec import TPDO2_BASE
from harvestbot.navigation.tour import ImageStop

#: Real seconds an unplugged gripper port stays away (within the driver's reconnect timeout).
UNPLUG_S = 0.3
#: Bytes of line noise a ``gripper-garbage`` fault sends.
GARBAGE_BYTES = 64
#: EMCY code of an injected drive fault (generic error).
INJECTED_EMCY = 0x1000

KINDS = (
    "camera-stall",
    "gripper-reset",
    "gripper-unplug",
    "gripper-garbage",
    "drive-emcy",
    "drive-silence",
    "can-errors",
    "status-drop",
)
#: Status frames (TPDO2) a ``status-drop`` fault loses.
DROPPED_STATUS_FRAMES = 5
#: Kinds that need the wire emulators.
WIRE_KINDS = frozenset(KINDS) - {"camera-stall"}


@dataclass(frozen=True, slots=True)
class Fault:
    """One scheduled fault."""

    kind: str
    arg: str
    area: int


@dataclass
class FaultPlan:
    """The faults of one run, and what was injected so far."""

    faults: tuple[Fault, ...]
    injected: list[tuple[float, Fault]] = field(default_factory=list)
    _tasks: set[asyncio.Task[None]] = field(default_factory=set)

    @classmethod
    def parse(cls, text: str, *, key: str = "--inject") -> FaultPlan:
        """``KIND[:ARG]@AREA,...``; a ConfigurationError names the bad item and what is
        expected."""
        faults = []
        for item in filter(None, (s.strip() for s in text.split(","))):
            head, at, area = item.partition("@")
            kind, _, arg = head.partition(":")
            if kind not in KINDS or not at or not area.isdigit():
                raise ConfigurationError(
                    f"{item!r}: expected KIND[:ARG]@AREA with KIND one of {', '.join(KINDS)} "
                    "and AREA an image-area number (0 = the first)",
                    key=key,
                )
            _check_arg(kind, arg, item, key)
            faults.append(Fault(kind, arg, int(area)))
        return cls(tuple(faults))

    def hook(
        self,
        clock: Clock,
        *,
        camera: Any = None,
        can: Any = None,
        links: Mapping[ArmId, Any] | None = None,
    ) -> Callable[[ImageStop], Awaitable[None]]:
        """The image-stop hook that injects the faults of each area as the base arrives there
        (``camera``: a SimCamera; ``can``: EmulatedCanHardware; ``links``: the PtyLinks)."""
        seen = [0]
        tasks = self._tasks

        async def arrive(_stop: ImageStop) -> None:
            area = seen[0]
            seen[0] += 1
            for fault in self.faults:
                if fault.area != area:
                    continue
                self.injected.append((clock.now(), fault))
                if fault.kind == "camera-stall":
                    task = asyncio.get_running_loop().create_task(
                        _stall(camera, clock, float(fault.arg)), name="fault-camera-stall"
                    )
                    tasks.add(task)
                    task.add_done_callback(tasks.discard)
                else:
                    await _wire_fault(fault, clock, can, links or {})

        return arrive

    async def cancel(self) -> None:
        """End the faults still running (a stall that outlasts the run)."""
        for task in list(self._tasks):
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)


def _check_arg(kind: str, arg: str, item: str, key: str) -> None:
    ok = {
        "camera-stall": lambda a: _is_number(a) and float(a) > 0,
        "gripper-reset": lambda a: a in ("1", "2"),
        "gripper-unplug": lambda a: a in ("1", "2"),
        "gripper-garbage": lambda a: a in ("1", "2"),
        "drive-emcy": _is_axis,
        "drive-silence": _is_axis,
        "status-drop": _is_axis,
        "can-errors": lambda a: a.isdigit() and int(a) > 0,
    }[kind](arg)
    if not ok:
        what = {
            "camera-stall": "seconds > 0",
            "can-errors": "a count > 0",
            "drive-emcy": "an axis like arm2.y",
            "drive-silence": "an axis like arm1.x",
            "status-drop": "an axis like arm1.x",
        }.get(kind, "an arm, 1 or 2")
        raise ConfigurationError(f"{item!r}: {kind} takes {what}", key=key)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _is_axis(text: str) -> bool:
    arm, _, axis = text.partition(".")
    return arm in ("arm1", "arm2") and axis in ("x", "y", "z")


async def _stall(camera: Any, clock: Clock, seconds: float) -> None:
    camera.stalled = True
    try:
        await clock.sleep(seconds)
    finally:
        camera.stalled = False


async def _wire_fault(fault: Fault, clock: Clock, can: Any, links: Mapping[ArmId, Any]) -> None:
    if fault.kind.startswith("gripper-"):
        link = links.get(ArmId(int(fault.arg)))
        if link is None:
            raise ConfigurationError(f"{fault.kind} needs the wire path", key="--inject")
        if fault.kind == "gripper-reset":
            link.firmware.reset()
        elif fault.kind == "gripper-unplug":
            await link.unplug(replug_after_s=UNPLUG_S)
        else:
            link.firmware.inject_garbage(GARBAGE_BYTES)
        return
    if can is None:
        raise ConfigurationError(f"{fault.kind} needs the wire path", key="--inject")
    if fault.kind == "can-errors":
        can.send_error_frames(int(fault.arg))
        return
    arm, _, axis = fault.arg.partition(".")
    drive = can.drive(ArmId(int(arm[-1])), Axis(axis))
    if fault.kind == "drive-emcy":
        drive.fault(INJECTED_EMCY, clock.now())
    elif fault.kind == "status-drop":
        can.faults.drop(drive.node, TPDO2_BASE, count=DROPPED_STATUS_FRAMES)
    else:
        can.faults.silence(drive.node)
