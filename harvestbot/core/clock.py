"""Time. Everything that waits or stamps goes through a Clock so the simulator can run faster than
real time and tests need not sleep for real.

- ``SystemClock``: the real monotonic clock.
- ``ScaledClock``: real time multiplied by a speed factor (the simulator with wire emulators).
- ``VirtualClock``: time moves only when advanced; sleepers wake in deadline order. ``run_for`` and
  ``advance`` drive it from a test or from the simulator's stepping task.
"""

from __future__ import annotations

import asyncio
import contextlib
import heapq
import itertools
import time
from collections.abc import AsyncIterator
from typing import Protocol


class Clock(Protocol):
    """A source of monotonic time in seconds and of sleeps measured on it."""

    def now(self) -> float:
        """Seconds on this clock (monotonic, arbitrary origin)."""
        ...

    async def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` of this clock's time (cancellable)."""
        ...

    def busy(self) -> contextlib.AbstractAsyncContextManager[None]:
        """Mark work outside the event loop (a worker thread) in progress: a virtual clock does
        not jump ahead while any is. Real clocks ignore it."""
        ...


@contextlib.asynccontextmanager
async def _not_tracked() -> AsyncIterator[None]:
    yield


class SystemClock:
    """The process's monotonic clock."""

    def now(self) -> float:
        """``time.monotonic()``."""
        return time.monotonic()

    async def sleep(self, seconds: float) -> None:
        """``asyncio.sleep``."""
        await asyncio.sleep(max(0.0, seconds))

    def busy(self) -> contextlib.AbstractAsyncContextManager[None]:
        """Real time does not need to know."""
        return _not_tracked()


class ScaledClock:
    """Real time sped up by ``speed`` (2.0 = twice as fast as real time)."""

    def __init__(self, speed: float) -> None:
        if speed <= 0:
            raise ValueError(f"clock speed must be > 0, got {speed}")
        self.speed = speed
        self._origin = time.monotonic()

    def now(self) -> float:
        """Scaled seconds since the clock was made."""
        return (time.monotonic() - self._origin) * self.speed

    async def sleep(self, seconds: float) -> None:
        """Sleep ``seconds / speed`` of real time."""
        await asyncio.sleep(max(0.0, seconds) / self.speed)

    def busy(self) -> contextlib.AbstractAsyncContextManager[None]:
        """Scaled real time does not need to know."""
        return _not_tracked()


class VirtualClock:
    """Simulated time that only moves when advanced.

    Sleepers are futures in a heap keyed by deadline; ``advance`` moves time forward and wakes
    every sleeper whose deadline has passed, in order, yielding to the loop between them so woken
    tasks run at the time they asked for.
    """

    def __init__(self, start: float = 0.0) -> None:
        self._now = start
        self._sleepers: list[tuple[float, int, asyncio.Future[None]]] = []
        self._counter = itertools.count()
        self._busy = 0

    @contextlib.asynccontextmanager
    async def busy(self) -> AsyncIterator[None]:
        """While inside, ``run_free`` does not move time (a worker thread is computing)."""
        self._busy += 1
        try:
            yield
        finally:
            self._busy -= 1

    def now(self) -> float:
        """Current simulated time in seconds."""
        return self._now

    async def sleep(self, seconds: float) -> None:
        """Wait until ``advance`` has moved time by ``seconds``."""
        if seconds <= 0:
            await asyncio.sleep(0)
            return
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        heapq.heappush(self._sleepers, (self._now + seconds, next(self._counter), fut))
        await fut

    @property
    def next_deadline(self) -> float | None:
        """Deadline of the earliest pending sleeper, or None."""
        self._drop_cancelled()
        return self._sleepers[0][0] if self._sleepers else None

    def _drop_cancelled(self) -> None:
        while self._sleepers and self._sleepers[0][2].done():
            heapq.heappop(self._sleepers)

    async def advance(self, seconds: float) -> None:
        """Move time forward by ``seconds``, waking sleepers in deadline order."""
        if seconds < 0:
            raise ValueError("cannot move a clock backwards")
        end = self._now + seconds
        while True:
            self._drop_cancelled()
            if not self._sleepers or self._sleepers[0][0] > end:
                break
            deadline, _, fut = heapq.heappop(self._sleepers)
            self._now = max(self._now, deadline)
            fut.set_result(None)
            await _let_loop_run()
        self._now = end
        await _let_loop_run()

    async def run_until_idle(self, limit_s: float = 3600.0) -> None:
        """Jump from deadline to deadline until nobody sleeps or ``limit_s`` has passed."""
        stop = self._now + limit_s
        await _let_loop_run()
        while (deadline := self.next_deadline) is not None and deadline <= stop:
            await self.advance(deadline - self._now)


async def _let_loop_run(rounds: int = 5) -> None:
    """Give woken tasks a few loop iterations to run before time moves again."""
    for _ in range(rounds):
        await asyncio.sleep(0)


#: How long ``run_free`` waits in real time when nothing can move (a thread is busy).
_REAL_POLL_S = 0.0002


async def run_free(clock: VirtualClock, *, idle_rounds: int = 8) -> None:
    """Drive a VirtualClock as fast as the machine allows ("--speed max").

    Whenever the loop has run ``idle_rounds`` iterations with nothing left to do and no work is
    marked ``busy``, time jumps to the earliest sleeper's deadline. Everything that waits must
    wait on this clock or inside ``clock.busy()``; real IO that is not marked would be skipped
    over. Runs until cancelled.
    """
    while True:
        await _let_loop_run(idle_rounds)
        deadline = clock.next_deadline
        if clock._busy or deadline is None:
            await asyncio.sleep(_REAL_POLL_S)
            continue
        await clock.advance(max(0.0, deadline - clock.now()))
