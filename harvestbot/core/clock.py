"""Time. Everything that waits or stamps goes through a Clock so the simulator can run faster than
real time and tests need not sleep for real.

- ``SystemClock``: the real monotonic clock.
- ``ScaledClock``: real time multiplied by a speed factor (the simulator with wire emulators).
- ``VirtualClock``: time moves only when advanced; sleepers wake in deadline order. ``advance``
  and ``run_until_idle`` drive it from a test; ``run_free`` (``--speed max``) moves it whenever
  the event loop has nothing left to run at the current instant.
"""

from __future__ import annotations

import asyncio
import contextlib
import heapq
import itertools
import logging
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

    Sleepers are futures in a heap keyed by deadline (ties in the order they went to sleep).
    ``advance`` moves time forward and wakes every sleeper whose deadline has passed, in order,
    yielding to the loop between them so woken tasks run at the time they asked for;
    ``run_free`` moves it whenever the event loop has nothing left to run.
    """

    def __init__(self, start: float = 0.0) -> None:
        self._now = start
        self._sleepers: list[tuple[float, int, asyncio.Future[None]]] = []
        self._counter = itertools.count()
        self._busy = 0
        # Resolved when run_free, waiting because it could not move time, may be able to now.
        self._kick: asyncio.Future[None] | None = None

    @contextlib.asynccontextmanager
    async def busy(self) -> AsyncIterator[None]:
        """While inside, ``run_free`` does not move time (a worker thread is computing)."""
        self._busy += 1
        try:
            yield
        finally:
            self._busy -= 1
            if not self._busy:
                self._wake_driver()

    def now(self) -> float:
        """Current simulated time in seconds."""
        return self._now

    async def sleep(self, seconds: float) -> None:
        """Wait until time has moved by ``seconds``; ``<= 0`` only yields to the loop once (a
        task that waits for time to pass must sleep a positive time, or time never moves)."""
        if seconds <= 0:
            await asyncio.sleep(0)
            return
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        heapq.heappush(self._sleepers, (self._now + seconds, next(self._counter), fut))
        if self._kick is not None:
            self._wake_driver()
        await fut

    @property
    def next_deadline(self) -> float | None:
        """Deadline of the earliest pending sleeper, or None."""
        self._drop_cancelled()
        return self._sleepers[0][0] if self._sleepers else None

    def _drop_cancelled(self) -> None:
        while self._sleepers and self._sleepers[0][2].done():
            heapq.heappop(self._sleepers)

    def _wake_driver(self) -> None:
        if self._kick is not None and not self._kick.done():
            self._kick.set_result(None)

    async def _wait_for_work(self) -> None:
        """Until a sleeper arrives or busy work ends (run_free has nothing to move time for)."""
        self._kick = asyncio.get_running_loop().create_future()
        try:
            await self._kick
        finally:
            self._kick = None

    def _wake_earliest(self) -> None:
        """Move time to the earliest deadline and wake the sleeper(s) waiting for it, in the
        order they went to sleep (their first steps run in that order in one loop iteration)."""
        self._drop_cancelled()
        if not self._sleepers:
            return
        deadline = self._sleepers[0][0]
        self._now = max(self._now, deadline)
        while self._sleepers and self._sleepers[0][0] <= deadline:
            fut = heapq.heappop(self._sleepers)[2]
            if not fut.done():
                fut.set_result(None)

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


#: Loop iterations run_free waits without seeing the loop idle before it moves time anyway (a
#: task spinning on ``sleep(0)`` would otherwise stop simulated time for ever).
MAX_SETTLE_ROUNDS = 10_000
#: Without a way to see the loop's ready queue (not CPython's loop), iterations per time jump.
BLIND_ROUNDS = 8

_log = logging.getLogger(__name__)


async def _settle(loop: asyncio.AbstractEventLoop) -> bool:
    """Yield until nothing else in the loop is ready to run; False when it never got there.

    CPython's event loop keeps its runnable callbacks in ``_ready`` and its timers in the heap
    ``_scheduled``; while this task runs, the queue holds only the others' (what is left of this
    iteration and what it scheduled). Empty, with no timer due, means every task woken at this
    instant has done all it can before time moves on. Another loop (no ``_ready``) gets the
    fixed BLIND_ROUNDS.
    """
    ready = getattr(loop, "_ready", None)
    timers = getattr(loop, "_scheduled", None)
    if ready is None or timers is None:
        await _let_loop_run(BLIND_ROUNDS)
        return True
    for _ in range(MAX_SETTLE_ROUNDS):
        await asyncio.sleep(0)
        if not ready and not (timers and timers[0].when() <= loop.time()):
            return True
    return False


async def run_free(clock: VirtualClock) -> None:
    """Drive a VirtualClock as fast as the machine allows ("--speed max").

    Whenever the loop has nothing left to run and no work is marked ``busy``, time jumps to the
    earliest sleeper's deadline and every sleeper due then is woken (in the order they went to
    sleep). Everything that waits must wait on this clock or inside ``clock.busy()``; real IO
    that is not marked would be skipped over. Runs until cancelled.
    """
    loop = asyncio.get_running_loop()
    warned = False
    while True:
        if not await _settle(loop) and not warned:
            warned = True
            _log.warning(
                "virtual clock: the event loop did not go idle in %d iterations (a task "
                "spinning on sleep(0)?); time moves on regardless",
                MAX_SETTLE_ROUNDS,
            )
        if clock._busy or clock.next_deadline is None:
            await clock._wait_for_work()
            continue
        clock._wake_earliest()
