"""The real simulated robot (not the fake link) with its console, on a loop of its own in a
thread, for browser tests that drive it as an operator does."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from pathlib import Path

from browser_helpers import TOKEN

from harvestbot.app import SimOptions, SimRig, simulated_robot
from harvestbot.config import load_config
from harvestbot.config.models import ConsoleConfig, RobotConfig
from harvestbot.control.area import HarvestSettings
from harvestbot.link import ControllerLink, running
from harvestbot.sim.farm import scene_farm
from harvestbot.sim.scene_view import world_view
from harvestbot.sim.scenegen import generate_row
from web.console import Console
from web.yield_panel import YieldPanel

#: Simulated speed: the steps are seconds of wall time apart, several image areas long.
SPEED = 40.0
#: Real seconds a state may take to show in the browser (a whole image area at SPEED).
STATE_TIMEOUT_MS = 40_000


class SimulatedConsole:
    """The simulated robot (a generated 3.6 m row, two arms, direct devices) with its console."""

    def __init__(self, db: Path, config: RobotConfig | None = None) -> None:
        self.db = db
        self.config = config or load_config(None)
        self.url = ""
        self.rig: SimRig | None = None
        self._ready = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread = threading.Thread(target=lambda: asyncio.run(self._main()), daemon=True)
        self.errors: list[str] = []

    def __enter__(self) -> SimulatedConsole:
        self._thread.start()
        assert self._ready.wait(60), "the simulated robot did not come up"
        return self

    def __exit__(self, *_exc: object) -> None:
        self.call(lambda rig: rig.coordinator.request_shutdown("test over"))
        self._thread.join(60)

    def call(self, action: Callable[[SimRig], object]) -> None:
        """Run ``action(rig)`` on the robot's loop (from the test's thread)."""
        assert self._loop is not None and self.rig is not None
        rig = self.rig
        self._loop.call_soon_threadsafe(action, rig)

    async def _main(self) -> None:
        config = self.config
        farm = scene_farm(generate_row(3600.0, 5), config)
        options = SimOptions(
            seed=1,
            speed=SPEED,
            wire=False,
            db_path=str(self.db),
            autostart=False,
            settings=HarvestSettings(arms=2),
        )
        async with simulated_robot(config, farm, options) as rig:
            self.rig = rig
            rig.events.add_listener(
                lambda e: self.errors.append(e.message) if "internal error" in e.message else None
            )
            link = ControllerLink(
                rig.coordinator, rig.clock, farm.map, lambda: world_view(rig.world)
            )
            console = Console(
                link, ConsoleConfig(host="127.0.0.1", port=0), token=TOKEN, render_hz=8.0,
                panels=[lambda server: YieldPanel(server, self.db)],
            )  # fmt: skip
            async with running(link):
                console.start()
                self.url = console.url
                self._loop = asyncio.get_running_loop()
                self._ready.set()
                try:
                    await rig.coordinator.run()
                finally:
                    console.stop()
