"""The direct simulated arm on a free-running VirtualClock: a move ends exactly when its motion
profile does, waits without periodic ticks, and the 40 Hz tick serves its observers.

The behaviour shared with the CAN arm (limits, faults, pause, quick stop, the collision frame) is
held equal to it by tests/contract/test_arm_contract.py."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator

import pytest

from harvestbot.config import load_config
from harvestbot.core.clock import VirtualClock, run_free
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId
from harvestbot.planning.motion import plan_move
from harvestbot.sim.direct_arm import END_TOLERANCE_S, DirectArm, DirectRobot, _Mover

CONFIG = load_config(None)


class CountingClock(VirtualClock):
    """A VirtualClock that counts the positive sleeps asked of it."""

    def __init__(self) -> None:
        super().__init__()
        self.sleeps = 0

    async def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self.sleeps += 1
        await super().sleep(seconds)


@contextlib.asynccontextmanager
async def free(clock: VirtualClock) -> AsyncIterator[None]:
    driver = asyncio.create_task(run_free(clock))
    try:
        yield
    finally:
        driver.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await driver


def lone_arm(clock: VirtualClock) -> DirectArm:
    """Arm 1 without the status task: the only sleeper on the clock is the arm itself."""
    return DirectArm(CONFIG.arm(ArmId.ARM1), CONFIG.motion, clock)


async def test_a_move_ends_when_its_profile_does_with_one_wait():
    clock = CountingClock()
    arm = lone_arm(clock)
    async with free(clock):
        await arm.home()
        start, target, speed = arm.mover.position(), Vec3(400.0, 150.0, 120.0), 300.0
        t0, sleeps = clock.now(), clock.sleeps
        await arm.move_to(target, speed)
        took = clock.now() - t0
    expected = plan_move(start, target, speed, CONFIG.motion.acceleration_mm_s2).duration
    assert expected > 1.0  # long enough for a 40 Hz tick to have shown up
    assert took == pytest.approx(expected, abs=1e-9)
    assert clock.sleeps - sleeps == 1  # no periodic wake-ups during the move
    assert arm.mover.position() == target


async def test_a_paused_move_waits_without_ticks_and_finishes_after_resume():
    clock = CountingClock()
    arm = lone_arm(clock)
    async with free(clock):
        await arm.home()
        move = asyncio.create_task(arm.move_to(Vec3(600.0, 100.0, 100.0), 200.0))
        await clock.sleep(0.5)
        await arm.pause()
        held, sleeps = arm.mover.position(), clock.sleeps
        await clock.sleep(10.0)  # the test's own sleep: the arm adds none while paused
        assert clock.sleeps - sleeps == 1
        assert arm.mover.position() == held and not move.done()
        await arm.resume()
        await move
    assert arm.mover.position() == Vec3(600.0, 100.0, 100.0)


def test_a_move_an_ulp_short_of_its_end_has_ended():
    clock = VirtualClock()
    mover = _Mover(clock, Vec3(0.0, 0.0, 0.0))
    duration = mover.start(Vec3(100.0, 0.0, 0.0), 200.0, CONFIG.motion.acceleration_mm_s2)
    # A clock sleep of the remaining time can wake a rounding error early; waiting again for
    # 0 s would never end the move on a clock that moves only when the loop is idle.
    clock._now = duration - END_TOLERANCE_S / 10
    assert not mover.moving
    assert mover.position() == Vec3(100.0, 0.0, 0.0)
    assert mover.speed() == 0.0


async def test_every_status_tick_calls_the_observers_after_both_arms_published():
    clock = VirtualClock()
    seen: list[tuple[float, float, float]] = []
    async with free(clock), DirectRobot.start(CONFIG, clock) as robot:
        one, two = robot.arms[ArmId.ARM1], robot.arms[ArmId.ARM2]

        def observe() -> None:
            seen.append((clock.now(), one.status().timestamp_s, two.status().timestamp_s))

        robot.tick_observers.append(observe)
        await clock.sleep(1.0 + 1e-6)
    assert len(seen) == 40
    assert all(t == a == b for t, a, b in seen)
