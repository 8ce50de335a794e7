"""A real SerialGripper over a pty to the firmware emulator, with short named timeouts."""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from gripper_rig import TIMEOUTS, TIMING

from harvestbot.drivers.gripper import SerialGripper
from harvestbot.sim.gripper_fw import PtyLink, start_emulated_gripper
from harvestbot.sim.gripper_world import StaticGripperWorld


@dataclass
class Rig:
    world: StaticGripperWorld
    link: PtyLink
    gripper: SerialGripper

    @property
    def fw(self):
        return self.link.firmware


@pytest.fixture
async def make_rig():
    made: list[Rig] = []

    async def make(*, timing=TIMING, timeouts=TIMEOUTS, reset_on_open=True, connect=True):
        world = StaticGripperWorld()
        link = await start_emulated_gripper(world, timing=timing, reset_on_open=reset_on_open)
        gripper = SerialGripper(link.url, device="gripper2", timeouts=timeouts)
        rig = Rig(world, link, gripper)
        made.append(rig)
        if connect:
            await gripper.open()
        return rig

    yield make
    for rig in made:
        await rig.gripper.close()
        await rig.link.close()


@pytest.fixture
async def rig(make_rig):
    return await make_rig()
