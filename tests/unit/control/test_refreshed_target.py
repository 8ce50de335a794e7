"""The fresh frame before a pick (``reperceive_each_pick``): a target a neighbour's pick pushed
swings on its peduncle, so it is watched for one swing and picked at the swing's centre."""

import asyncio
import itertools

from harvestbot.config.models import RobotConfig
from harvestbot.control import area as area_mod
from harvestbot.control.area import AreaHarvester, AreaResult, HarvestSettings, ObservedJudge
from harvestbot.control.events import EventLog
from harvestbot.core.clock import VirtualClock
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import Target


async def _sink(_report: object) -> None:
    return None


def harvester(clock: VirtualClock, frames: list[list[Target]]) -> tuple[AreaHarvester, list[float]]:
    """A harvester whose camera returns ``frames`` in turn; it records when each was taken."""
    h = AreaHarvester(
        RobotConfig(),
        None,  # type: ignore[arg-type]  # only _perceive (replaced below) would use it
        {},
        clock,
        EventLog(clock),
        ObservedJudge(),
        _sink,
        HarvestSettings(reperceive_each_pick=True),
    )
    taken: list[float] = []

    async def perceive(_area: AreaResult, prefix: str) -> list[Target]:
        taken.append(clock.now())
        return frames[len(taken) - 1]

    h._perceive = perceive  # type: ignore[method-assign]
    return h, taken


def berry(x: float, key: str = "a1-fresh-t0") -> Target:
    return Target(key, Vec3(x, 300.0, 250.0), 30.0)


async def refreshed(clock: VirtualClock, h: AreaHarvester, target: Target) -> Target:
    task = asyncio.create_task(h._refreshed(AreaResult(), target))
    while not task.done():
        await clock.advance(0.05)
    return await task


async def test_a_still_target_is_taken_from_one_frame():
    clock = VirtualClock()
    h, taken = harvester(clock, [[berry(103.0)]])
    got = await refreshed(clock, h, berry(100.0, "a1-t0"))
    assert len(taken) == 1
    assert got.target_id == "a1-t0" and got.position.x == 103.0


async def test_a_pushed_target_is_picked_at_the_centre_of_its_swing():
    clock = VirtualClock()
    swing = [[berry(110.0 + a)] for a in (12.0, -12.0, 12.0, -12.0)]
    h, taken = harvester(clock, swing)
    got = await refreshed(clock, h, berry(100.0, "a1-t0"))
    assert len(taken) == area_mod.SWING_FRAMES
    spacing = [b - a for a, b in itertools.pairwise(taken)]
    assert all(s >= area_mod.SWING_FRAME_INTERVAL_S - 1e-9 for s in spacing)
    assert got.target_id == "a1-t0" and got.position.x == 110.0
    assert any("centre of its swing" in e.message for e in h.events.recent())


async def test_a_target_lost_from_view_keeps_its_last_position():
    clock = VirtualClock()
    h, taken = harvester(clock, [[], []])
    assert (await refreshed(clock, h, berry(100.0, "a1-t0"))).position.x == 100.0
    # Lost while it swings: the frames seen so far decide.
    h, taken = harvester(clock, [[berry(130.0)], []])
    assert (await refreshed(clock, h, berry(100.0, "a1-t0"))).position.x == 130.0
    assert len(taken) == 2
