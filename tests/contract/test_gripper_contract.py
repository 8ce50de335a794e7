"""The Gripper contract: one suite, run against every implementation of ``devices.Gripper``.

- ``serial``: the real driver (``SerialGripper``) over a pty to the firmware emulator;
- ``direct``: the direct simulated gripper (``DirectGripper``) on the same world.

Both see the same ``StaticGripperWorld``, so any difference in behaviour fails here. The
hardware tests at the bottom run only with ``--gripper-port /dev/ttyUSB0``.
"""

from __future__ import annotations

import contextlib
import time

import pytest

from harvestbot.config import GripperConfig
from harvestbot.core.errors import DeviceError
from harvestbot.devices import Gripper
from harvestbot.drivers.gripper import GripperTimeouts, SerialGripper
from harvestbot.sim.direct_gripper import DirectGripper
from harvestbot.sim.gripper_fw import FirmwareTiming, start_emulated_gripper
from harvestbot.sim.gripper_world import StaticGripperWorld

TIMING = FirmwareTiming.fast()
# Short, named timeouts so a broken behaviour fails in well under a second.
TIMEOUTS = GripperTimeouts(
    reply_s=0.1, retries=2, banner_s=0.5, reconnect_s=1.0, fingers_s=0.3, cut_s=0.3, clamps_s=0.3
)
STREAM_HZ = 200


@pytest.fixture(params=["serial", "direct"])
async def rig(request):
    """(gripper, world) for each implementation."""
    world = StaticGripperWorld()
    if request.param == "direct":
        gripper = DirectGripper(world, device="gripper1", timing=TIMING)
        yield gripper, world
        await gripper.close()
        return
    link = await start_emulated_gripper(world, timing=TIMING)
    gripper = await SerialGripper.connect(link.url, device="gripper1", timeouts=TIMEOUTS)
    try:
        yield gripper, world
    finally:
        await gripper.close()
        await link.close()


async def test_is_a_gripper(rig):
    gripper, _ = rig
    assert isinstance(gripper, Gripper)


async def test_sunlight_is_the_worlds_ambient_reading(rig):
    gripper, world = rig
    world.sunlight_level = 233.4
    assert await gripper.sunlight() == 233.0


async def test_sunlight_needs_the_mouth_open(rig):
    gripper, _ = rig
    await gripper.set_fingers(False)
    with pytest.raises(DeviceError, match=r"gripper1.*mouth open") as e:
        await gripper.sunlight()
    assert e.value.device == "gripper1"
    await gripper.set_fingers(True)
    assert await gripper.sunlight() == 120.0


async def test_read_ir_reports_distances_and_the_section(rig):
    gripper, world = rig
    world.berry_centre_mm = (3.0, -2.0)
    world.berry_diameter_mm = 25.0
    reading = await gripper.read_ir()
    expected = world.ir_distances_mm()
    for got, want in zip(reading.distances_mm, expected, strict=True):
        assert got == pytest.approx(want, abs=0.051)
    assert reading.sees_object
    assert reading.centroid_mm == pytest.approx((3.0, -2.0), abs=0.3)
    assert reading.diameter_mm == pytest.approx(25.0, abs=0.3)


async def test_read_ir_with_an_empty_mouth(rig):
    gripper, world = rig
    world.berry_diameter_mm = None
    reading = await gripper.read_ir()
    assert reading.distances_mm == (None, None, None)
    assert not reading.sees_object
    assert reading.centroid_mm is None
    assert reading.diameter_mm is None


async def test_read_ir_needs_the_emitters(rig):
    gripper, _ = rig
    await gripper.set_emitters(False)
    with pytest.raises(DeviceError, match=r"gripper1.*emitters are off"):
        await gripper.read_ir()
    await gripper.set_emitters(True)
    assert (await gripper.read_ir()).sees_object


async def test_stream_follows_the_world(rig):
    gripper, world = rig
    readings = []
    async with contextlib.aclosing(gripper.stream_ir(STREAM_HZ)) as stream:
        async for r in stream:
            readings.append(r)
            if len(readings) == 10:
                world.berry_diameter_mm = None  # the berry leaves the mouth
            if len(readings) >= 10 and not r.sees_object:
                break
            assert len(readings) < 200, "the stream never showed the berry leaving"
    assert readings[0].sees_object
    assert not readings[-1].sees_object
    stamps = [r.timestamp_s for r in readings]
    assert stamps == sorted(stamps)


async def test_stream_can_be_restarted_after_closing(rig):
    gripper, _ = rig
    for _ in range(2):
        async with contextlib.aclosing(gripper.stream_ir(STREAM_HZ)) as stream:
            n = 0
            async for _r in stream:
                n += 1
                if n == 5:
                    break
    assert (await gripper.read_ir()).sees_object


async def test_only_one_stream_at_a_time(rig):
    gripper, _ = rig
    async with contextlib.aclosing(gripper.stream_ir(STREAM_HZ)) as first:
        await anext(first)
        second = gripper.stream_ir(STREAM_HZ)
        with pytest.raises(DeviceError, match="already running"):
            await anext(second)
        await second.aclose()


async def test_stream_rate_out_of_range(rig):
    gripper, _ = rig
    with pytest.raises(ValueError, match="rate"):
        await anext(gripper.stream_ir(0))
    with pytest.raises(ValueError, match="rate"):
        await anext(gripper.stream_ir(5000))


async def test_fingers_move_in_the_world(rig):
    gripper, world = rig
    await gripper.set_fingers(False)
    assert not world.fingers_open
    await gripper.set_fingers(True)
    assert world.fingers_open
    assert world.events[-2:] == ["fingers_closed", "fingers_open"]


async def test_cut_verified_when_the_berry_drops(rig):
    gripper, world = rig
    world.cut_succeeds = True
    assert await gripper.cut() is True
    assert world.cuts == 1
    assert not (await gripper.read_ir()).sees_object


async def test_cut_not_verified_when_the_peduncle_holds(rig):
    gripper, world = rig
    world.cut_succeeds = False
    assert await gripper.cut() is False
    assert world.cuts == 1
    assert (await gripper.read_ir()).sees_object


async def test_clamps_pick_and_release_a_punnet(rig):
    gripper, world = rig
    await gripper.set_clamps(True)
    assert world.clamps_open
    assert not (await gripper.punnet()).attached
    await gripper.set_clamps(False)
    assert (await gripper.punnet()).attached
    world.punnet_available = False
    await gripper.set_clamps(True)
    await gripper.set_clamps(False)
    assert not (await gripper.punnet()).attached


async def test_punnet_fill_grows_with_each_berry(rig):
    gripper, _ = rig
    await gripper.set_clamps(False)
    before = await gripper.punnet()
    assert before.attached
    assert before.fill_distances_mm == pytest.approx((90.0, 90.0))
    assert before.fill_fraction == pytest.approx(0.0)
    assert await gripper.cut()
    after = await gripper.punnet()
    assert after.fill_distances_mm == pytest.approx((84.0, 84.0))
    assert after.fill_fraction == pytest.approx(0.1)


async def test_closed_gripper_refuses_commands(rig):
    gripper, _ = rig
    await gripper.close()
    await gripper.close()  # idempotent
    with pytest.raises(DeviceError, match=r"gripper1.*closed"):
        await gripper.read_ir()


# ---- hardware in the loop: only with --gripper-port ------------------------------------------


@pytest.fixture
async def hardware_gripper(request):
    port = request.config.getoption("--gripper-port")
    if not port:
        pytest.skip("needs --gripper-port")
    gripper = await SerialGripper.connect(port, device="gripper", config=GripperConfig())
    try:
        yield gripper
    finally:
        await gripper.close()


@pytest.mark.hardware
async def test_hardware_version_and_sensors(hardware_gripper):
    info = await hardware_gripper.version()
    assert info.protocol == 1
    reading = await hardware_gripper.read_ir()
    assert len(reading.distances_mm) == 3
    punnet = await hardware_gripper.punnet()
    assert 0.0 <= punnet.fill_fraction <= 1.0


@pytest.mark.hardware
async def test_hardware_stream_rate(hardware_gripper):
    t0 = time.monotonic()
    n = 0
    async with contextlib.aclosing(hardware_gripper.stream_ir(STREAM_HZ)) as stream:
        async for _ in stream:
            n += 1
            if n == 200:
                break
    rate = n / (time.monotonic() - t0)
    assert rate >= 100.0, f"IR stream ran at {rate:.0f} Hz"


@pytest.mark.hardware
async def test_hardware_fingers_and_clamps(hardware_gripper):
    await hardware_gripper.set_fingers(False)
    await hardware_gripper.set_fingers(True)
    await hardware_gripper.set_clamps(True)
    await hardware_gripper.set_clamps(False)
