"""The Arm contract (harvestbot.devices.Arm), run against the CAN driver + emulated drives and
against the direct simulation. Both must behave the same from the controller's point of view."""

from __future__ import annotations

import asyncio
import contextlib

import pytest
from arm_rigs import open_rig

from harvestbot.core.errors import DeviceError, SafetyError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId, DeviceHealth
from harvestbot.devices import Arm

#: Up and not faulted; stale is a late status on a loaded test machine (a sped-up clock
#: turns its loop lag into status age), not a fault.
UP = (DeviceHealth.NORMAL, DeviceHealth.STALE)

#: A status within this distance of a target counts as there (drive window 0.5 mm).
AT_TARGET_MM = 0.6
#: The true carriage may differ from the encoder by the transmission error (well under 1 mm).
TRUE_POSITION_MM = 1.0


@pytest.fixture(params=["can", "direct"])
async def rig(request):
    async with open_rig(request.param) as r:
        yield r


async def _homed(rig, arm_id=ArmId.ARM1):
    arm = rig.arms[arm_id]
    await arm.home()
    return arm


async def test_implements_the_protocol(rig):
    for arm_id, arm in rig.arms.items():
        assert isinstance(arm, Arm)
        assert arm.arm_id == arm_id


async def test_status_is_published_at_40_hz(rig):
    arm = rig.arms[ArmId.ARM1]
    statuses = []
    async with asyncio.timeout(10):  # real seconds: a bound, not the measurement
        async for s in arm.subscribe():
            statuses.append(s)
            if len(statuses) == 41:
                break
    times = [s.timestamp_s for s in statuses]
    assert times == sorted(times)
    # 40 periods of 25 ms on the clock; a loaded machine may bunch a few, not change the rate.
    assert 0.7 <= times[-1] - times[0] <= 1.4
    assert all(s.arm == ArmId.ARM1 for s in statuses)
    assert arm.status() is not None


async def test_moves_are_refused_before_homing(rig):
    with pytest.raises(DeviceError, match="not homed"):
        await rig.arms[ArmId.ARM1].move_to(Vec3(100, 100, 100), 200)


async def test_home_then_move_reaches_the_target(rig):
    arm = await _homed(rig)
    target = Vec3(200.0, 150.0, 100.0)
    await arm.move_to(target, 400.0)
    await rig.sleep(0.06)  # the next status
    status = arm.status()
    assert status.homed
    assert status.target_reached
    assert status.health in UP
    assert status.position.distance_to(target) < AT_TARGET_MM
    assert rig.true_position(ArmId.ARM1).distance_to(target) < TRUE_POSITION_MM


async def test_a_target_outside_the_workspace_is_a_safety_error(rig):
    arm = await _homed(rig)
    for bad in (Vec3(-5, 100, 100), Vec3(100, 501, 100), Vec3(100, 100, float("nan"))):
        with pytest.raises(SafetyError, match="workspace"):
            await arm.move_to(bad, 200)
    with pytest.raises(SafetyError):
        await arm.move_to(Vec3(100, 100, 100), 0.0)


async def test_pause_halts_and_resume_completes_the_move(rig):
    arm = await _homed(rig)
    target = Vec3(600.0, 20.0, 20.0)
    move = asyncio.create_task(arm.move_to(target, 300.0), name="move")
    await rig.sleep(0.6)
    await arm.pause()
    await rig.sleep(0.1)
    held = rig.true_position(ArmId.ARM1)
    await rig.sleep(0.3)
    assert rig.true_position(ArmId.ARM1).distance_to(held) < 0.01
    assert arm.status().health == DeviceHealth.PAUSED
    assert arm.status().speed_mm_s < 1.0
    assert not move.done()
    await arm.resume()
    await asyncio.wait_for(move, timeout=5)
    assert rig.true_position(ArmId.ARM1).distance_to(target) < TRUE_POSITION_MM


async def test_cancelling_a_move_stops_the_arm(rig):
    arm = await _homed(rig)
    move = asyncio.create_task(arm.move_to(Vec3(600.0, 20.0, 20.0), 300.0), name="move")
    await rig.sleep(0.5)
    move.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await move
    await rig.sleep(0.1)
    here = rig.true_position(ArmId.ARM1)
    await rig.sleep(0.3)
    assert rig.true_position(ArmId.ARM1).distance_to(here) < 0.01
    assert here.x < 590
    # A new move after the cancelled one goes where it is told.
    await arm.move_to(Vec3(100.0, 50.0, 50.0), 300.0)
    assert rig.true_position(ArmId.ARM1).distance_to(Vec3(100, 50, 50)) < TRUE_POSITION_MM


async def test_quick_stop_needs_reset_and_homing(rig):
    arm = await _homed(rig)
    move = asyncio.create_task(arm.move_to(Vec3(600.0, 20.0, 20.0), 300.0), name="move")
    await rig.sleep(0.5)
    await arm.quick_stop()
    with pytest.raises(DeviceError):
        await asyncio.wait_for(move, timeout=5)
    await rig.sleep(0.1)
    assert arm.status().health == DeviceHealth.FAULTED
    with pytest.raises(DeviceError, match="reset"):
        await arm.move_to(Vec3(100, 100, 100), 200)
    await arm.reset()
    with pytest.raises(DeviceError, match="not homed"):
        await arm.move_to(Vec3(100, 100, 100), 200)
    await arm.home()
    await arm.move_to(Vec3(100, 100, 100), 300)
    await rig.sleep(0.06)
    assert arm.status().health in UP


async def test_a_stall_faults_the_move_and_unblock_backs_off(rig):
    arm = await _homed(rig)
    move = asyncio.create_task(arm.move_to(Vec3(20.0, 400.0, 20.0), 200.0), name="move")
    await rig.sleep(0.5)
    rig.stall("arm1", "y")
    with pytest.raises(DeviceError, match="stall") as info:
        await asyncio.wait_for(move, timeout=5)
    assert info.value.device == "arm1" and info.value.axis == "y"
    await rig.sleep(0.06)
    status = arm.status()
    assert status.health == DeviceHealth.FAULTED and "stall" in (status.fault_reason or "")
    with pytest.raises(DeviceError):
        await arm.move_to(Vec3(20, 20, 20), 200)
    rig.stall("arm1", "y", False)
    stuck_y = rig.true_position(ArmId.ARM1).y
    await arm.unblock()
    backed = rig.true_position(ArmId.ARM1).y
    assert 8.0 < stuck_y - backed < 12.0  # 10 mm back, away from the obstacle
    await arm.move_to(Vec3(20.0, 20.0, 20.0), 300.0)
    await rig.sleep(0.06)
    assert arm.status().health in UP


async def test_the_collision_frame_trips_arm_1_and_unblock_backs_it_away(rig):
    one, two = rig.arms[ArmId.ARM1], rig.arms[ArmId.ARM2]
    await asyncio.gather(one.home(), two.home())
    await one.move_to(Vec3(500.0, 20.0, 20.0), 400.0)
    # Arm 2 comes closer than the frame (150 mm): arm 1's x end-stop sensor trips.
    await two.move_to(Vec3(620.0, 20.0, 20.0), 400.0)
    await rig.sleep(0.1)
    status = one.status()
    assert status.health == DeviceHealth.FAULTED
    assert "end-stop" in (status.fault_reason or "")
    with pytest.raises(DeviceError, match="end-stop"):
        await one.move_to(Vec3(400.0, 20.0, 20.0), 200.0)
    before = rig.true_position(ArmId.ARM1).x
    await one.unblock()
    assert 8.0 < before - rig.true_position(ArmId.ARM1).x < 12.0  # away from arm 2
    await two.move_to(Vec3(1000.0, 20.0, 20.0), 400.0)
    await one.move_to(Vec3(300.0, 20.0, 20.0), 400.0)
    await rig.sleep(0.06)
    assert one.status().health in UP
