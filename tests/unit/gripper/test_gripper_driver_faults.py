"""The real driver against the firmware emulator on a pty: every injected fault ends within a
bounded time, either recovered or as a clear error naming the gripper and the reason."""

from __future__ import annotations

import asyncio
import contextlib
import time

import pytest
from gripper_rig import TIMEOUTS, take

from harvestbot.core.errors import ConfigurationError, DeviceError, DeviceTimeout
from harvestbot.drivers.gripper import LinkState, SerialGripper
from harvestbot.sim.gripper_fw import FirmwareTiming, GripperFirmware, TcpLink
from harvestbot.sim.gripper_world import StaticGripperWorld


async def take_after(stream, rig, counter, n):
    """``n`` readings that arrived after the link counter ``counter`` went up (readings queued
    before the fault are skipped)."""
    while getattr(rig.gripper.stats, counter) == 0:
        await take(stream, 1)
    return await take(stream, n)


#: Scheduling slack on a loaded CI machine (2 cores shared by many test processes).
LOAD_SLACK_S = 1.0
#: Worst case of one request: every attempt times out.
REQUEST_BOUND_S = (TIMEOUTS.retries + 1) * TIMEOUTS.reply_s + LOAD_SLACK_S


async def test_waits_for_the_reset_banner(make_rig):
    rig = await make_rig(
        timing=FirmwareTiming(boot_s=0.15, fingers_s=0.01, cut_s=0.01, clamps_s=0.01)
    )
    assert rig.gripper.state is LinkState.READY
    assert rig.gripper.firmware is not None
    assert rig.gripper.firmware.reset_cause is not None
    assert rig.fw.counters.boots == 1
    assert (await rig.gripper.read_ir()).sees_object


async def test_board_without_reset_answers_version_instead(make_rig):
    rig = await make_rig(reset_on_open=False)
    assert rig.gripper.state is LinkState.READY
    assert rig.fw.counters.boots == 0  # no banner was ever sent
    assert rig.gripper.firmware is not None
    assert rig.gripper.firmware.reset_cause is None  # learnt from VERSION


async def test_silent_board_fails_open_with_a_clear_timeout(make_rig):
    rig = await make_rig(connect=False)
    rig.fw.drop_next_replies(1000)
    rig.fw.timing = FirmwareTiming(boot_s=10.0)  # banner never comes within the test
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout, match=r"gripper2: no reset banner within 0\.3 s"):
        await rig.gripper.open()
    assert time.monotonic() - t0 < TIMEOUTS.banner_s + REQUEST_BOUND_S
    assert rig.gripper.state is LinkState.DISCONNECTED


async def test_missing_port_is_a_device_error():
    g = SerialGripper("/nonexistent/ttyUSB9", device="gripper1", timeouts=TIMEOUTS)
    with pytest.raises(DeviceError, match=r"gripper1: cannot open /nonexistent/ttyUSB9"):
        await g.open()


def test_sim_url_is_for_the_composition_root():
    with pytest.raises(ConfigurationError, match="sim:// port names an emulated gripper"):
        SerialGripper("sim://gripper1")


async def test_lost_reply_is_retried_and_the_cut_happens_once(rig):
    rig.fw.drop_next_replies(1)
    assert await rig.gripper.cut() is True
    assert rig.world.cuts == 1  # the retry was answered from the firmware's reply cache
    assert rig.fw.counters.duplicates >= 1
    assert rig.gripper.stats.retries >= 1
    assert rig.gripper.stats.timeouts >= 1


async def test_no_reply_at_all_times_out_naming_the_request(rig):
    rig.fw.drop_next_replies(100)
    t0 = time.monotonic()
    with pytest.raises(
        DeviceTimeout, match=r"gripper2: no reply to READ_IR within 0\.1 s \(3 attempts"
    ):
        await rig.gripper.read_ir()
    assert time.monotonic() - t0 < REQUEST_BOUND_S
    assert rig.gripper.stats.timeouts == 3
    rig.fw.drop_next_replies(-rig.fw._drop_replies)  # the board answers again
    assert (await rig.gripper.read_ir()).sees_object


async def test_corrupt_replies_are_counted_dropped_and_retried(rig):
    rig.fw.corrupt_next_replies(2)
    reading = await rig.gripper.read_ir()
    assert reading.sees_object
    assert rig.gripper.stats.corrupt_frames == 2
    assert rig.gripper.stats.retries >= 2


async def test_garbage_between_frames_is_counted_and_harmless(rig):
    before = rig.gripper.stats.corrupt_frames
    for _ in range(5):
        rig.fw.inject_garbage(data=b"\x13\x37\xde\xad\x00\xbe\xef")  # noise with a delimiter in it
    assert (await rig.gripper.read_ir()).sees_object
    assert rig.gripper.stats.corrupt_frames >= before + 5
    assert rig.gripper.stats.retries == 0  # noise between frames spoils no reply


async def test_corrupt_request_is_counted_by_the_firmware(rig):
    rig.gripper._conn.transport.write(b"\x00\x05\x01\x01\x3e\x1e\x00")  # VERSION with a bad CRC
    status = await rig.gripper.status()
    assert status.rx_corrupt == 1


async def test_firmware_error_is_not_retried(rig):
    rig.fw.stall_next_action()
    with pytest.raises(DeviceError, match="gripper2: SET_FINGERS: a servo did not reach"):
        await rig.gripper.set_fingers(False)
    assert rig.gripper.stats.retries == 0
    await rig.gripper.set_fingers(False)
    assert not rig.world.fingers_open


async def test_reset_mid_request_is_recovered_by_the_retry(make_rig):
    rig = await make_rig(timing=FirmwareTiming(boot_s=0.02, clamps_s=0.05))
    task = asyncio.create_task(rig.gripper.set_clamps(True))
    await asyncio.sleep(0.02)  # the firmware is moving the clamps
    assert not rig.world.clamps_open
    rig.fw.reset()
    await task
    assert rig.world.clamps_open
    assert rig.gripper.stats.resets_seen == 1
    # The interrupted request was sent again after the boot, once the state was verified.
    assert rig.gripper.restores == 1
    assert rig.fw.counters.boots == 2


async def test_stream_survives_a_firmware_reset(rig):
    async with contextlib.aclosing(rig.gripper.stream_ir(200)) as stream:
        await take(stream, 5)
        rig.fw.reset()
        after = await asyncio.wait_for(take_after(stream, rig, "stream_restarts", 5), 2.0)
    assert len(after) == 5
    assert rig.gripper.stats.resets_seen == 1
    assert rig.gripper.stats.stream_restarts >= 1
    assert rig.fw.stream_rate_hz == 0  # closing the iterator stopped the stream


async def test_stream_counts_lost_samples(rig):
    async with contextlib.aclosing(rig.gripper.stream_ir(500)) as stream:
        await take(stream, 3)
        rig.fw._event_seq += 4  # four events "lost on the wire"
        for _ in range(500):  # readings queued before the gap come first
            await take(stream, 1)
            if rig.gripper.stats.stream_lost:
                break
    assert rig.gripper.stats.stream_lost == 4


async def test_port_vanishing_and_coming_back(rig):
    await rig.link.unplug(replug_after_s=0.1)
    t0 = time.monotonic()
    assert (await rig.gripper.read_ir()).sees_object  # waits for the port to come back
    assert time.monotonic() - t0 < TIMEOUTS.reconnect_s
    assert rig.gripper.stats.reconnects == 1
    assert rig.fw.counters.boots == 2  # the reopened board reset and sent its banner


async def test_port_gone_for_good_is_a_clear_offline_error(rig):
    await rig.link.unplug()
    t0 = time.monotonic()
    with pytest.raises(DeviceError, match=r"gripper2: offline: .* not back within 0.6 s"):
        await rig.gripper.read_ir()
    assert time.monotonic() - t0 < TIMEOUTS.reconnect_s + REQUEST_BOUND_S
    # The supervisor keeps trying to reopen the port (CONNECTING while an attempt runs).
    assert rig.gripper.state in (LinkState.DISCONNECTED, LinkState.CONNECTING)


async def test_stream_survives_the_port_vanishing(rig):
    async with contextlib.aclosing(rig.gripper.stream_ir(200)) as stream:
        await take(stream, 5)
        await rig.link.unplug(replug_after_s=0.05)
        after = await asyncio.wait_for(take_after(stream, rig, "reconnects", 5), 3.0)
    assert len(after) == 5
    assert rig.gripper.stats.reconnects == 1


async def test_stream_gives_up_when_the_board_stays_silent(rig):
    async with contextlib.aclosing(rig.gripper.stream_ir(200)) as stream:
        await take(stream, 2)
        rig.fw._set_stream(0)  # the board stops streaming ...
        rig.fw.drop_next_replies(1000)  # ... and answers nothing
        t0 = time.monotonic()
        with pytest.raises(DeviceTimeout, match="gripper2"):
            await take(stream, 100)  # readings already queued come out first
        assert time.monotonic() - t0 < 4 * (0.1 + REQUEST_BOUND_S)


async def test_driver_over_a_socket():
    world = StaticGripperWorld()
    link = await TcpLink(GripperFirmware(world, timing=FirmwareTiming.fast())).start()
    g = await SerialGripper.connect(link.url, device="gripper1", timeouts=TIMEOUTS)
    try:
        assert link.url.startswith("socket://127.0.0.1:")
        assert (await g.read_ir()).sees_object
        assert await g.cut() is True
    finally:
        await g.close()
        await link.close()


async def test_a_second_driver_on_the_same_port_is_refused(rig):
    other = SerialGripper(rig.link.url, device="gripper2", timeouts=TIMEOUTS)
    with pytest.raises(DeviceError, match=r"gripper2: cannot open .*lock"):
        await other.open()
    assert (await rig.gripper.read_ir()).sees_object


async def test_a_reset_during_a_cut_closes_the_fingers_again_before_the_cut(make_rig):
    rig = await make_rig(timing=FirmwareTiming(boot_s=0.02, fingers_s=0.01, cut_s=0.05))
    await rig.gripper.set_fingers(False)
    fingers_at_cut: list[bool] = []
    on_cut = rig.world.on_cut

    def cut_seen() -> bool:
        fingers_at_cut.append(rig.world.fingers_open)
        return on_cut()

    rig.world.on_cut = cut_seen
    task = asyncio.create_task(rig.gripper.cut())
    await asyncio.sleep(0.02)  # the cutter is closing
    rig.fw.reset()  # power-on state: fingers open
    assert await task  # carried out once after the restore, verified
    assert fingers_at_cut == [False]  # the fingers were closed again before the cut
    assert rig.gripper.restores == 1 and rig.fw.counters.boots == 2
    assert rig.gripper.fault_counters()[(rig.gripper.device, "firmware_reset")] == 1


async def test_a_reset_between_requests_is_restored_before_the_next(rig):
    await rig.gripper.set_clamps(True)
    rig.fw.reset()  # clamps close at power-on
    await asyncio.sleep(0.1)  # the banner arrives while nothing is in flight
    assert not rig.world.clamps_open
    await rig.gripper.read_ir()
    assert rig.world.clamps_open and rig.gripper.restores == 1


async def test_a_gripper_that_cannot_be_restored_fails_the_request_naming_the_reset(make_rig):
    from harvestbot.drivers.gripper.driver import ResetNotRestored

    rig = await make_rig(timing=FirmwareTiming(boot_s=0.02, fingers_s=0.01, cut_s=0.05))
    await rig.gripper.set_fingers(False)
    task = asyncio.create_task(rig.gripper.cut())
    await asyncio.sleep(0.02)
    rig.fw.reset()
    rig.fw.stall_next_action()  # the fingers will not close again
    with pytest.raises(ResetNotRestored, match="firmware reset during CUT: could not restore"):
        await task
    assert rig.world.cuts == 0  # nothing was cut with the fingers open
