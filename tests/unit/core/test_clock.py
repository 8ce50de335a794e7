import asyncio
import contextlib
import time
from collections.abc import AsyncIterator

import pytest

from harvestbot.core import clock as clock_module
from harvestbot.core.clock import (
    ScaledClock,
    SystemClock,
    VirtualClock,
    achieved_speed,
    run_free,
    timeout,
    wait_for,
)


async def test_virtual_clock_wakes_sleepers_in_deadline_order():
    clock = VirtualClock()
    woke: list[tuple[str, float]] = []

    async def sleeper(name: str, seconds: float) -> None:
        await clock.sleep(seconds)
        woke.append((name, clock.now()))

    tasks = [asyncio.create_task(sleeper(n, s)) for n, s in (("b", 2.0), ("a", 1.0), ("c", 5.0))]
    await asyncio.sleep(0)
    await clock.advance(3.0)
    assert woke == [("a", 1.0), ("b", 2.0)]
    assert clock.now() == 3.0
    await clock.run_until_idle()
    assert woke[-1] == ("c", 5.0)
    await asyncio.gather(*tasks)


async def test_virtual_clock_ignores_cancelled_sleepers():
    clock = VirtualClock()
    task = asyncio.create_task(clock.sleep(10))
    await asyncio.sleep(0)
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert clock.next_deadline is None
    with pytest.raises(ValueError, match="backwards"):
        await clock.advance(-1)


async def test_scaled_clock_runs_faster_than_real_time():
    fast, real = ScaledClock(50.0), SystemClock()
    t0, r0 = fast.now(), real.now()
    await fast.sleep(1.0)
    assert fast.now() - t0 >= 1.0
    assert real.now() - r0 < 0.5
    with pytest.raises(ValueError, match="speed"):
        ScaledClock(0)


async def test_run_free_jumps_time_and_waits_for_busy_work():
    clock = VirtualClock()
    driver = asyncio.create_task(run_free(clock))
    t0 = time.monotonic()

    async def worker() -> float:
        await clock.sleep(3600.0)  # an hour of simulated time
        async with clock.busy():
            before = clock.now()
            await asyncio.to_thread(time.sleep, 0.01)  # real work in a thread
            assert clock.now() == before  # time did not jump while busy
        await clock.sleep(1.0)
        return clock.now()

    assert await worker() == 3601.0
    assert time.monotonic() - t0 < 2.0
    driver.cancel()
    with pytest.raises(asyncio.CancelledError):
        await driver


@contextlib.asynccontextmanager
async def _driven(clock: VirtualClock) -> AsyncIterator[asyncio.Task[None]]:
    driver = asyncio.create_task(run_free(clock))
    try:
        yield driver
    finally:
        driver.cancel()
        with pytest.raises(asyncio.CancelledError):
            await driver


async def test_run_free_wakes_sleepers_due_together_in_the_order_they_slept():
    clock = VirtualClock()
    woke: list[tuple[str, float]] = []

    async def sleeper(name: str, seconds: float) -> None:
        await clock.sleep(seconds)
        woke.append((name, clock.now()))

    async with _driven(clock):
        names = (("late", 2.0), ("b", 1.0), ("a", 1.0), ("c", 1.0))
        await asyncio.gather(*(sleeper(n, s) for n, s in names))
    assert woke == [("b", 1.0), ("a", 1.0), ("c", 1.0), ("late", 2.0)]


async def test_run_free_lets_work_at_one_instant_finish_however_long_before_time_moves():
    # A chain of hand-overs through queues takes one loop iteration per hop; time must not move
    # on after a fixed number of iterations (the old rule was 8) while the chain still runs.
    clock = VirtualClock()
    hops = 50
    queues: list[asyncio.Queue[float]] = [asyncio.Queue() for _ in range(hops + 1)]
    seen_at: list[float] = []

    async def relay(i: int) -> None:
        await queues[i + 1].put(await queues[i].get())

    async def start() -> None:
        await clock.sleep(1.0)
        await queues[0].put(clock.now())

    async def finish() -> None:
        seen_at.append(await queues[hops].get())
        seen_at.append(clock.now())

    async def later() -> None:
        await clock.sleep(1.001)
        seen_at.append(clock.now())

    async with _driven(clock):
        tasks = [asyncio.create_task(relay(i)) for i in range(hops)]
        tasks += [asyncio.create_task(finish()), asyncio.create_task(later())]
        await start()
        await asyncio.gather(*tasks)
    # The last hop ran at the instant of the first, before the sleeper due 1 ms later woke.
    assert seen_at == [1.0, 1.0, pytest.approx(1.001)]


async def test_run_free_moves_time_past_a_task_spinning_on_sleep_zero(caplog):
    clock = VirtualClock()
    stop = False

    async def spinner() -> None:
        while not stop:  # waits for time to pass with sleep(0): time would never move
            await clock.sleep(0)

    async with _driven(clock):
        spin = asyncio.create_task(spinner())
        await clock.sleep(1.0)
        assert clock.now() == 1.0
        stop = True
        await spin
    assert "did not go idle" in caplog.text


async def test_run_free_waits_for_a_sleeper_without_spinning():
    clock = VirtualClock()
    async with _driven(clock):
        await asyncio.sleep(0.01)  # real time: the loop has nothing to run meanwhile
        assert clock._kick is not None  # the driver is parked on a future, not polling
        await clock.sleep(5.0)  # a new sleeper wakes the driver
        assert clock.now() == 5.0


async def test_run_free_runs_a_timer_due_now_before_time_moves():
    clock = VirtualClock()
    ran_at: list[float] = []

    async def schedule() -> None:
        await clock.sleep(1.0)
        asyncio.get_running_loop().call_later(0, lambda: ran_at.append(clock.now()))
        await clock.sleep(0.5)  # nothing else ready meanwhile: only the timer is due

    async with _driven(clock):
        await asyncio.gather(schedule(), clock.sleep(1.5))
    assert ran_at == [1.0]


async def test_a_paced_clock_runs_at_its_pace_and_says_so():
    clock = VirtualClock(pace=20.0)
    t0 = time.monotonic()
    async with _driven(clock):
        for _ in range(10):
            await clock.sleep(0.1)  # 1 s simulated in ten steps: 50 ms of real time at 20x
    real = time.monotonic() - t0
    assert clock.now() == pytest.approx(1.0)
    assert real >= 1.0 / 20.0 * 0.95  # never faster than its pace
    speed = achieved_speed(clock)
    assert speed is not None and speed <= 20.0 * 1.05
    with pytest.raises(ValueError, match="pace"):
        VirtualClock(pace=0)


async def test_a_paced_clock_waits_for_a_stalled_loop_instead_of_judging_events_late():
    # The loop is blocked for 0.2 s real (8 s of simulated time at 40x) between two steps of a
    # 50 ms cycle: a ScaledClock would make the next wake 8 s late; this clock waits and goes on
    # at pace from there (no burst to catch up).
    clock = VirtualClock(pace=40.0)
    wakes: list[float] = []
    async with _driven(clock):
        for i in range(6):
            await clock.sleep(0.05)
            wakes.append(clock.now())
            if i == 2:
                time.sleep(0.2)  # noqa: ASYNC251 -- the machine busy elsewhere, on purpose
    assert wakes == pytest.approx([0.05 * (i + 1) for i in range(6)])
    speed = achieved_speed(clock)
    assert speed is not None and speed < 40.0 / 2  # the stall shows in the speed reached


async def test_a_paced_clock_lets_an_earlier_sleeper_go_first_while_it_waits():
    clock = VirtualClock(pace=10.0)
    order: list[str] = []

    async def late() -> None:
        await clock.sleep(0.5)  # due after 50 ms real
        order.append("late")

    async def early() -> None:
        await asyncio.sleep(0.01)  # arrives in real time while the driver waits for 0.5
        await clock.sleep(0.1)
        order.append("early")

    async with _driven(clock):
        await asyncio.gather(late(), early())
    assert order == ["early", "late"]


async def test_time_does_not_move_while_a_wire_carries_something():
    clock = VirtualClock()
    wire = clock.wire("test link")
    seen: list[float] = []

    async def receiver() -> None:
        await asyncio.sleep(0.05)  # real time: the bytes take a while to arrive
        wire.taken(3)
        seen.append(clock.now())

    async with _driven(clock):
        wire.sent(3)
        rx = asyncio.create_task(receiver())
        await clock.sleep(1.0)  # would wake at once on an idle loop
        await rx
    assert seen == [0.0]  # received at the instant it was sent
    assert clock.now() == 1.0


async def test_a_wire_that_never_delivers_is_written_off_with_a_warning(caplog, monkeypatch):
    monkeypatch.setattr(clock_module, "WIRE_STALL_S", 0.05)
    clock = VirtualClock()
    probed = clock.wire("probed link", count=lambda: 2)  # two frames that never arrive
    async with _driven(clock):
        await clock.sleep(1.0)
    assert probed.in_flight() == 0
    assert "probed link held 2 item(s)" in caplog.text
    clock.drop_wire(probed)


async def test_timeout_and_wait_for_run_on_the_given_clock():
    clock = VirtualClock()
    async with _driven(clock):
        t0 = time.monotonic()
        with pytest.raises(TimeoutError):
            async with timeout(clock, 3600.0):  # an hour simulated, no real hour
                await asyncio.Event().wait()
        assert clock.now() == 3600.0 and time.monotonic() - t0 < 2.0
        assert await wait_for(clock, clock.sleep(1.0), 5.0) is None
        assert clock.now() == 3601.0
    with pytest.raises(TimeoutError):
        await wait_for(SystemClock(), asyncio.Event().wait(), 0.01)
    assert achieved_speed(SystemClock()) == 1.0
    assert achieved_speed(ScaledClock(7.0)) == 7.0
