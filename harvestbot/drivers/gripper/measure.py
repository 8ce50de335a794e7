"""Link measurements for commissioning and the benchmark: request round-trip latency and the IR
stream rate actually achieved (``harvestbot hw gripper ping|sensors --stream``, ``bench gripper``).
"""

from __future__ import annotations

import contextlib
import itertools
import statistics
import time
from typing import Any

from harvestbot.drivers.gripper.driver import SerialGripper


def _percentile(values: list[float], q: float) -> float:
    s = sorted(values)
    if not s:
        return float("nan")
    k = min(len(s) - 1, max(0, round(q * (len(s) - 1))))
    return s[k]


async def measure_round_trip(gripper: SerialGripper, count: int) -> dict[str, Any]:
    """Send ``count`` READ_IR requests (the scanning loop's request: 7 bytes out, 17 back) one
    after another; latency figures in milliseconds."""
    rtts: list[float] = []
    for _ in range(count):
        t0 = time.perf_counter()
        await gripper.read_ir()
        rtts.append(time.perf_counter() - t0)
    ms = [r * 1000.0 for r in rtts]
    return {
        "request": "READ_IR",
        "requests": count,
        "rtt_median_ms": statistics.median(ms),
        "rtt_p99_ms": _percentile(ms, 0.99),
        "rtt_max_ms": max(ms),
    }


async def measure_stream(gripper: SerialGripper, rate_hz: float, seconds: float) -> dict[str, Any]:
    """Stream IR at ``rate_hz`` for ``seconds``; the rate achieved between the first and the last
    sample, the largest gap between samples, and the link's loss counters over the run."""
    lost0, dropped0 = gripper.stats.stream_lost, gripper.stats.stream_dropped
    corrupt0 = gripper.stats.corrupt_frames
    stamps: list[float] = []
    async with contextlib.aclosing(gripper.stream_ir(rate_hz)) as stream:
        async for _ in stream:
            stamps.append(time.perf_counter())
            if stamps[-1] - stamps[0] >= seconds:
                break
    span = stamps[-1] - stamps[0] if len(stamps) > 1 else 0.0
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    return {
        "requested_hz": rate_hz,
        "achieved_hz": (len(stamps) - 1) / span if span > 0 else 0.0,
        "samples": len(stamps),
        "seconds": span,
        "max_gap_ms": max(gaps) * 1000.0 if gaps else 0.0,
        "p99_gap_ms": _percentile(gaps, 0.99) * 1000.0 if gaps else 0.0,
        "lost": gripper.stats.stream_lost - lost0,
        "dropped": gripper.stats.stream_dropped - dropped0,
        "corrupt_frames": gripper.stats.corrupt_frames - corrupt0,
    }
