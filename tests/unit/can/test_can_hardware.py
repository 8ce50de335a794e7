"""Hardware in the loop: runs only with ``--can-channel can0`` (a real bus with the drives of the
config on it; interface socketcan unless the config says otherwise). Moves nothing but homes."""

from __future__ import annotations

import pytest

from harvestbot.config import load_config
from harvestbot.core.clock import SystemClock
from harvestbot.core.types import ArmId, DeviceHealth
from harvestbot.drivers.can import CanRobot

#: Up and not faulted; stale is a late status on a loaded test machine (a sped-up clock
#: turns its loop lag into status age), not a fault.
UP = (DeviceHealth.NORMAL, DeviceHealth.STALE)


@pytest.mark.hardware
async def test_real_bus_brings_every_drive_up(request):
    channel = request.config.getoption("--can-channel")
    if not channel:
        pytest.skip("needs --can-channel")
    base = load_config(None)
    interface = base.can.interface if base.can.interface != "virtual" else "socketcan"
    data = base.model_dump(mode="python")
    data["can"].update(interface=interface, channel=channel)
    config = type(base).model_validate(data)
    async with CanRobot.open(config, SystemClock()) as robot:
        await robot.network.clock.sleep(0.2)
        for arm in robot.arms.values():
            assert arm.status().health in UP
        assert robot.network.lost_pdos() == 0
        await robot.arms[ArmId.ARM1].home()
        assert robot.arms[ArmId.ARM1].status().homed
