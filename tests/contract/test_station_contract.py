"""The PunnetStation contract, against the CAN driver + emulated drive and the direct sim."""

from __future__ import annotations

import asyncio
import contextlib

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


async def test_a_quick_stop_stops_the_lift_and_needs_homing_again(rig):
    station = rig.station
    await station.home()
    lift = asyncio.ensure_future(station.up())
    while station.position_mm < 60.0:
        await rig.clock.sleep(0.005)
    await station.quick_stop()
    with contextlib.suppress(DeviceError):
        await lift
    await rig.clock.sleep(0.5)
    stopped_at = station.position_mm
    assert 60.0 <= stopped_at < 175.0
    await rig.clock.sleep(1.0)
    assert station.position_mm == pytest.approx(stopped_at, abs=0.01)
    with pytest.raises(DeviceError):
        await station.up()  # homing (and on the drive a reset) first
    await station.reset()
    await station.home()
    await station.up()
    assert station.position_mm == pytest.approx(180.0, abs=0.6)
