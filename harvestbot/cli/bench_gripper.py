"""``harvestbot bench gripper``: the gripper link's request round-trip latency and the IR stream
rate achieved (target >= 100 Hz for scanning control), with the real driver talking to the
firmware emulator over a pty (or to a real gripper with ``--port``)."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import threading
from collections.abc import Iterator
from typing import Any

import cv2
import numpy as np

from harvestbot.cli._common import add_config_option, config_from_args
from harvestbot.cli.hw_gripper import open_gripper
from harvestbot.drivers.gripper.measure import measure_round_trip, measure_stream

HELP = "gripper serial link: round-trip latency and IR stream rate (emulator on a pty)"
#: The IR stream rate scanning control needs (paper section 7.2; issue 5).
TARGET_STREAM_HZ = 100.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the gripper benchmark."""
    add_config_option(parser)
    parser.add_argument("--port", metavar="URL", help="a real gripper instead of the emulator")
    parser.add_argument("--requests", type=int, default=500, help="READ_IR requests to time (500)")
    parser.add_argument("--rate", type=float, default=None, help="IR stream rate, Hz (config)")
    parser.add_argument("--seconds", type=float, default=3.0, help="stream duration (3 s)")
    parser.add_argument(
        "--load",
        action="store_true",
        help="run a perception-sized OpenCV load in a worker thread while measuring",
    )


@contextlib.contextmanager
def perception_load(enabled: bool) -> Iterator[dict[str, int]]:
    """While active, a worker thread runs colour thresholding and morphology on 640x480 frames
    back to back (the vision pipeline's kind of work, which holds the GIL between calls)."""
    stats = {"frames": 0}
    if not enabled:
        yield stats
        return
    stop = threading.Event()
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    kernel = np.ones((5, 5), np.uint8)

    def work() -> None:
        while not stop.is_set():
            hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
            mask = cv2.inRange(hsv, (0, 100, 80), (10, 255, 255))
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
            cv2.connectedComponentsWithStats(mask)
            float(np.mean(hsv[:, :, 1]))
            stats["frames"] += 1

    thread = threading.Thread(target=work, name="bench-perception-load", daemon=True)
    thread.start()
    try:
        yield stats
    finally:
        stop.set()
        thread.join()


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Measure; returns the figures."""
    return asyncio.run(_run(args))


async def _run(args: argparse.Namespace) -> dict[str, Any]:
    config = config_from_args(args)
    rate = args.rate or config.gripper.ir_stream_hz
    async with open_gripper(config, 1, args.port, sim=args.port is None) as g:
        with perception_load(args.load) as load:
            latency = await measure_round_trip(g, max(1, args.requests))
            stream = await measure_stream(g, rate, args.seconds)
        return {
            "perception_load": args.load,
            "load_frames": load["frames"],
            "port": (
                f"emulator (pty, UART modelled at {config.gripper.baud} baud)"
                if args.port is None
                else args.port
            ),
            "latency": latency,
            "stream": stream,
            "target_stream_hz": TARGET_STREAM_HZ,
            "stream_target_met": stream["achieved_hz"] >= TARGET_STREAM_HZ,
            "link": g.stats.as_dict(),
        }


def report(result: dict[str, Any]) -> str:
    """The figures as text."""
    lat, s = result["latency"], result["stream"]
    ok = "met" if result["stream_target_met"] else "NOT met"
    return "\n".join(
        [
            f"gripper link on {result['port']}"
            + (
                f", perception load running ({result['load_frames']} frames processed)"
                if result["perception_load"]
                else ""
            ),
            f"  round trip ({lat['requests']} {lat['request']} requests): "
            f"median {lat['rtt_median_ms']:.3f} ms, p99 {lat['rtt_p99_ms']:.3f} ms, "
            f"max {lat['rtt_max_ms']:.3f} ms",
            f"  IR stream: {s['achieved_hz']:.1f} Hz achieved of {s['requested_hz']:g} requested "
            f"over {s['seconds']:.2f} s ({s['samples']} samples; max gap {s['max_gap_ms']:.1f} ms,"
            f" p99 gap {s['p99_gap_ms']:.1f} ms; lost {s['lost']}, dropped {s['dropped']})",
            f"  target >= {result['target_stream_hz']:g} Hz: {ok}",
        ]
    )
