"""``harvestbot bench console``: the operator console's two targets (issue 8).

(a) Emergency stop from the click to every axis halted: for each trial the run is started, and
    once an arm moves the console's e-stop button is pressed; the time is taken from the GUI
    callback (the button's handler, as viser calls it) to the first snapshot in which the run is
    ESTOPPED and every arm's speed is zero. The same is measured from a crafted browser's
    websocket click (the message as a browser sends it, through viser's loop and pool).
(b) The 40 Hz status latency: for every new Snapshot, the time from its sample (``time_s``, on
    ``time.monotonic``) until the console has pushed it into viser's buffers; p50/p99 with no
    browser connected and with three (raw websocket clients that read everything, as a browser
    does; ``--browsers`` uses three headless Chromium pages instead). Also the link's own tick
    interval p99, to show the status source is not slowed by the browsers.

By default on the fake link; ``--sim`` plugs in the real controller's link (``harvestbot.link``)
over the simulated robot with the wire emulators, as ``harvestbot run --sim`` runs it.
"""

from __future__ import annotations

import argparse
import statistics
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from harvestbot.config.models import ConsoleConfig
from harvestbot.state import Command, CommandKind, RobotLink, RunState, Snapshot
from web.console import RENDER_HZ, Console
from web.fake_link import FakeRobotLink

HELP = "console: e-stop click-to-halt time and 40 Hz status latency with 0 and 3 browsers"
#: Target of issue 8 for the e-stop (s) and the allowed growth of the status p99 with 3 browsers.
ESTOP_TARGET_S = 0.100
STATUS_GROWTH_LIMIT = 0.10
#: An arm counts as moving above this speed (mm/s).
MOVING_MM_S = 20.0
#: Waits for the link to reach a state (s): a start takes homing and punnets first.
STATE_TIMEOUT_S = 60.0
#: The halted snapshot is looked for this often (s): well below the 40 Hz tick.
POLL_S = 0.0002
CHROMIUM = "/usr/bin/chromium"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the console benchmark."""
    parser.add_argument("--trials", type=int, default=20, help="e-stop trials (default 20)")
    parser.add_argument(
        "--seconds",
        type=float,
        default=20.0,
        help="status sampling per condition, split over the rounds (default 20)",
    )
    parser.add_argument("--clients", type=int, default=3, help="browsers in phase 2 (default 3)")
    parser.add_argument(
        "--rounds", type=int, default=3,
        help="alternate 0 and N clients this many times, pooling samples (default 3): a busy "
        "machine's drifting load then hits both conditions alike",
    )  # fmt: skip
    parser.add_argument(
        "--render-hz", type=float, default=RENDER_HZ,
        help=f"console scene updates per second (default {RENDER_HZ:g})",
    )  # fmt: skip
    parser.add_argument(
        "--browsers", action="store_true", help="connect headless Chromium pages, not raw clients"
    )
    parser.add_argument(
        "--sim", action="store_true",
        help="measure on the real controller driving the simulated robot (wire emulators), not "
        "on the fake link",
    )  # fmt: skip
    parser.add_argument(
        "--halt-trials", type=int, default=3,
        help="with --sim: e-stop press-to-halt trials in each of Home, Reset, jog, pick "
        "(default 3; 0 skips)",
    )  # fmt: skip
    parser.add_argument(
        "--halt-only", action="store_true",
        help="with --sim: only the press-to-halt measure (not issue 8's e-stop and status)",
    )  # fmt: skip
    parser.add_argument(
        "--attack", action="store_true",
        help="instead: what unauthenticated clients cost (issue 18: 40 x 1 MiB form messages, "
        "300 connect/close cycles; memory, client state and a new viewer's download)",
    )  # fmt: skip
    parser.add_argument(
        "--sim-speed", type=float, default=2.0,
        help="with --sim: simulation speed-up (default 2; e-stop times are reported in wall and "
        "in simulated time)",
    )  # fmt: skip


def _pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    s = sorted(values)
    return s[min(len(s) - 1, max(0, round(q * (len(s) - 1))))]


def wait_state(link: RobotLink, ok: Callable[[Snapshot], bool], timeout_s: float) -> Snapshot:
    """Poll ``link`` until ``ok(snapshot)``; RuntimeError after ``timeout_s``."""
    deadline = time.perf_counter() + timeout_s
    while time.perf_counter() < deadline:
        snap = link.snapshot()
        if ok(snap):
            return snap
        time.sleep(POLL_S)
    raise RuntimeError(f"the link did not reach the expected state within {timeout_s} s")


#: An axis counts as halted below this speed (mm/s): a drive's velocity report is not exactly 0.
HALTED_MM_S = 0.5


def _halted(s: Snapshot) -> bool:
    return s.run_state is RunState.ESTOPPED and all(abs(a.speed_mm_s) < HALTED_MM_S for a in s.arms)


def measure_estop(link: RobotLink, press: Callable[[], None], trials: int) -> list[float]:
    """Seconds from ``press()`` (the e-stop's GUI callback) to a halted snapshot, per trial."""
    out = []
    for _ in range(trials):
        link.send(Command(CommandKind.RESET, source="bench"))
        wait_state(link, lambda s: s.run_state is RunState.IDLE, STATE_TIMEOUT_S)
        link.send(Command(CommandKind.START, source="bench"))
        wait_state(
            link,
            lambda s: (
                s.run_state is RunState.RUNNING and any(a.speed_mm_s > MOVING_MM_S for a in s.arms)
            ),
            STATE_TIMEOUT_S,
        )
        t0 = time.perf_counter()
        press()
        wait_state(link, _halted, STATE_TIMEOUT_S)
        out.append(time.perf_counter() - t0)
    return out


def sample_status(
    console: Console, link: RobotLink, seconds: float
) -> tuple[list[float], list[float]]:
    """Status latencies (sample -> pushed to viser) and the link's tick intervals (s) seen
    over ``seconds``."""
    before = len(console.status_latencies_s())
    ticks: list[float] = []
    last: float | None = None
    deadline = time.perf_counter() + seconds
    while time.perf_counter() < deadline:
        t = link.snapshot().time_s
        if t != last:
            if last is not None:
                ticks.append(t - last)
            last = t
        time.sleep(0.001)
    return console.status_latencies_s()[before:], ticks


def status_summary(lat: list[float], ticks: list[float]) -> dict[str, float]:
    """p50/p99/max of the latencies and p99 of the tick interval, in ms."""
    return {
        "samples": len(lat),
        "p50_ms": round(1000 * _pct(lat, 0.50), 2),
        "p99_ms": round(1000 * _pct(lat, 0.99), 2),
        "max_ms": round(1000 * max(lat), 2) if lat else float("nan"),
        "tick_p99_ms": round(1000 * _pct(ticks, 0.99), 2),
    }


def open_viser_ws(port: int) -> Any:
    """A websocket to the console on 127.0.0.1 with viser's subprotocol (no size limit)."""
    import viser
    from websockets.sync.client import connect

    return connect(
        f"ws://127.0.0.1:{port}",
        subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
        max_size=None,
    )


def send_camera(ws: Any) -> None:
    """The camera message a browser sends first (viser registers the client on it)."""
    import msgspec.msgpack
    from viser import _messages as vm

    camera = vm.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.6, -1.4, 0.7), fov=1.0, near=0.01, far=100.0,
        image_height=720, image_width=1280, look_at=(0.6, 0.3, 0.3), up_direction=(0, 0, 1),
    )  # fmt: skip
    ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))


@contextmanager
def raw_clients(port: int, n: int) -> Iterator[list[Any]]:
    """``n`` websocket clients speaking viser's protocol, each reading everything it is sent."""
    stop = threading.Event()
    conns, threads = [], []
    for _ in range(n):
        ws = open_viser_ws(port)
        send_camera(ws)

        def drain(ws: Any = ws) -> None:
            while not stop.is_set():
                try:
                    ws.recv(timeout=0.2)
                except TimeoutError:
                    continue
                except Exception:
                    return

        t = threading.Thread(target=drain, daemon=True)
        t.start()
        conns.append(ws)
        threads.append(t)
    try:
        yield conns
    finally:
        stop.set()
        for ws in conns:
            ws.close()
        for t in threads:
            t.join(1.0)


@contextmanager
def browser_pages(url: str, n: int) -> Iterator[list[Any]]:
    """``n`` headless Chromium pages showing the console (Debian's chromium, fresh profile)."""
    import tempfile

    from playwright.sync_api import sync_playwright

    args = [
        "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
    ]  # fmt: skip
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            tempfile.mkdtemp(prefix="hb-bench-"), executable_path=CHROMIUM, args=args,
            headless=True, viewport={"width": 1280, "height": 720},
        )  # fmt: skip
        pages = []
        for _ in range(n):
            page = ctx.new_page()
            page.goto(url, timeout=60_000)
            page.locator("#hb-run-state").wait_for(timeout=60_000)
            pages.append(page)
        try:
            yield pages
        finally:
            ctx.close()


@contextmanager
def simulated_link(speed: float) -> Iterator[tuple[RobotLink, Any]]:
    """The real controller's link over the simulated robot (wire emulators), its asyncio loop in
    a thread of its own, as ``harvestbot run --sim`` runs it; shut down on exit."""
    import asyncio

    from harvestbot.app import SimOptions, simulated_robot
    from harvestbot.config.models import RobotConfig
    from harvestbot.link import ControllerLink, running
    from harvestbot.sim.farm import paper_farm
    from harvestbot.sim.scene_view import world_view

    ready = threading.Event()
    held: dict[str, Any] = {}

    async def main() -> None:
        config = RobotConfig()
        farm = paper_farm(config, 3)  # 40 image areas: every trial starts a fresh one
        options = SimOptions(seed=3, speed=speed, wire=True, autostart=False)
        async with simulated_robot(config, farm, options) as rig:
            link = ControllerLink(
                rig.coordinator, rig.clock, farm.map, lambda: world_view(rig.world)
            )
            async with running(link):
                await asyncio.sleep(0.1)  # let the link's refresh task start (send needs it)
                held.update(link=link, rig=rig, loop=asyncio.get_running_loop())
                ready.set()
                await rig.coordinator.run()

    thread = threading.Thread(target=lambda: asyncio.run(main()), name="sim-robot", daemon=True)
    thread.start()
    if not ready.wait(60.0):
        raise RuntimeError("the simulated robot did not start within 60 s")
    try:
        yield held["link"], held["rig"]
    finally:
        held["loop"].call_soon_threadsafe(held["rig"].coordinator.request_shutdown, "bench over")
        thread.join(30.0)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Measure both targets on the fake link (or, with --sim, on the real controller)."""
    if args.attack:
        from harvestbot.cli.bench_console_edge import run_attack

        return {"attack": run_attack()}
    if args.sim:
        with simulated_link(args.sim_speed) as (sim_link, rig):
            if args.halt_only:
                return {"link": "controller+sim (wire emulators)",
                        "halt": _press_to_halt(args, sim_link, rig)}  # fmt: skip
            result = _measure(args, sim_link, "controller+sim (wire emulators)")
            if args.halt_trials > 0:
                result["halt"] = _press_to_halt(args, sim_link, rig)
            return result
    fake = FakeRobotLink()
    fake.start()
    try:
        return _measure(args, fake, "fake")
    finally:
        fake.stop()


def _measure(args: argparse.Namespace, link: RobotLink, name: str) -> dict[str, Any]:
    console = Console(
        link, ConsoleConfig(host="127.0.0.1", port=0), token=None, render_hz=args.render_hz
    )
    console.start()
    try:
        before = set(console.server.get_clients())
        with raw_clients(console.port, 1):
            cid = _new_client(console, before)
            controls = console.controls(cid)
            assert controls is not None
            estop = controls.buttons["estop"]
            callback = measure_estop(link, lambda: setattr(estop, "value", True), args.trials)
        wire = _estop_over_websocket(console, link, max(1, args.trials // 2))
        # Status latency while running (the arms move, panels and scene change).
        link.send(Command(CommandKind.RESET, source="bench"))
        wait_state(link, lambda s: s.run_state is RunState.IDLE, STATE_TIMEOUT_S)
        link.send(Command(CommandKind.START, source="bench"))
        wait_state(link, lambda s: s.run_state is RunState.RUNNING, STATE_TIMEOUT_S)
        pooled: dict[str, tuple[list[float], list[float]]] = {"none": ([], []), "some": ([], [])}
        per_round = args.seconds / max(1, args.rounds)
        for _ in range(max(1, args.rounds)):
            lat, ticks = sample_status(console, link, per_round)
            pooled["none"][0].extend(lat)
            pooled["none"][1].extend(ticks)
            clients = (
                browser_pages(console.url, args.clients)
                if args.browsers
                else raw_clients(console.port, args.clients)
            )
            with clients:
                time.sleep(0.5)  # let the clients receive the initial scene
                lat, ticks = sample_status(console, link, per_round)
            pooled["some"][0].extend(lat)
            pooled["some"][1].extend(ticks)
        none, some = status_summary(*pooled["none"]), status_summary(*pooled["some"])
        stats = console.stats()
    finally:
        console.stop()
    growth = some["p99_ms"] / none["p99_ms"] - 1.0
    return {
        "link": name,
        "estop_callback_ms": _summary(callback),
        "estop_websocket_ms": _summary(wire),
        "estop_target_ms": 1000 * ESTOP_TARGET_S,
        "estop_ok": max(callback) <= ESTOP_TARGET_S,
        "status_0_clients": none,
        f"status_{args.clients}_{'browsers' if args.browsers else 'ws_clients'}": some,
        "status_rounds": args.rounds,
        "status_p99_growth": round(growth, 3),
        "status_ok": growth <= STATUS_GROWTH_LIMIT,
        "console_renders": stats.renders,
        "render_hz": args.render_hz,
    }


def _press_to_halt(args: argparse.Namespace, link: RobotLink, rig: Any) -> dict[str, Any]:
    """The e-stop in Home, Reset, a jog and a pick (bench_console_halt), clicked by a browser."""
    import msgspec.msgpack
    from viser import _messages as vm

    from harvestbot.cli.bench_console_halt import (
        BadgeWatcher,
        TimedLink,
        measure_halts,
        summarise,
    )

    timed = TimedLink(link, rig.clock)
    console = Console(
        timed, ConsoleConfig(host="127.0.0.1", port=0), token=None, render_hz=args.render_hz
    )
    console.start()
    try:
        before = set(console.server.get_clients())
        ws = open_viser_ws(console.port)
        send_camera(ws)
        watcher = BadgeWatcher(ws)
        try:
            controls = console.controls(_new_client(console, before))
            assert controls is not None
            uuid = controls.buttons["estop"]._impl.uuid
            click = msgspec.msgpack.encode(
                vm.GuiUpdateMessage(uuid=uuid, updates={"value": True}).as_serializable_dict()
            )
            per_state = measure_halts(timed, rig, lambda: ws.send(click), watcher, args.halt_trials)
        finally:
            watcher.close()
            ws.close()
    finally:
        console.stop()
    return {
        "per_state": summarise(per_state), "trials": per_state, "sim_speed": args.sim_speed,
        "render_hz": args.render_hz,
    }  # fmt: skip


def _summary(values: list[float]) -> dict[str, float]:
    ms = [1000 * v for v in values]
    return {
        "trials": len(ms),
        "median": round(statistics.median(ms), 2),
        "p99": round(_pct(ms, 0.99), 2),
        "max": round(max(ms), 2),
    }


def _new_client(console: Console, before: set[int]) -> int:
    """The id of a client that connected after ``before`` was taken, once it has its widgets."""
    deadline = time.perf_counter() + STATE_TIMEOUT_S
    while time.perf_counter() < deadline:
        for cid in set(console.server.get_clients()) - before:
            controls = console.controls(cid)
            if controls is not None and "estop" in controls.buttons:
                return cid
        time.sleep(0.01)
    raise RuntimeError("no client connected to the console")


def _estop_over_websocket(console: Console, link: RobotLink, trials: int) -> list[float]:
    """The e-stop clicked as a browser sends it: a GuiUpdateMessage over the websocket."""
    import msgspec.msgpack
    from viser import _messages as vm

    before = set(console.server.get_clients())
    with raw_clients(console.port, 1) as (ws,):
        controls = console.controls(_new_client(console, before))
        assert controls is not None
        uuid = controls.buttons["estop"]._impl.uuid
        payload = msgspec.msgpack.encode(
            vm.GuiUpdateMessage(uuid=uuid, updates={"value": True}).as_serializable_dict()
        )
        return measure_estop(link, lambda: ws.send(payload), trials)


def report(result: dict[str, Any]) -> str:
    """The figures for a person."""
    if "attack" in result:
        from harvestbot.cli.bench_console_edge import report_attack

        return report_attack(result["attack"])
    if "estop_callback_ms" not in result:
        from harvestbot.cli.bench_console_halt import report_halts

        return "\n".join([f"link: {result['link']}", *report_halts(result["halt"]["per_state"])])
    cb, ws = result["estop_callback_ms"], result["estop_websocket_ms"]
    lines = [
        f"link: {result['link']}",
        f"e-stop, GUI callback -> every axis halted: median {cb['median']} ms, "
        f"p99 {cb['p99']} ms, max {cb['max']} ms over {cb['trials']} trials "
        f"(target <= {result['estop_target_ms']:.0f} ms: "
        f"{'OK' if result['estop_ok'] else 'MISSED'})",
        f"e-stop, browser websocket click -> halted: median {ws['median']} ms, max {ws['max']} ms",
    ]
    for key, value in result.items():
        if key.startswith("status_") and isinstance(value, dict):
            lines.append(
                f"status latency ({key[7:].replace('_', ' ')}): p50 {value['p50_ms']:.1f} ms, "
                f"p99 {value['p99_ms']:.1f} ms, max {value['max_ms']:.1f} ms "
                f"({value['samples']} samples; link tick p99 {value['tick_p99_ms']:.1f} ms)"
            )
    lines.append(
        f"status p99 growth with clients: {100 * result['status_p99_growth']:+.1f} % "
        f"(target <= +{100 * STATUS_GROWTH_LIMIT:.0f} %: "
        f"{'OK' if result['status_ok'] else 'MISSED'})"
    )
    if "halt" in result:
        from harvestbot.cli.bench_console_halt import report_halts

        lines += report_halts(result["halt"]["per_state"])
    return "\n".join(lines)
