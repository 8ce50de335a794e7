"""Punnet handling (paper section 7.1): picking an empty punnet from the station with sensor
verification, and swapping a full one.

The station is one lifting axis under the arms' park positions; the station is shared, so a
lock serialises the arms' visits. A punnet is verified by the gripper's punnet-attached sensor.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from harvestbot.control.events import EventLog
from harvestbot.control.picker import ArmWorker
from harvestbot.core.clock import Clock
from harvestbot.core.errors import DeviceError
from harvestbot.devices import PunnetStation

#: A punnet whose berry-amount sensors read at least this fill is swapped (section 7.1).
FULL_FRACTION = 1.0
#: Attempts at attaching a punnet before the arm is reported faulty.
ATTACH_ATTEMPTS = 2


class PunnetHandler:
    """Fetches and swaps punnets for the arms at the shared station."""

    def __init__(
        self,
        station: PunnetStation,
        clock: Clock,
        events: EventLog,
        capacity: int | None = None,
    ) -> None:
        self.station = station
        self.clock = clock
        self.events = events
        # Empty punnets loaded on the station at start (None: not counted); the station has no
        # stock sensor, so the handler counts what it takes.
        self.capacity = capacity
        self.taken = 0
        self._lock = asyncio.Lock()
        self._restocked = asyncio.Event()
        self.swaps = 0
        self.filled = 0
        self.restocks = 0
        # Told when an arm starts and stops waiting for a restock (the coordinator's WAITING).
        self.on_wait: Callable[[str], None] | None = None
        self.on_restocked: Callable[[], None] | None = None

    @property
    def stock(self) -> int | None:
        """Empty punnets left on the station (None: not counted)."""
        return None if self.capacity is None else self.capacity - self.taken

    def restock(self, by: str) -> None:
        """Somebody loaded the station full of empty punnets again."""
        self.taken = 0
        self.restocks += 1
        self.events.info("station", f"restocked by {by}: {self.capacity} empty punnets")
        self._restocked.set()

    async def wait_for_restock(self, reason: str) -> None:
        """Wait (however long it takes) until ``restock`` is called."""
        self._restocked.clear()
        self.events.warning("station", f"{reason}: waiting for a restock")
        if self.on_wait is not None:
            self.on_wait(reason)
        await self._restocked.wait()
        if self.on_restocked is not None:
            self.on_restocked()

    async def fetch(self, worker: ArmWorker) -> None:
        """Park the arm over the station, lift the station, close the clamps, verify. An empty
        station is no fault: the arm waits for a restock first."""
        while True:
            async with self._lock:  # the stock is read and taken under the lock: two arms
                if self.stock is None or self.stock > 0:
                    await self._attach(worker)
                    return
            worker.activity = "wait"
            await self.wait_for_restock(f"no empty punnet left for {worker.label}")

    async def _attach(self, worker: ArmWorker) -> None:
        await worker.park()
        worker.activity = "punnet"
        for attempt in range(1, ATTACH_ATTEMPTS + 1):
            await worker.gripper.set_clamps(True)
            await self.station.up()
            await worker.gripper.set_clamps(False)
            await self.station.down()
            if (await worker.gripper.punnet()).attached:
                self.taken += 1
                self.events.info(worker.label, "punnet attached")
                worker.activity = "idle"
                return
            self.events.warning(worker.label, f"punnet not attached (attempt {attempt})")
        raise DeviceError(f"gripper{int(worker.arm_id)}", "punnet not attached after retries")

    async def release(self, worker: ArmWorker) -> None:
        """Put the arm's punnet back on the station."""
        async with self._lock:
            await worker.park()
            worker.activity = "punnet"
            await self.station.up()
            await worker.gripper.set_clamps(True)
            await self.station.down()
            await worker.gripper.set_clamps(False)
            worker.activity = "idle"

    async def swap_if_full(self, worker: ArmWorker, fill_fraction: float | None) -> bool:
        """After a pick: when the punnet is full, return it and fetch an empty one."""
        if fill_fraction is None or fill_fraction < FULL_FRACTION:
            return False
        self.events.info(worker.label, f"punnet full ({fill_fraction:.0%}): swapping")
        self.filled += 1
        await self.release(worker)
        await self.fetch(worker)
        self.swaps += 1
        return True
