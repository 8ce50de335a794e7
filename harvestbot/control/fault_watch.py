"""The fault watch: a device fault is acted on where it happens, not at the arm's next move.

``FaultWatch.run`` follows every arm's status (the CAN arms publish a fault the moment the EMCY,
the faulted statusword, the lost heartbeat or the boot-up arrives, without waiting for the next
40 Hz cycle) and polls the punnet station's health with it. The first fault of any axis, moving
or not (a parked arm, one waiting for the rail, one cutting), calls ``on_fault(device, reason)``
(the coordinator quick-stops the faulted arm and halts the others and the base) and then raises
``DeviceError`` naming the device, axis and reason, which ends the run as faulted.

It also turns what the drivers count (firmware resets, reconnects, corrupt frames, late status
frames, error-frame bursts, stale statuses) into incidents (``control.incidents``): every
recovered fault is an event. A device joins by implementing ``CountsFaults``.

A quick stop the controller itself commanded (emergency stop, rail check) is not a fault here:
whoever commanded it ends the run.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Awaitable, Callable, Sequence
from typing import Protocol, runtime_checkable

from harvestbot.control.incidents import IncidentLog
from harvestbot.core.clock import Clock
from harvestbot.core.errors import DeviceError
from harvestbot.core.types import ArmId, ArmStatus, DeviceHealth
from harvestbot.devices import Arm, PunnetStation

#: The counters are read this often (clock s): incidents open within a quarter second.
COUNTER_POLL_S = 0.25
#: The reason an arm gives after the controller's own quick stop (``CanArm``, ``DirectArm``).
OWN_QUICK_STOP = "quick stop; reset needed"
#: Healths that end the run.
FAULTY = (DeviceHealth.FAULTED, DeviceHealth.OFFLINE)

OnFault = Callable[[str, str], Awaitable[None]]


@runtime_checkable
class CountsFaults(Protocol):
    """A device that counts the faults it recovers from by itself."""

    def fault_counters(self) -> dict[tuple[str, str], int]:
        """(device, kind) -> occurrences since the device was opened (never decreasing)."""
        ...


async def _forever() -> None:
    await asyncio.Event().wait()


def split_reason(reason: str | None) -> tuple[str | None, str]:
    """An arm status reason ``"y: motor blocked ..."`` as (axis, reason)."""
    text = reason or "fault"
    axis, sep, rest = text.partition(": ")
    if sep and axis in ("x", "y", "z"):
        return axis, rest
    return None, text


class FaultWatch:
    """Watches every arm and the station for faults; counts recovered ones as incidents."""

    def __init__(
        self,
        arms: dict[ArmId, Arm],
        station: PunnetStation | None,
        clock: Clock,
        incidents: IncidentLog,
        on_fault: OnFault,
        counters: Sequence[object] = (),
    ) -> None:
        self.arms = arms
        self.station = station
        self.clock = clock
        self.incidents = incidents
        self.on_fault = on_fault
        self.sources = [c for c in counters if isinstance(c, CountsFaults)]
        self._seen: dict[tuple[str, str], int] = {}
        self.fault: DeviceError | None = None
        # True while the controller's own emergency stop is under way: what its quick stops
        # do to the devices (the station reads faulted) is not a fault.
        self.own_stop: Callable[[], bool] = lambda: False

    async def run(self) -> None:
        """Watch until cancelled; raises DeviceError at the first fault (after ``on_fault``)."""
        self._baseline()
        queue: asyncio.Queue[ArmStatus] = asyncio.Queue()
        streams = {arm_id: arm.subscribe() for arm_id, arm in self.arms.items()}
        pumps = [
            asyncio.create_task(self._pump(stream, queue), name=f"fault-watch-{arm_id.label}")
            for arm_id, stream in streams.items()
        ]
        # No counting device (the direct simulation): no poller, so no extra clock events.
        counters = asyncio.create_task(
            self._poll_counters() if self.sources else _forever(), name="fault-watch-counters"
        )
        try:
            for arm in self.arms.values():  # a fault from before the watch started
                await self._check(arm.status())
            while True:
                await self._check(await queue.get())
        finally:
            for task in (*pumps, counters):
                task.cancel()
            await asyncio.gather(*pumps, counters, return_exceptions=True)
            for stream in streams.values():
                close = getattr(stream, "aclose", None)
                if close is not None:
                    with contextlib.suppress(Exception):
                        await close()

    @staticmethod
    async def _pump(stream: AsyncIterator[ArmStatus], queue: asyncio.Queue[ArmStatus]) -> None:
        async for status in stream:
            queue.put_nowait(status)

    async def _check(self, status: ArmStatus) -> None:
        if self.own_stop():
            return
        label = status.arm.label
        if status.health in FAULTY and not (status.fault_reason or "").endswith(OWN_QUICK_STOP):
            axis, reason = split_reason(status.fault_reason)
            await self._fail(DeviceError(label, reason, axis=axis))
        if status.health is DeviceHealth.STALE:
            # Closed by ``close_quiet`` once fresh for a while: a late frame now and then under
            # load is one incident with a count, not two events per frame.
            self.incidents.note(label, "stale_status", status.fault_reason or "")
        station = self.station
        if station is not None and station.health in FAULTY:
            await self._fail(DeviceError("station", f"axis {station.health.value}"))

    async def _fail(self, error: DeviceError) -> None:
        self.fault = error
        where = error.device if error.axis is None else f"{error.device}.{error.axis}"
        self.incidents.note(error.device, "fault", f"{where}: {error.reason}")
        await self.on_fault(error.device, str(error))
        await self.incidents.end(error.device, "fault", recovered=False)
        raise error

    def _baseline(self) -> None:
        for source in self.sources:
            self._seen.update(source.fault_counters())

    async def _poll_counters(self) -> None:
        while True:
            await self.clock.sleep(COUNTER_POLL_S)
            await self.poll_once()

    async def poll_once(self) -> None:
        """Read every counter once: new occurrences open or extend incidents; quiet ones end."""
        for source in self.sources:
            for key, value in source.fault_counters().items():
                new = value - self._seen.get(key, 0)
                self._seen[key] = value
                if new > 0:
                    device, kind = key
                    self.incidents.note(device, kind, f"{value} since start", count=new)
        await self.incidents.close_quiet()
