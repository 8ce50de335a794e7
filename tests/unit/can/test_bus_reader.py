"""``BusReader``: a bus with a file descriptor is read on the loop, a whole burst per wake-up."""

import asyncio

import can

from harvestbot.drivers.can.reception import BusReader
from harvestbot.sim.can_emulator.loop_bus import LoopVirtualBus, frames_waiting

BURST = 21  # one 40 Hz cycle of two arms and the station


async def _iterations_until(reader: can.AsyncBufferedReader, n: int, limit: int = 100) -> int:
    for i in range(1, limit + 1):
        await asyncio.sleep(0)
        if reader.buffer.qsize() >= n:
            return i
    return limit


async def test_a_burst_is_read_in_one_wake_up_where_a_notifier_takes_a_frame_per_iteration():
    loop = asyncio.get_running_loop()
    sender = LoopVirtualBus(channel="bus-reader-burst")
    ours, theirs = LoopVirtualBus(channel="bus-reader-burst"), LoopVirtualBus(channel="other")
    sender_other = LoopVirtualBus(channel="other")
    fast, slow = can.AsyncBufferedReader(), can.AsyncBufferedReader()
    reader = BusReader(ours, fast, loop)
    notifier = can.Notifier(theirs, [slow], loop=loop)
    try:
        assert reader.on_loop
        for i in range(BURST):
            sender.send(can.Message(arbitration_id=0x180 + i, data=b"\x01"))
            sender_other.send(can.Message(arbitration_id=0x180 + i, data=b"\x01"))
        assert await _iterations_until(fast, BURST) <= 3
        assert await _iterations_until(slow, BURST) >= BURST // 2
        assert frames_waiting("bus-reader-burst") == 0 and fast.buffer.qsize() == BURST
    finally:
        reader.stop()
        notifier.stop()
        for bus in (sender, ours, theirs, sender_other):
            bus.shutdown()


async def test_a_bus_without_a_file_descriptor_gets_a_notifier_thread():
    loop = asyncio.get_running_loop()
    a = can.Bus(interface="virtual", channel="bus-reader-thread")
    b = can.Bus(interface="virtual", channel="bus-reader-thread")
    buffered = can.AsyncBufferedReader()
    reader = BusReader(b, buffered, loop)
    try:
        assert not reader.on_loop
        a.send(can.Message(arbitration_id=0x701, data=b"\x05"))
        msg = await asyncio.wait_for(buffered.get_message(), 2.0)
        assert msg.arbitration_id == 0x701 and reader.error() is None
    finally:
        reader.stop()
        a.shutdown()
        b.shutdown()
