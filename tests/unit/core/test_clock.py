import asyncio
import time

import pytest

from harvestbot.core.clock import ScaledClock, SystemClock, VirtualClock, run_free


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
