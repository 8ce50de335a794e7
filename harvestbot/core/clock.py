"""Time. Everything that waits or stamps goes through a Clock so the simulator can run faster than
real time and tests need not sleep for real.

- ``SystemClock``: the real monotonic clock.
- ``ScaledClock``: real time multiplied by a speed factor (the simulator with wire emulators).
- ``VirtualClock``: time moves only when advanced; sleepers wake in deadline order. ``advance``
  and ``run_until_idle`` drive it from a test; ``run_free`` moves it whenever the event loop has
  nothing left to run at the current instant, no worker thread is ``busy`` and no byte or frame
  is on its way between two simulated parties (``Wire``): as fast as the machine allows
  (``--speed max``), or never faster than ``pace`` times real time (``--speed K`` of the
  simulator). Either way a simulated event is never judged late because the machine was busy:
  when the process falls behind, simulated time waits for it, and ``achieved_speed`` says what
  speed it reached.

Wire timeouts of the real drivers (``timeout``, ``wait_for``) take the clock they are measured
on: the real robot passes a ``SystemClock`` (real time), the simulator its ``VirtualClock``.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import heapq
import itertools
import logging
import time
from collections.abc import AsyncIterator, Awaitable, Callable, Generator
from typing import Protocol, TypeVar

T = TypeVar("T")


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


class Wire:
    """What one simulated party sent another and the other has not taken in yet: bytes on a pty,
    frames on a virtual CAN channel. A VirtualClock does not move time while a wire carries
    anything, so the receiver sees it at the simulated instant it was sent, however long the
    machine took to move it. Counted (``sent``/``taken``) or, with ``count``, probed.
    """

    def __init__(self, name: str, count: Callable[[], int] | None = None) -> None:
        self.name = name
        self._count = count
        self._sent = 0
        self._taken = 0
        self._given_up_at: int | None = None

    def sent(self, n: int = 1) -> None:
        """``n`` bytes or frames left the sender."""
        self._sent += n

    def taken(self, n: int = 1) -> None:
        """``n`` bytes or frames reached the receiver's code."""
        self._taken = min(self._sent, self._taken + n)

    def clear(self) -> None:
        """The link went down: what it carried is lost, not on its way."""
        self._taken = self._sent

    def _raw(self) -> int:
        return self._count() if self._count is not None else self._sent - self._taken

    def in_flight(self) -> int:
        """Items on their way (0 for what ``give_up`` wrote off)."""
        raw = self._raw()
        if self._given_up_at is not None:
            if raw == self._given_up_at:
                return 0
            self._given_up_at = None
        return raw

    def give_up(self) -> None:
        """Write off what the wire carries now (it never arrived: an accounting hole)."""
        if self._count is None:
            self.clear()
        else:
            self._given_up_at = self._raw()


class SpeedMeter:
    """Simulated seconds per real second, since the start and over the last few real seconds."""

    def __init__(self, sim_start: float = 0.0, window_s: float = 5.0) -> None:
        self.window_s = window_s
        self._start: tuple[float, float] = (time.monotonic(), sim_start)
        self._marks: collections.deque[tuple[float, float]] = collections.deque()
        self._last = self._start

    def restart(self, sim_now: float) -> None:
        """Measure from now (when the clock starts being driven)."""
        self._start = self._last = (time.monotonic(), sim_now)
        self._marks.clear()

    def mark(self, sim_now: float) -> None:
        """Simulated time moved to ``sim_now``."""
        real = time.monotonic()
        self._last = (real, sim_now)
        if not self._marks or real - self._marks[-1][0] >= self.window_s / 50:
            self._marks.append(self._last)
        while self._marks and real - self._marks[0][0] > self.window_s:
            self._marks.popleft()

    def overall(self) -> float | None:
        """Simulated over real seconds since the start (None before any real time passed)."""
        return _ratio(self._start, (time.monotonic(), self._last[1]))

    def recent(self) -> float | None:
        """The same over about the last ``window_s`` real seconds."""
        first = self._marks[0] if self._marks else self._start
        return _ratio(first, (time.monotonic(), self._last[1]))


def _ratio(a: tuple[float, float], b: tuple[float, float]) -> float | None:
    real = b[0] - a[0]
    return (b[1] - a[1]) / real if real > 1e-3 else None


class VirtualClock:
    """Simulated time that only moves when advanced.

    Sleepers are futures in a heap keyed by deadline (ties in the order they went to sleep).
    ``advance`` moves time forward and wakes every sleeper whose deadline has passed, in order,
    yielding to the loop between them so woken tasks run at the time they asked for;
    ``run_free`` moves it whenever the event loop has nothing left to run.
    """

    def __init__(self, start: float = 0.0, *, pace: float | None = None) -> None:
        if pace is not None and pace <= 0:
            raise ValueError(f"clock pace must be > 0 (times real time), got {pace}")
        self._now = start
        #: ``run_free`` never moves time faster than this many times real time (None: no cap).
        self.pace = pace
        self._sleepers: list[tuple[float, int, asyncio.Future[None]]] = []
        self._counter = itertools.count()
        self._busy = 0
        # Resolved when run_free, waiting because it could not move time, may be able to now.
        self._kick: asyncio.Future[None] | None = None
        self._wires: list[Wire] = []
        self.meter = SpeedMeter(start)

    def wire(self, name: str, count: Callable[[], int] | None = None) -> Wire:
        """A new ``Wire`` between two simulated parties: time does not move while it carries
        anything (``name`` appears in the warning when one loses what it carried); ``count``
        probes what is in flight instead of counting ``sent``/``taken``."""
        wire = Wire(name, count)
        self._wires.append(wire)
        return wire

    def drop_wire(self, wire: Wire) -> None:
        """Forget a wire whose link is closed for good."""
        with contextlib.suppress(ValueError):
            self._wires.remove(wire)

    def _wire_in_flight(self) -> Wire | None:
        for wire in self._wires:
            if wire.in_flight():
                return wire
        return None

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

    async def _wait_for_work(self, real_timeout_s: float | None = None) -> None:
        """Until a sleeper arrives or busy work ends (run_free has nothing to move time for),
        or ``real_timeout_s`` of real time has passed."""
        self._kick = asyncio.get_running_loop().create_future()
        try:
            if real_timeout_s is None:
                await self._kick
            else:
                timer = asyncio.get_running_loop().call_later(real_timeout_s, self._wake_driver)
                try:
                    await self._kick
                finally:
                    timer.cancel()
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
        self.meter.mark(self._now)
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
        await _YIELD
        if not ready and not (timers and timers[0].when() <= loop.time()):
            return True
    return False


class _Yield:
    """``await _YIELD``: give the loop one iteration, as ``asyncio.sleep(0)`` does without a
    coroutine of its own (run_free does this once or twice per time jump)."""

    __slots__ = ()

    def __await__(self) -> Generator[None, None, None]:
        yield


_YIELD = _Yield()


#: Real seconds run_free waits, while a wire carries something and nothing else is ready, before
#: looking again (the kernel or another loop callback is moving it).
WIRE_POLL_S = 0.0002
#: Real seconds a wire may hold the same items without any of them arriving before run_free
#: writes them off with a warning (they were lost without the link saying so).
WIRE_STALL_S = 2.0
#: Real seconds the paced clock may fall behind its pace before it stops trying to catch up (it
#: then runs on at pace from where it is, so a stall does not end in a burst).
PACE_SLACK_S = 0.1


async def run_free(clock: VirtualClock) -> None:
    """Drive a VirtualClock: as fast as the machine allows, or at ``clock.pace`` times real time.

    Whenever the loop has nothing left to run, no work is marked ``busy`` and no ``Wire`` carries
    anything, time jumps to the earliest sleeper's deadline and every sleeper due then is woken
    (in the order they went to sleep). With a pace, the jump waits until real time has caught up
    with the deadline; a sleeper that arrives meanwhile with an earlier deadline goes first.
    Everything that waits must wait on this clock, inside ``clock.busy()`` or on a wire; real IO
    that is not marked would be skipped over. Runs until cancelled.
    """
    loop = asyncio.get_running_loop()
    pacer = _Pacer(clock)
    clock.meter.restart(clock.now())
    warned = False
    stalled: tuple[Wire, int, float] | None = None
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
        wire = clock._wire_in_flight()
        if wire is not None:
            stalled = _watch_stall(wire, stalled)
            await asyncio.sleep(WIRE_POLL_S)
            continue
        stalled = None
        deadline = clock.next_deadline
        wait_s = pacer.wait_s(deadline) if deadline is not None else 0.0
        if wait_s > 0:
            await clock._wait_for_work(wait_s)
            continue
        clock._wake_earliest()


def _watch_stall(
    wire: Wire, stalled: tuple[Wire, int, float] | None
) -> tuple[Wire, int, float] | None:
    """Track how long ``wire`` has held the same count; write it off after WIRE_STALL_S."""
    count, now = wire.in_flight(), time.monotonic()
    if stalled is None or stalled[0] is not wire or stalled[1] != count:
        return (wire, count, now)
    if now - stalled[2] > WIRE_STALL_S:
        _log.warning(
            "virtual clock: %s held %d item(s) for %.1f s of real time without delivering "
            "them; written off as lost",
            wire.name,
            count,
            now - stalled[2],
        )
        wire.give_up()
        return None
    return stalled


class _Pacer:
    """When, in real time, a paced clock may jump to a deadline."""

    def __init__(self, clock: VirtualClock) -> None:
        self.clock = clock
        self._anchor = (time.monotonic(), clock.now())

    def wait_s(self, deadline: float) -> float:
        """Real seconds to wait before jumping to ``deadline`` (0: jump now)."""
        pace = self.clock.pace
        if pace is None:
            return 0.0
        real = time.monotonic()
        due = self._anchor[0] + (deadline - self._anchor[1]) / pace
        if real - due > PACE_SLACK_S:
            # Fell behind (a loaded machine): simulated time waited; go on at pace from here.
            self._anchor = (real, deadline)
            return 0.0
        return max(0.0, due - real)


def achieved_speed(clock: Clock, *, recent: bool = False) -> float | None:
    """Simulated seconds per real second that ``clock`` has run at: since its driver started, or
    (``recent``) over the last few real seconds. A VirtualClock measures it; a ScaledClock runs
    at its speed by construction, a SystemClock at 1. None before any real time has passed or
    for a clock of another kind."""
    if isinstance(clock, VirtualClock):
        return clock.meter.recent() if recent else clock.meter.overall()
    if isinstance(clock, ScaledClock):
        return clock.speed
    if isinstance(clock, SystemClock):
        return 1.0
    return None


@contextlib.asynccontextmanager
async def timeout(clock: Clock, seconds: float | None) -> AsyncIterator[None]:
    """``asyncio.timeout`` measured on ``clock``: TimeoutError when the block has not finished
    after ``seconds`` of that clock's time (a SystemClock is plain ``asyncio.timeout``)."""
    if seconds is None or isinstance(clock, SystemClock):
        async with asyncio.timeout(seconds):
            yield
        return
    loop = asyncio.get_running_loop()
    async with asyncio.timeout(None) as cm:

        async def expire() -> None:
            await clock.sleep(seconds)
            cm.reschedule(loop.time())

        timer = asyncio.create_task(expire(), name="clock-timeout")
        try:
            yield
        finally:
            timer.cancel()


async def wait_for(clock: Clock, aw: Awaitable[T], seconds: float | None) -> T:
    """``asyncio.wait_for`` measured on ``clock``."""
    if seconds is None or isinstance(clock, SystemClock):
        return await asyncio.wait_for(aw, seconds)
    async with timeout(clock, seconds):
        return await aw
