"""The firmware emulator spoken to with raw frames over its pty (no driver in between)."""

from __future__ import annotations

import asyncio

import pytest
import serial_asyncio_fast

from harvestbot.drivers.gripper import messages as m
from harvestbot.drivers.gripper.codec import Frame, FrameDecoder, encode_frame
from harvestbot.sim.gripper_fw import FirmwareTiming, start_emulated_gripper
from harvestbot.sim.gripper_world import StaticGripperWorld

READ_S = 0.5


class Raw:
    def __init__(self, reader, writer):
        self.reader, self.writer = reader, writer
        self.decoder = FrameDecoder()
        self.frames: list[Frame] = []

    def send(self, frame: Frame | bytes) -> None:
        self.writer.write(frame if isinstance(frame, bytes) else encode_frame(frame))

    async def next(self, skip_events: bool = True) -> Frame:
        async def read():
            while True:
                while self.frames:
                    f = self.frames.pop(0)
                    if not (skip_events and f.type == m.MsgType.IR_SAMPLE):
                        return f
                self.frames += list(self.decoder.feed(await self.reader.read(256)))

        return await asyncio.wait_for(read(), READ_S)


@pytest.fixture
async def raw():
    world = StaticGripperWorld()
    link = await start_emulated_gripper(world, timing=FirmwareTiming.fast())
    reader, writer = await serial_asyncio_fast.open_serial_connection(url=link.url, baudrate=115200)
    r = Raw(reader, writer)
    r.world, r.link = world, link
    try:
        yield r
    finally:
        writer.close()
        await asyncio.sleep(0.05)  # the transport closes the port in a worker thread
        await link.close()


async def test_banner_then_requests(raw):
    boot = await raw.next()
    assert boot.type == m.MsgType.BOOT
    assert boot.seq == 1
    assert m.unpack_boot(boot.payload).reset_cause is m.ResetCause.EXTERNAL
    raw.send(Frame(9, m.MsgType.VERSION))
    reply = await raw.next()
    assert (reply.seq, reply.type) == (9, 0x81)
    assert m.unpack_version(reply.payload).protocol == m.PROTOCOL_VERSION


async def test_errors(raw):
    await raw.next()
    cases = [
        (Frame(1, 0x55), m.ErrorCode.UNKNOWN_TYPE),
        (Frame(2, m.MsgType.READ_IR, b"\x01"), m.ErrorCode.BAD_LENGTH),
        (Frame(3, m.MsgType.SET_FINGERS, b""), m.ErrorCode.BAD_LENGTH),
        (Frame(4, m.MsgType.STREAM_IR, m.pack_u16(5000)), m.ErrorCode.BAD_ARGUMENT),
    ]
    for frame, code in cases:
        raw.send(frame)
        reply = await raw.next()
        assert reply.seq == frame.seq
        assert m.unpack_error(reply.payload) == (frame.type, code)


async def test_duplicate_request_is_answered_from_the_cache(raw):
    await raw.next()
    raw.send(Frame(5, m.MsgType.CUT))
    first = await raw.next()
    raw.send(Frame(5, m.MsgType.CUT))
    second = await raw.next()
    assert first == second
    assert raw.world.cuts == 1
    raw.send(Frame(6, m.MsgType.CUT))
    await raw.next()
    assert raw.world.cuts == 2


async def test_emitters_off_stops_the_stream_and_blocks_ir(raw):
    await raw.next()
    raw.send(Frame(1, m.MsgType.STREAM_IR, m.pack_u16(500)))
    assert (await raw.next()).type == m.reply_type(m.MsgType.STREAM_IR)
    sample = await raw.next(skip_events=False)
    assert sample.type == m.MsgType.IR_SAMPLE
    raw.send(Frame(2, m.MsgType.SET_EMITTERS, m.pack_flag(False)))
    assert (await raw.next()).type == m.reply_type(m.MsgType.SET_EMITTERS)
    assert raw.link.firmware.stream_rate_hz == 0
    raw.send(Frame(3, m.MsgType.READ_IR))
    reply = await raw.next()
    assert m.unpack_error(reply.payload)[1] is m.ErrorCode.EMITTERS_OFF


async def test_input_during_boot_is_ignored(raw):
    raw.send(Frame(1, m.MsgType.VERSION))  # the bootloader is still running
    boot = await raw.next()
    assert boot.type == m.MsgType.BOOT
    assert raw.link.firmware.counters.ignored_while_booting > 0
    with pytest.raises(TimeoutError):
        await raw.next()
