"""``harvestbot bench can``: the CAN side under load. Two arms and the punnet station stream
status at 40 Hz (real time) while both arms move, the real perception pipeline runs on a rendered
frame in a worker thread, again and again (``--perception``), and the operator console serves
three websocket clients that read everything it sends (``--console-clients``); measured: latency
from the newest status frame on the bus to the arm status a subscriber receives (median, p99),
status frames lost, and how fast a pause and a quick stop take effect (command to axes halted,
from the emulated drives' motion, and as first seen in the 40 Hz status).

Runs the real driver against the emulated drives on python-can's ``virtual`` interface (no wire
timing is modelled). By default both sides read it on the event loop (``LoopVirtualBus``), as
python-can reads a SocketCAN bus (a bus with a file descriptor: ``loop.add_reader``, no thread);
``--bus thread`` gives each its own Notifier thread, the virtual interface's default. The worker
threads run at nice ``--worker-nice`` (``core.realtime``); ``--switch-interval-ms`` sets the GIL
switch interval.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import multiprocessing
import os
import statistics
import sys
import threading
import time
from collections.abc import AsyncIterator, Callable
from typing import Any

import numpy as np

from harvestbot.cli._common import add_config_option, config_from_args
from harvestbot.core.clock import SystemClock
from harvestbot.core.geometry import Vec3
from harvestbot.core.realtime import WORKER_NICE, lower_thread_priority
from harvestbot.core.types import ArmId, ArmStatus
from harvestbot.drivers.can.arm import CanArm
from harvestbot.sim.can_emulator.hardware import EmulatedCanHardware
from harvestbot.sim.can_emulator.rig import (
    QUICK_HEARTBEAT_TIMEOUT_S,
    emulated_can_robot,
    near_home,
    quick_config,
)

HELP = "CAN status latency under perception load, frames lost, pause / quick-stop latency"
#: Targets of issue 5.
TARGET_P99_MS = 5.0
TARGET_PAUSE_MS = 50.0
TARGET_QUICK_STOP_MS = 30.0
#: A status with a speed below this counts as halted.
HALTED_MM_S = 1.0
#: Frames in flight settle within this time before "lost" is read (s).
SETTLE_S = 1.0
#: Real seconds the console's clients may take to connect (a spawned process imports viser).
CLIENTS_TIMEOUT_S = 60.0
#: How long a stop may take at most before the bench gives up on one repetition (s).
STOP_WAIT_S = 1.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the CAN benchmark."""
    add_config_option(parser)
    parser.add_argument("--seconds", type=float, default=10.0, help="streaming phase (10 s)")
    parser.add_argument("--stops", type=int, default=10, help="pauses and quick stops (10)")
    parser.add_argument(
        "--perception",
        choices=("real", "opencv", "none"),
        default="real",
        help="worker-thread load: the real perception pipeline on a rendered frame (default), "
        "a perception-sized OpenCV loop, or none",
    )
    parser.add_argument("--no-load", action="store_true", help="same as --perception none")
    parser.add_argument(
        "--perception-in",
        choices=("thread", "process"),
        default="thread",
        help="run the perception load in a worker thread, as the controller does (default), or "
        "in a process of its own (no share of this process's GIL)",
    )
    parser.add_argument(
        "--console-clients",
        type=int,
        default=3,
        help="websocket clients of an operator console served meanwhile (default 3; 0: none)",
    )
    parser.add_argument(
        "--bus",
        choices=("loop", "thread"),
        default="loop",
        help="read the virtual bus on the event loop as SocketCAN is (default) or in a thread",
    )
    parser.add_argument(
        "--worker-nice",
        type=int,
        default=0,
        help=f"nice value of the perception and console threads (default 0: the loop's own; "
        f"e.g. {WORKER_NICE} to try: a niced thread holding the GIL can keep the loop waiting)",
    )
    parser.add_argument(
        "--heartbeat-timeout",
        type=float,
        default=QUICK_HEARTBEAT_TIMEOUT_S,
        metavar="S",
        help=f"CAN heartbeat timeout, real s (default {QUICK_HEARTBEAT_TIMEOUT_S}); a loop stall "
        "longer than this faults a drive and ends the bench",
    )
    parser.add_argument(
        "--switch-interval-ms",
        type=float,
        default=None,
        help="set Python's GIL switch interval (default: leave it at 5 ms); a CPU-bound Python "
        "thread can hold the GIL that long while a CAN frame waits",
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Measure; returns the figures."""
    previous = sys.getswitchinterval()
    if args.switch_interval_ms is not None:
        sys.setswitchinterval(args.switch_interval_ms / 1000)
    try:
        result = asyncio.run(_run(args))
    finally:
        sys.setswitchinterval(previous)
    result["conditions"]["gil_switch_interval_ms"] = (
        args.switch_interval_ms if args.switch_interval_ms is not None else previous * 1000
    )
    return result


#: What each ``--perception`` load does per frame.
PERCEPTION_WORK = {
    "real": "the perception pipeline on a rendered 720p RGB-D frame of a type-A cluster",
    "opencv": "720p BGR->HSV, inRange, 5x5 open, 9x9 Gaussian blur, contours",
}


class _PerceptionLoad:
    """Perception work in a loop, in a worker thread of this process or (``in_process`` False)
    in a process of its own: the real pipeline on a rendered frame of a generated type-A scene
    (``real``), or OpenCV work of the size of one frame (``opencv``)."""

    def __init__(self, kind: str, config: Any, nice: int, *, in_process: bool = True) -> None:
        self.kind = kind
        self.work = PERCEPTION_WORK[kind]
        self.where = "a worker thread" if in_process else "a process of its own"
        self._config = config
        self._nice = nice
        self._in_process = in_process
        ctx = multiprocessing.get_context("spawn")
        self._frames = ctx.Value("l", 0) if not in_process else None
        self._niced = ctx.Value("b", 0) if not in_process else None
        self._stop_process = ctx.Event() if not in_process else None
        self._stop = threading.Event()
        self._thread_frames = 0
        self._thread_niced = False
        self._thread = threading.Thread(target=self._loop, name="perception-load", daemon=True)
        self._process = (
            None
            if in_process
            else ctx.Process(
                target=_perception_process,
                args=(kind, config, nice, self._stop_process, self._frames, self._niced),
                name="perception-load",
                daemon=True,
            )
        )

    @property
    def frames(self) -> int:
        """Frames processed so far."""
        return self._thread_frames if self._frames is None else int(self._frames.value)

    @property
    def niced(self) -> bool:
        """Whether the worker runs at the requested nice value."""
        return self._thread_niced if self._niced is None else bool(self._niced.value)

    def _loop(self) -> None:
        if self._nice:
            self._thread_niced = lower_thread_priority(self._nice)
        step = _perception_step(self.kind, self._config)
        while not self._stop.is_set():
            step()
            self._thread_frames += 1

    def __enter__(self) -> _PerceptionLoad:
        self.started = time.monotonic()
        if self._process is not None:
            self._process.start()
        else:
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._process is not None and self._stop_process is not None:
            self._stop_process.set()
            self._process.join(10.0)
        else:
            self._stop.set()
            self._thread.join()
        self.seconds = time.monotonic() - self.started


def _perception_step(kind: str, cfg: Any) -> Callable[[], object]:
    """One frame's perception work of ``kind``."""
    if kind == "real":
        from harvestbot.sim.render import render_frame
        from harvestbot.sim.scenegen import generate_type_scene
        from harvestbot.vision.pipeline import Perception

        frame = render_frame(generate_type_scene("A", 1), cfg.camera).frame
        perception = Perception(cfg.vision, cfg.camera, cfg.planning)
        return lambda: perception.process(frame, 380.0)
    import cv2

    cv2.setNumThreads(1)  # one worker thread's worth of perception, not OpenCV's pool
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (720, 1280, 3), dtype=np.uint8)

    def step() -> None:
        hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
        mask = cv2.inRange(hsv, (0, 80, 60), (12, 255, 255))
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((5, 5), np.uint8))
        blurred = cv2.GaussianBlur(image, (9, 9), 0)
        cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        float(blurred.mean())

    return step


def _perception_process(kind: str, cfg: Any, nice: int, stop: Any, frames: Any, niced: Any) -> None:
    """The perception loop as the body of a process of its own."""
    if nice:
        niced.value = int(lower_thread_priority(nice))
    step = _perception_step(kind, cfg)
    while not stop.is_set():
        step()
        with frames.get_lock():
            frames.value += 1


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if values else float("nan")


@contextlib.asynccontextmanager
async def _console_clients(n: int, nice: int) -> AsyncIterator[dict[str, Any] | None]:
    """An operator console (on the fake link: a moving two-arm robot) served from this process,
    as beside the controller, and ``n`` websocket clients that read everything it sends, in a
    process of their own as browsers are; None for n = 0. Started and stopped in a worker
    thread: the loop keeps serving the CAN bus meanwhile."""
    if n <= 0:
        yield None
        return
    from harvestbot.config.models import ConsoleConfig
    from web.console import Console
    from web.fake_link import FakeRobotLink

    link = FakeRobotLink()
    link.start()
    console = Console(link, ConsoleConfig(host="127.0.0.1", port=0), token=None)
    before = {t.ident for t in threading.enumerate()}
    ctx = multiprocessing.get_context("spawn")
    stop, connected = ctx.Event(), ctx.Event()
    clients: Any = None
    try:
        with contextlib.redirect_stdout(sys.stderr):  # viser's banner is not the bench's output
            await asyncio.to_thread(console.start)
        clients = ctx.Process(
            target=_clients_process, args=(console.port, n, stop, connected), daemon=True
        )
        clients.start()
        if not await asyncio.to_thread(connected.wait, CLIENTS_TIMEOUT_S):
            raise RuntimeError(f"the {n} console clients did not connect")
        niced = _nice_new_threads(before, nice) if nice else 0
        yield {"clients": n, "threads_niced": niced}
    finally:
        stop.set()
        if clients is not None and clients.is_alive():
            await asyncio.to_thread(clients.join, 5.0)
        await asyncio.to_thread(console.stop)
        link.stop()


def _clients_process(port: int, n: int, stop: Any, connected: Any) -> None:
    """``n`` raw websocket clients of the console (``bench_console.raw_clients``) until ``stop``."""
    from harvestbot.cli.bench_console import raw_clients

    with raw_clients(port, n):
        connected.set()
        stop.wait()


def _nice_new_threads(before: set[int | None], nice: int) -> int:
    """Lower the priority of the threads started since ``before`` was taken (the console's)."""
    setpriority = getattr(os, "setpriority", None)
    count = 0
    for t in threading.enumerate():
        if t.ident in before or t.native_id is None or setpriority is None:
            continue
        with contextlib.suppress(OSError):
            setpriority(os.PRIO_PROCESS, t.native_id, nice)
            count += 1
    return count


async def _run(args: argparse.Namespace) -> dict[str, Any]:
    config = quick_config(
        f"bench-can-{os.getpid()}",
        base=config_from_args(args),
        heartbeat_timeout_s=args.heartbeat_timeout,
    )
    clock = SystemClock()
    kind = "none" if args.no_load else args.perception
    on_loop = args.bus == "loop"
    rig_cm = emulated_can_robot(config, clock, initial_mm=near_home(config), loop_bus=on_loop)
    async with rig_cm as rig:
        robot, hw = rig.robot, rig.hw
        arms = [robot.arms[a] for a in (ArmId.ARM1, ArmId.ARM2) if a in robot.arms]
        await asyncio.gather(*(a.home() for a in arms), robot.station.home())
        load = (
            None
            if kind == "none"
            else _PerceptionLoad(
                kind, config, args.worker_nice, in_process=args.perception_in == "thread"
            )
        )
        async with _console_clients(args.console_clients, args.worker_nice) as console:
            with load if load is not None else contextlib.nullcontext():
                stream = await _stream(robot.network, arms, clock, args.seconds)
                # Park the other arm well clear of the collision frame before each stop test.
                await _park(arms, ArmId.ARM2, Vec3(1150.0, 50.0, 50.0))
                pauses = await _stops(hw, arms[0], clock, args.stops, quick=False)
                await _park(arms, ArmId.ARM1, Vec3(100.0, 50.0, 50.0))
                quick = await _stops(hw, arms[-1], clock, max(1, args.stops // 2), quick=True)
        loadavg = os.getloadavg()
    result: dict[str, Any] = {
        "conditions": {
            "cpu_count": os.cpu_count(),
            "loadavg_1min_after": round(loadavg[0], 2),
            "perception_load": None
            if load is None
            else {
                "frames": load.frames,
                "fps": round(load.frames / load.seconds, 1),
                "work": load.work,
                "where": load.where,
                "niced": load.niced,
            },
            "console": console,
            "worker_nice": args.worker_nice,
            "bus": "python-can virtual, read on the event loop (as SocketCAN)"
            if on_loop
            else "python-can virtual, read in Notifier threads",
        },
        "stream": stream,
        "pause": pauses,
        "quick_stop": quick,
    }
    result["targets"] = {
        "p99_latency_ms": TARGET_P99_MS,
        "p99_met": stream["latency_p99_ms"] <= TARGET_P99_MS,
        "zero_lost_met": stream["frames_lost"] == 0,
        "pause_ms": TARGET_PAUSE_MS,
        "pause_met": pauses["effect_max_ms"] <= TARGET_PAUSE_MS,
        "quick_stop_ms": TARGET_QUICK_STOP_MS,
        "quick_stop_met": quick["effect_max_ms"] <= TARGET_QUICK_STOP_MS,
    }
    return result


async def _settled_lost(network: Any) -> int:
    """TPDOs lost so far. Frames still queued count as owed for a moment, so take the least
    value seen over a short settling time (the virtual bus itself never drops a frame)."""
    least = network.lost_pdos()
    deadline = time.monotonic() + SETTLE_S
    while least > 0 and time.monotonic() < deadline:
        await asyncio.sleep(0.02)
        least = min(least, network.lost_pdos())
    return int(least)


async def _park(arms: list[CanArm], which: ArmId, where: Vec3) -> None:
    for arm in arms:
        if arm.arm_id == which:
            await arm.move_to(where, 400.0)


async def _stream(
    network: Any, arms: list[CanArm], clock: SystemClock, seconds: float
) -> dict[str, Any]:
    latencies: list[float] = []
    in_process: list[float] = []
    counts = {a.device: 0 for a in arms}

    async def listen(arm: CanArm) -> None:
        async for status in arm.subscribe():
            now = time.time()
            times = arm.frame_times(status)
            if times is not None:
                latencies.append((now - times[0]) * 1000)
                in_process.append((now - times[1]) * 1000)
            counts[arm.device] += 1

    async def shuttle(arm: CanArm, a: Vec3, b: Vec3) -> None:
        while True:
            await arm.move_to(a, 500.0)
            await arm.move_to(b, 500.0)

    lost0, late0 = await _settled_lost(network), network.late_pdos()
    incomplete0 = sum(a.published_incomplete for a in arms)
    points = {
        "arm1": (Vec3(100, 100, 100), Vec3(450, 400, 300)),
        "arm2": (Vec3(1100, 100, 100), Vec3(750, 400, 300)),
    }
    tasks = [asyncio.create_task(listen(a), name=f"bench-listen-{a.device}") for a in arms]
    tasks += [
        asyncio.create_task(shuttle(a, *points[a.device]), name=f"bench-move-{a.device}")
        for a in arms
    ]
    t0 = time.monotonic()
    await clock.sleep(seconds)
    elapsed = time.monotonic() - t0
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    for arm in arms:
        arm._hold = False
    return {
        "seconds": round(elapsed, 2),
        "statuses": counts,
        "expected_per_arm": round(elapsed / network.config.sync_period_s),
        "latency_median_ms": round(statistics.median(latencies), 3) if latencies else None,
        "latency_p99_ms": round(_percentile(latencies, 99), 3),
        "latency_max_ms": round(max(latencies), 3) if latencies else None,
        "reader_to_subscriber_median_ms": round(statistics.median(in_process), 3)
        if in_process
        else None,
        "reader_to_subscriber_p99_ms": round(_percentile(in_process, 99), 3),
        "frames_lost": await _settled_lost(network) - lost0,
        "frames_late": network.late_pdos() - late0,
        "statuses_incomplete": sum(a.published_incomplete for a in arms) - incomplete0,
    }


async def _stops(
    hw: EmulatedCanHardware, arm: CanArm, clock: SystemClock, n: int, *, quick: bool
) -> dict[str, Any]:
    """Command a pause (or quick stop) mid-move; time until every axis is halted."""
    effect: list[float] = []
    observed: list[float] = []
    speeds: list[float] = []
    one = arm.arm_id == ArmId.ARM1
    a, b = (
        (Vec3(100, 50, 50), Vec3(800, 400, 300))
        if one
        else (Vec3(1100, 50, 50), Vec3(950, 150, 150))
    )
    drives = [hw.drive(arm.arm_id, axis) for axis in ("x", "y", "z")]
    for k in range(n):
        start, end = (a, b) if k % 2 == 0 else (b, a)
        await arm.move_to(start, 600.0)
        move = asyncio.create_task(arm.move_to(end, 600.0), name="bench-stop-move")
        duration_s = 0.35 if one else 0.2
        await clock.sleep(duration_s)
        speeds.append(arm.status().speed_mm_s)
        for d in drives:
            d.stop_done_s = None
        t0 = clock.now()
        await (arm.quick_stop() if quick else arm.pause())
        seen = await _first_halted_status(arm, t0, clock)
        done = [d.stop_done_s for d in drives if d.stop_done_s is not None]
        if done:
            effect.append((max(done) - t0) * 1000)
        if seen is not None:
            observed.append((seen - t0) * 1000)
        if quick:
            with contextlib.suppress(Exception):
                await move
            await arm.reset()
            await arm.home()
        else:
            await arm.resume()
            await move
    return {
        "repetitions": n,
        "speed_at_command_mm_s": round(statistics.median(speeds), 1) if speeds else None,
        "effect_median_ms": round(statistics.median(effect), 2) if effect else None,
        "effect_max_ms": round(max(effect), 2) if effect else float("inf"),
        "seen_in_status_median_ms": round(statistics.median(observed), 2) if observed else None,
        "seen_in_status_max_ms": round(max(observed), 2) if observed else None,
    }


async def _first_halted_status(arm: CanArm, t0: float, clock: SystemClock) -> float | None:
    async def wait() -> float:
        status: ArmStatus
        async for status in arm.subscribe():
            if status.speed_mm_s < HALTED_MM_S:
                return clock.now()
        return clock.now()

    try:
        async with asyncio.timeout(STOP_WAIT_S):
            return await wait()
    except TimeoutError:
        return None


def report(result: dict[str, Any]) -> str:
    """The figures as text."""
    c, s, p, q, t = (result[k] for k in ("conditions", "stream", "pause", "quick_stop", "targets"))
    load = c["perception_load"]
    load_text = (
        "no perception load"
        if load is None
        else (f"perception load {load['fps']} frames/s in {load['where']} ({load['work']})")
    )
    console = c["console"]
    console_text = (
        "no console"
        if console is None
        else f"console with {console['clients']} websocket clients reading everything"
    )
    yes = {True: "met", False: "NOT met"}
    return "\n".join(
        [
            f"CAN bench on {c['bus']}; {c['cpu_count']} CPUs, "
            f"load average {c['loadavg_1min_after']}",
            f"  {load_text}; {console_text}; worker threads at nice {c['worker_nice']}; "
            f"GIL switch interval {c['gil_switch_interval_ms']} ms",
            f"  status stream {s['seconds']} s: {s['statuses']} "
            f"(expected {s['expected_per_arm']} per arm)",
            f"  latency frame -> subscriber: median {s['latency_median_ms']} ms, p99 "
            f"{s['latency_p99_ms']} ms, max {s['latency_max_ms']} ms "
            f"(target p99 <= {t['p99_latency_ms']} ms: {yes[t['p99_met']]})",
            f"  of which our reader task -> subscriber: median "
            f"{s['reader_to_subscriber_median_ms']} ms, p99 {s['reader_to_subscriber_p99_ms']} ms",
            f"  status frames lost {s['frames_lost']} (late {s['frames_late']}, statuses published "
            f"incomplete {s['statuses_incomplete']}; target 0 lost: {yes[t['zero_lost_met']]})",
            f"  pause at {p['speed_at_command_mm_s']} mm/s: axes halted after median "
            f"{p['effect_median_ms']} ms, max {p['effect_max_ms']} ms (target {t['pause_ms']} ms: "
            f"{yes[t['pause_met']]}); seen in status after median "
            f"{p['seen_in_status_median_ms']} ms",
            f"  quick stop at {q['speed_at_command_mm_s']} mm/s: halted after median "
            f"{q['effect_median_ms']} ms, max {q['effect_max_ms']} ms (target {t['quick_stop_ms']} "
            f"ms: {yes[t['quick_stop_met']]}); seen in status after median "
            f"{q['seen_in_status_median_ms']} ms",
        ]
    )
