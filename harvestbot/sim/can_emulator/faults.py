"""Fault injection for the emulated CAN drives: dropped or delayed frames, a fault on command,
a silent node, stalls. Bus error frames are sent by ``EmulatedCanHardware.send_error_frames``.

Every injection is explicit (a test or the simulator asks for it); random drops use a seeded RNG,
so a run is reproducible.
"""

from __future__ import annotations

import asyncio
import random
from collections.abc import Callable
from dataclasses import dataclass

from harvestbot.core.clock import Clock
from harvestbot.drivers.can import codec


@dataclass
class _Drop:
    node: int
    function: int | None  # COB-ID function code (e.g. codec.TPDO1_BASE); None = any
    count: int  # frames still to drop; -1 = forever
    incoming: bool


class FaultInjector:
    """Decides, frame by frame, what the emulated wire does wrong."""

    def __init__(self, seed: int = 0, clock: Clock | None = None) -> None:
        self.rng = random.Random(seed)
        #: Delays are measured on this clock (the simulation's; None: real time).
        self.clock = clock
        self._drops: list[_Drop] = []
        self._delays: dict[tuple[int, int | None], float] = {}
        self._silent: set[int] = set()
        self._stalled: set[int] = set()
        self._drop_probability: dict[int, float] = {}
        self._handles: set[asyncio.TimerHandle | asyncio.Task[None]] = set()
        self.dropped = 0
        self.delayed = 0

    # --- configuration (what tests call) ---------------------------------------------------------
    def drop(
        self, node: int, function: int | None = None, count: int = 1, *, incoming: bool = False
    ) -> None:
        """Drop the next ``count`` frames a node sends (or, ``incoming``, receives) with this
        function code; ``count=-1`` drops them until ``clear()``."""
        self._drops.append(_Drop(node, function, count, incoming))

    def drop_randomly(self, node: int, probability: float) -> None:
        """Drop each frame the node sends with ``probability`` (seeded)."""
        self._drop_probability[node] = probability

    def delay(self, node: int, seconds: float, function: int | None = None) -> None:
        """Delay frames the node sends (real seconds: wire latency does not scale)."""
        self._delays[(node, function)] = seconds

    def silence(self, node: int, silent: bool = True) -> None:
        """A silent node neither sends nor receives (unplugged, or its CAN controller bus-off)."""
        if silent:
            self._silent.add(node)
        else:
            self._silent.discard(node)

    def stall(self, node: int, stalled: bool = True) -> None:
        """Mechanically block the axis of ``node``."""
        if stalled:
            self._stalled.add(node)
        else:
            self._stalled.discard(node)

    def clear(self) -> None:
        """Remove every injection (stalls included)."""
        self._drops.clear()
        self._delays.clear()
        self._silent.clear()
        self._stalled.clear()
        self._drop_probability.clear()

    # --- queries (what the emulator calls) -------------------------------------------------------
    def is_stalled(self, node: int) -> bool:
        """True while ``node``'s axis is blocked."""
        return node in self._stalled

    def incoming(self, node: int, frame: codec.Frame) -> bool:
        """Whether a frame reaches ``node``."""
        if node in self._silent:
            return False
        return not self._take_drop(node, frame, incoming=True)

    def outgoing(self, node: int, frame: codec.Frame) -> float | None:
        """None to drop the frame ``node`` sends, else the delay (s) before it goes out."""
        if node in self._silent or self._take_drop(node, frame, incoming=False):
            return None
        p = self._drop_probability.get(node, 0.0)
        if p and self.rng.random() < p:
            self.dropped += 1
            return None
        delay = self._delays.get((node, frame.function), self._delays.get((node, None), 0.0))
        if delay:
            self.delayed += 1
        return delay

    def _take_drop(self, node: int, frame: codec.Frame, *, incoming: bool) -> bool:
        for d in self._drops:
            if d.node != node or d.incoming != incoming or d.count == 0:
                continue
            if d.function is not None and d.function != frame.function:
                continue
            if d.count > 0:
                d.count -= 1
            self.dropped += 1
            return True
        return False

    # --- delayed sends ---------------------------------------------------------------------------
    def later(self, delay_s: float, action: Callable[[], None]) -> None:
        """Run ``action`` after ``delay_s`` seconds (of ``clock``, or real) on the running loop."""
        loop = asyncio.get_running_loop()
        clock = self.clock
        if clock is not None:

            async def wait_then_run() -> None:
                await clock.sleep(delay_s)
                self._handles.discard(task)
                action()

            task = loop.create_task(wait_then_run(), name="can-fault-delay")
            self._handles.add(task)
            return
        handle: asyncio.TimerHandle | None = None

        def run() -> None:
            if handle is not None:
                self._handles.discard(handle)
            action()

        handle = loop.call_later(delay_s, run)
        self._handles.add(handle)

    def cancel_delayed(self) -> None:
        """Forget every delayed frame (on shutdown)."""
        for handle in self._handles:
            handle.cancel()
        self._handles.clear()
