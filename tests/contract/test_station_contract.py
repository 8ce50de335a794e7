"""The PunnetStation contract, against the CAN driver + emulated drive and the direct sim."""

from __future__ import annotations

import pytest
from arm_rigs import open_rig

from harvestbot.core.errors import DeviceError
from harvestbot.core.types import DeviceHealth
from harvestbot.devices import PunnetStation


@pytest.fixture(params=["can", "direct"])
async def rig(request):
    async with open_rig(request.param) as r:
        yield r


async def test_station_homes_lifts_and_lowers(rig):
    station = rig.station
    assert isinstance(station, PunnetStation)
    assert station.health == DeviceHealth.NORMAL
    with pytest.raises(DeviceError, match="not homed"):
        await station.up()
    await station.home()
    await station.up()
    assert station.position_mm == pytest.approx(180.0, abs=0.6)
    await station.down()
    assert station.position_mm == pytest.approx(0.0, abs=0.6)
    assert station.health == DeviceHealth.NORMAL
