"""The emulated UART: bytes take 10 bits each at the link's baud rate."""

from __future__ import annotations

import contextlib
import time

import pytest
from gripper_rig import TIMEOUTS

from harvestbot.drivers.gripper import SerialGripper
from harvestbot.sim.gripper_fw import FirmwareTiming, SerialLine, start_emulated_gripper
from harvestbot.sim.gripper_world import StaticGripperWorld

BAUD = 115200


def test_serial_line_queues_bytes():
    line = SerialLine(BAUD)
    assert line.delay_s(10, 0.0) == pytest.approx(100 / BAUD)
    # Sent while the first is still on the line: waits for it.
    assert line.delay_s(10, 0.0) == pytest.approx(200 / BAUD)
    assert line.delay_s(1, 1.0) == pytest.approx(10 / BAUD)


@pytest.fixture
async def slow_gripper():
    link = await start_emulated_gripper(
        StaticGripperWorld(), timing=FirmwareTiming.fast(), baud=BAUD
    )
    g = await SerialGripper.connect(link.url, device="gripper1", timeouts=TIMEOUTS)
    yield g
    await g.close()
    await link.close()


async def test_a_round_trip_takes_at_least_the_transmission_time(slow_gripper):
    t0 = time.perf_counter()
    for _ in range(5):
        await slow_gripper.read_ir()
    per_request_s = (time.perf_counter() - t0) / 5
    # READ_IR: 7 bytes out, 17 bytes back.
    assert per_request_s >= (7 + 17) * 10 / BAUD


async def test_the_line_caps_the_stream_rate(slow_gripper):
    n = 0
    t0 = time.perf_counter()
    async with contextlib.aclosing(slow_gripper.stream_ir(1000)) as stream:
        async for _ in stream:
            n += 1
            if time.perf_counter() - t0 >= 0.3:
                break
    elapsed = time.perf_counter() - t0
    line_limit_hz = BAUD / 10 / 17  # one IR_SAMPLE frame is 17 bytes on the wire
    assert n <= line_limit_hz * elapsed + 5
