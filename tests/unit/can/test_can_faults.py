"""Every injected CAN fault ends, within a bounded time, in a recovered state or a clear
DeviceError naming device, axis and reason; no command but reset reaches a faulted axis; losing
the controller heartbeat stops the drives."""

from __future__ import annotations

import asyncio
import contextlib
import itertools

import pytest

from harvestbot.core.clock import ScaledClock
from harvestbot.core.errors import DeviceError, DeviceTimeout, SafetyError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId, Axis, DeviceHealth
from harvestbot.drivers.can import codec
from harvestbot.sim.can_emulator.rig import emulated_can_robot, near_home, quick_config

#: Up and not faulted; stale is a late status on a loaded test machine (a sped-up clock
#: turns its loop lag into status age), not a fault.
UP = (DeviceHealth.NORMAL, DeviceHealth.STALE)

#: Clock speed-up of these tests (wire latency is real; 4x keeps it small in clock time).
CLOCK_SPEED = 4.0
#: Upper bound, in real seconds, for any fault to surface or clear in these tests.
BOUND_S = 3.0

_channels = itertools.count()


@pytest.fixture
async def rig():
    config = quick_config(f"faults-{next(_channels)}")
    clock = ScaledClock(CLOCK_SPEED)
    async with emulated_can_robot(config, clock, initial_mm=near_home(config)) as r:
        r.clock = clock
        yield r


async def _homed_arm1(rig):
    arm = rig.robot.arms[ArmId.ARM1]
    await arm.home()
    return arm


async def _wait_for(predicate, bound_s=BOUND_S, poll_s=0.005):
    """Poll ``predicate`` (it watches other objects' state) for at most ``bound_s``."""
    for _ in range(int(bound_s / poll_s)):
        if predicate():
            return
        await asyncio.sleep(poll_s)
    raise AssertionError(f"not true within {bound_s} s")


def _motion_frames_to(rig, node, since):
    """RPDO1/RPDO2 frames a drive received after ``since`` (clock time)."""
    return [
        f
        for t, n, f in rig.hw.record
        if n == node and t >= since and f.function in (codec.RPDO1_BASE, codec.RPDO2_BASE)
    ]


async def test_dropped_status_frames_are_counted_and_status_keeps_flowing(rig):
    arm = await _homed_arm1(rig)
    node = arm.axes[Axis.Y].node_id
    link = rig.robot.network.nodes[node]
    incomplete = arm.published_incomplete
    rig.hw.faults.drop(node, codec.TPDO2_BASE, count=3)
    published = arm.published
    await rig.clock.sleep(0.3)
    # Frames still in flight count as owed for a moment; once caught up exactly 3 are lost.
    await _wait_for(lambda: link.tpdo_lost == 3)
    assert arm.published_incomplete - incomplete >= 3  # those cycles were still published
    assert arm.published - published >= 10
    await arm.move_to(Vec3(50, 50, 50), 300)  # recovered: nothing else to do


async def test_a_lost_sdo_answer_is_retried(rig):
    net = rig.robot.network
    rig.hw.faults.drop(2, codec.SDO_TX_BASE, count=1)
    data = await net.sdo_read(2, 0x1000, 0)
    assert codec.unpack_value(data, signed=False) & 0xFFFF == 0x0192


async def test_an_sdo_that_never_answers_is_a_timeout_naming_the_axis(rig):
    net = rig.robot.network
    rig.hw.faults.drop(2, codec.SDO_TX_BASE, count=-1)
    async with asyncio.timeout(BOUND_S):
        with pytest.raises(DeviceTimeout, match="no answer") as info:
            await net.sdo_read(2, 0x1000, 0)
    assert (info.value.device, info.value.axis) == ("arm1", "y")


async def test_delayed_sdo_answers_within_and_beyond_the_timeout(rig):
    net = rig.robot.network
    timeout = rig.robot.config.can.sdo_timeout_s
    rig.hw.faults.delay(3, timeout / 3, codec.SDO_TX_BASE)
    await net.sdo_read(3, 0x1000, 0)
    rig.hw.faults.delay(3, timeout * 10, codec.SDO_TX_BASE)
    with pytest.raises(DeviceTimeout):
        await net.sdo_read(3, 0x1000, 0)


async def test_a_fault_on_command_is_a_device_error_and_needs_reset(rig):
    arm = await _homed_arm1(rig)
    rig.hw.drive(ArmId.ARM1, Axis.X).fault_on_next_set_point = 0x1000
    with pytest.raises(DeviceError, match="generic error") as info:
        await arm.move_to(Vec3(300, 50, 50), 300)
    assert (info.value.device, info.value.axis) == ("arm1", "x")
    with pytest.raises(DeviceError, match="not a blockage"):
        await arm.unblock()
    await arm.reset()
    await arm.home()
    await arm.move_to(Vec3(300, 50, 50), 300)


async def test_no_command_but_reset_reaches_a_faulted_axis(rig):
    arm = await _homed_arm1(rig)
    drive = rig.hw.drive(ArmId.ARM1, Axis.Z)
    drive.fault(0x1000, rig.clock.now())
    await _wait_for(lambda: arm.axes[Axis.Z].faulted)
    rig.hw.record = []
    since = rig.clock.now()
    for attempt in (
        arm.move_to(Vec3(100, 100, 100), 200),
        arm.home(),
        arm.unblock(),
    ):
        with pytest.raises(DeviceError):
            await attempt
    await arm.pause()
    await arm.resume()
    await rig.clock.sleep(0.1)
    assert _motion_frames_to(rig, drive.node, since) == []
    await arm.reset()
    first = _motion_frames_to(rig, drive.node, since)[:2]
    # The reset is the only thing the faulted drive hears first: 0x00 then the 0x80 edge.
    assert [codec.decode_rpdo1(f)[0] for f in first] == [codec.CW_DISABLE_VOLTAGE, 0x80]


async def test_a_silent_node_goes_offline_then_recovers_after_reset(rig):
    arm = await _homed_arm1(rig)
    node = arm.axes[Axis.Z].node_id
    rig.hw.faults.silence(node)
    await _wait_for(lambda: arm.status().health == DeviceHealth.OFFLINE)
    assert "no heartbeat" in (arm.status().fault_reason or "")
    with pytest.raises(DeviceError, match="heartbeat") as info:
        await arm.move_to(Vec3(100, 100, 100), 200)
    assert info.value.axis == "z"
    rig.hw.faults.silence(node, False)
    await _wait_for(lambda: rig.robot.network.nodes[node].online)
    await arm.reset()
    await arm.home()
    await arm.move_to(Vec3(100, 100, 100), 300)


async def test_bus_error_frames_are_counted_and_harmless(rig, caplog):
    arm = await _homed_arm1(rig)
    rig.hw.send_error_frames(40)
    await _wait_for(lambda: rig.robot.network.stats.error_frames >= 40)
    await arm.move_to(Vec3(120, 80, 60), 300)
    assert arm.status().health in UP
    # The burst is counted and logged with the window's real length in ms (one watchdog window:
    # 25 ms of clock = about 6 ms real at 4x), not the clock period in seconds.
    bursts = rig.robot.network.error_frame_bursts
    assert bursts in (1, 2)  # 2 if a window boundary split the 40 frames
    assert arm.fault_counters()[("can", "error_frame_bursts")] == bursts
    lines = [r.getMessage() for r in caplog.records if "CAN error frames in" in r.getMessage()]
    assert len(lines) == bursts
    for line in lines:
        assert line.endswith(" ms") and float(line.split(" in ")[1][:-3]) < 1000 * BOUND_S


async def test_losing_the_controller_heartbeat_stops_the_drives(rig):
    arm = await _homed_arm1(rig)
    move = asyncio.create_task(arm.move_to(Vec3(800, 20, 20), 100), name="move")
    await rig.clock.sleep(0.3)
    me = rig.robot.config.can.controller_node_id
    for drive in rig.hw.drives.values():
        rig.hw.faults.drop(drive.node, codec.HEARTBEAT_BASE, count=-1, incoming=True)
    with pytest.raises(DeviceError, match="controller heartbeat lost"):
        async with asyncio.timeout(BOUND_S):
            await move
    await rig.clock.sleep(0.05)  # the fault reaction ramp (quick-stop deceleration) ends
    x = rig.hw.axis_position_mm(ArmId.ARM1, Axis.X)
    await rig.clock.sleep(0.2)
    assert rig.hw.axis_position_mm(ArmId.ARM1, Axis.X) == pytest.approx(x, abs=0.01)
    assert x < 700
    assert me == 127
    assert all(d.state == codec.Cia402State.FAULT for d in rig.hw.drives.values())


async def test_a_weak_motor_gives_a_following_error(rig):
    arm = await _homed_arm1(rig)
    rig.hw.drive(ArmId.ARM1, Axis.X).p.max_speed_mm_s = 100.0
    with pytest.raises(DeviceError, match="following error") as info:
        await arm.move_to(Vec3(600, 20, 20), 500)
    assert info.value.axis == "x"
    await _wait_for(lambda: arm.status().health == DeviceHealth.FAULTED)


async def test_a_target_outside_the_workspace_sends_nothing(rig):
    arm = await _homed_arm1(rig)
    rig.hw.record = []
    since = rig.clock.now()
    with pytest.raises(SafetyError):
        await arm.move_to(Vec3(950, 50, 50), 200)  # arm 1 x stops at 900
    for axis in arm.axes.values():
        assert _motion_frames_to(rig, axis.node_id, since) == []


async def test_a_drive_that_restarts_is_reconfigured_by_reset(rig):
    arm = await _homed_arm1(rig)
    drive = rig.hw.drive(ArmId.ARM1, Axis.Y)
    drive.handle(codec.encode_nmt(codec.NmtCommand.RESET_NODE, drive.node), rig.clock.now())
    await _wait_for(lambda: arm.axes[Axis.Y].faulted)
    assert "restarted" in (arm.axes[Axis.Y].fault_reason or "")
    with pytest.raises(DeviceError, match="restarted"):
        await arm.move_to(Vec3(100, 100, 100), 200)
    await arm.reset()
    await arm.home()
    await arm.move_to(Vec3(100, 100, 100), 300)


async def test_a_bus_that_refuses_frames_becomes_a_clear_error(rig, monkeypatch):
    import can

    net = rig.robot.network

    def refuse(msg, timeout=None):
        raise can.CanOperationError("No buffer space available")

    monkeypatch.setattr(net.bus, "send", refuse)
    with contextlib.suppress(DeviceError):
        await net.sdo_read(1, 0x1000, 0)
    await _wait_for(lambda: net.bus_fault is not None)
    with pytest.raises(DeviceError, match="bus error"):
        net.send(codec.encode_sync())
    monkeypatch.undo()
    net.bus_fault = None  # the robot would be re-opened; let shutdown proceed
