"""``harvestbot bench view``: what the console's 3D view costs a browser (issue 19).

The real simulated robot (two arms, a 4.8 m row of five image areas, direct devices) runs with
its console in a thread; one headless Chromium page (Debian's /usr/bin/chromium, software WebGL)
opens it. For ``--seconds`` with the robot idle, then as long again during a run, the page counts

- the bytes it receives over the console's websocket (Playwright's ``framereceived`` payloads:
  what the browser is sent, whatever the server does), and
- its animation frames (``requestAnimationFrame`` callbacks: how often it could draw),

and the console counts its scene redraws. ``SimConsole`` is the same harness the browser test
``tests/browser/test_console_view_browser.py`` uses.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from harvestbot.config import load_config
from harvestbot.config.models import ConsoleConfig, RobotConfig
from harvestbot.state import Command, CommandKind, RunState

HELP = "console 3D view: bytes/s the browser receives and its frame rate, idle and in a run"
CHROMIUM = "/usr/bin/chromium"
#: Headless Chromium without a GPU: WebGL falls back to SwiftShader (software), as on a weak
#: laptop or tablet.
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
    "--enable-unsafe-swiftshader", "--disable-background-networking", "--no-first-run",
    "--disable-component-update", "--disable-sync", "--disable-quic",
]  # fmt: skip
VIEWPORT = {"width": 1280, "height": 800}
#: The row the harness simulates (mm: five image areas) and its scene seed.
ROW_LENGTH_MM = 4800.0
ROW_SEED = 5
#: Real seconds the simulated robot and the page may take to come up.
START_TIMEOUT_S = 60.0
_COUNT_FRAMES_JS = """(ms) => new Promise((done) => {
    let n = 0; const t0 = performance.now();
    const tick = () => { n += 1; if (performance.now() - t0 < ms) requestAnimationFrame(tick);
                         else done([n, performance.now() - t0]); };
    requestAnimationFrame(tick);
})"""


class SimConsole:
    """The simulated robot (direct devices) with its console, on an asyncio loop of its own in a
    thread. ``console``, ``rig`` and ``url`` are set once ``__enter__`` returns."""

    def __init__(
        self,
        db: Path,
        *,
        speed: float = 20.0,
        render_hz: float = 8.0,
        config: RobotConfig | None = None,
        token: str | None = None,
        row_mm: float = ROW_LENGTH_MM,
    ) -> None:
        self.db, self.speed, self.render_hz = db, speed, render_hz
        self.config = config or load_config(None)
        self.token, self.row_mm = token, row_mm
        self.url = ""
        self.console: Any = None
        self.rig: Any = None
        self.errors: list[str] = []
        self._ready = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread = threading.Thread(
            target=lambda: asyncio.run(self._main()), name="sim-console", daemon=True
        )

    def __enter__(self) -> SimConsole:
        self._thread.start()
        if not self._ready.wait(START_TIMEOUT_S):
            raise RuntimeError("the simulated robot did not come up")
        return self

    def __exit__(self, *_exc: object) -> None:
        self.call(lambda rig: rig.coordinator.request_shutdown("over"))
        self._thread.join(60)

    def send(self, command: Command) -> None:
        """A command to the controller (thread-safe)."""
        self.call(lambda rig: rig.coordinator.submit(command))

    def call(self, action: Callable[[Any], object]) -> None:
        """Run ``action(rig)`` on the robot's loop (thread-safe)."""
        assert self._loop is not None
        rig = self.rig
        self._loop.call_soon_threadsafe(action, rig)

    def state(self) -> RunState:
        """The run state now."""
        return RunState(self.rig.coordinator.tracker.run_state)

    async def _main(self) -> None:
        from harvestbot.app import SimOptions, simulated_robot
        from harvestbot.control.area import HarvestSettings
        from harvestbot.link import ControllerLink, running
        from harvestbot.sim.farm import scene_farm
        from harvestbot.sim.scene_view import world_view
        from harvestbot.sim.scenegen import generate_row
        from web.console import Console
        from web.yield_panel import YieldPanel

        config = self.config
        farm = scene_farm(generate_row(self.row_mm, ROW_SEED), config)
        options = SimOptions(
            seed=1, speed=self.speed, wire=False, db_path=str(self.db), autostart=False,
            settings=HarvestSettings(arms=2),
        )  # fmt: skip
        async with simulated_robot(config, farm, options) as rig:
            self.rig = rig
            rig.events.add_listener(
                lambda e: self.errors.append(e.message) if "internal error" in e.message else None
            )
            link = ControllerLink(
                rig.coordinator, rig.clock, farm.map, lambda: world_view(rig.world)
            )
            self.console = Console(
                link, ConsoleConfig(host="127.0.0.1", port=0), token=self.token,
                render_hz=self.render_hz, panels=[lambda server: YieldPanel(server, self.db)],
            )  # fmt: skip
            async with running(link):
                self.console.start()
                self.url = self.console.url
                self._loop = asyncio.get_running_loop()
                self._ready.set()
                try:
                    await rig.coordinator.run()
                finally:
                    self.console.stop()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The benchmark's options."""
    parser.add_argument("--seconds", type=float, default=15.0, help="per phase (default 15)")
    parser.add_argument("--speed", type=float, default=20.0, help="simulation speed (default 20)")


def _measure(page: Any, received: list[int], seconds: float) -> dict[str, float]:
    before = sum(received)
    frames, ms = page.evaluate(_COUNT_FRAMES_JS, seconds * 1000.0)
    got = sum(received) - before
    return {
        "bytes_per_s": round(got / (ms / 1000.0)),
        "frames_per_s": round(frames / (ms / 1000.0), 1),
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Idle, then in a run: the page's websocket bytes/s and frames/s, the console's redraws."""
    from playwright.sync_api import sync_playwright

    if not Path(CHROMIUM).exists():
        raise SystemExit(f"{CHROMIUM} is missing: apt-get install chromium")
    result: dict[str, Any] = {"speed": args.speed, "seconds": args.seconds}
    with (
        tempfile.TemporaryDirectory() as tmp,
        SimConsole(Path(tmp) / "view.sqlite", speed=args.speed) as sim,
        sync_playwright() as p,
    ):
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport=VIEWPORT)
        received: list[int] = []
        page.on(
            "websocket",
            lambda ws: ws.on("framereceived", lambda payload: received.append(len(payload))),
        )
        page.goto(sim.url, timeout=START_TIMEOUT_S * 1000)
        page.locator("canvas").first.wait_for(state="visible", timeout=START_TIMEOUT_S * 1000)
        page.locator("#hb-run-state").wait_for(timeout=START_TIMEOUT_S * 1000)
        page.wait_for_timeout(2000)  # the first scene and panels arrive
        result["initial_bytes"] = sum(received)
        r0 = sim.console.stats().scene_redraws
        result["idle"] = _measure(page, received, args.seconds)
        result["idle"]["scene_redraws"] = sim.console.stats().scene_redraws - r0
        sim.send(Command(CommandKind.START, source="bench"))
        deadline = time.monotonic() + START_TIMEOUT_S
        while sim.state() is not RunState.RUNNING and time.monotonic() < deadline:
            time.sleep(0.05)
        r0 = sim.console.stats().scene_redraws
        result["run"] = _measure(page, received, args.seconds)
        result["run"]["scene_redraws"] = sim.console.stats().scene_redraws - r0
        result["run"]["state_after"] = sim.state().value
        browser.close()
    result["load_average"] = [round(v, 2) for v in os.getloadavg()]
    return result


def report(result: dict[str, Any]) -> str:
    """The figures as text."""
    lines = [
        f"console 3D view, simulated robot at {result['speed']}x, {result['seconds']} s per "
        f"phase, headless Chromium (software WebGL); load average {result['load_average']}",
        f"  first load: {result['initial_bytes'] / 1e3:.0f} kB",
    ]
    for phase in ("idle", "run"):
        r = result[phase]
        lines.append(
            f"  {phase:4s}: {r['bytes_per_s'] / 1e3:8.1f} kB/s received, "
            f"{r['frames_per_s']:5.1f} frames/s, {r['scene_redraws']} scene redraws"
        )
    return "\n".join(lines)
