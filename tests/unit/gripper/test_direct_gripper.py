"""The direct simulated gripper on a VirtualClock: actions take their servo time, the stream runs
at its rate on simulated time (the fast evaluation path)."""

from __future__ import annotations

import asyncio
import contextlib
import itertools

import pytest

from harvestbot.core.clock import VirtualClock
from harvestbot.sim.direct_gripper import DirectGripper
from harvestbot.sim.gripper_fw import FirmwareTiming
from harvestbot.sim.gripper_world import StaticGripperWorld


async def test_actions_take_their_servo_time():
    clock = VirtualClock()
    g = DirectGripper(StaticGripperWorld(), timing=FirmwareTiming(cut_s=0.6), clock=clock)
    task = asyncio.create_task(g.cut())
    await asyncio.sleep(0)  # the cut starts at t = 0
    await clock.advance(0.5)
    assert not task.done()
    await clock.advance(0.2)
    assert await task is True


async def test_stream_runs_at_its_rate_on_simulated_time():
    clock = VirtualClock()
    world = StaticGripperWorld()
    g = DirectGripper(world, clock=clock)
    stamps = []

    async def consume():
        async with contextlib.aclosing(g.stream_ir(200)) as stream:
            async for r in stream:
                stamps.append(r.timestamp_s)
                if len(stamps) == 21:
                    return

    task = asyncio.create_task(consume())
    await clock.run_until_idle(limit_s=1.0)
    await task
    assert stamps[-1] - stamps[0] == pytest.approx(0.1)
    assert all(b - a == pytest.approx(0.005) for a, b in itertools.pairwise(stamps))
