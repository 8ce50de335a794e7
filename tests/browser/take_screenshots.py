"""Screenshots of the console on the fake link during a two-arm run (for docs and reviews).

    .venv/bin/python tests/browser/take_screenshots.py [OUT_DIR]   # default out/screenshots

Not a test: it starts a fake link and a console with a token, opens an operator and a viewer in
Debian's headless Chromium, starts a two-arm run and saves what they see.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

from harvestbot.config.models import ConsoleConfig
from harvestbot.state import Command, CommandKind, RunState
from web.console import Console
from web.fake_link import FakeRobotLink

sys.path.insert(0, str(Path(__file__).parent))
from browser_helpers import CHROMIUM, CHROMIUM_ARGS, TOKEN, unlock

VIEWPORT = {"width": 1600, "height": 1000}


def _close_notifications(page) -> None:
    """Dismiss notifications (the viewer warns that WebGL runs in software)."""
    page.evaluate(
        """() => document.querySelectorAll('[class*="Notification-root"] button')
               .forEach((b) => b.click())"""
    )
    page.wait_for_timeout(500)


def _wait_active_targets(link: FakeRobotLink, timeout_s: float = 30.0) -> None:
    """Until both arms push into a target (or one does, after half the time)."""
    start = time.monotonic()
    while time.monotonic() < start + timeout_s:
        snap = link.snapshot()
        pushing = sum(bool(a.target_key) and a.activity in ("push", "lift") for a in snap.arms)
        if pushing == 2 or (pushing and time.monotonic() > start + timeout_s / 2):
            return
        time.sleep(0.005)


def main(out_dir: str = "out/screenshots") -> None:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    link = FakeRobotLink(seed=3)
    link.start()
    console = Console(link, ConsoleConfig(port=0), token=TOKEN, render_hz=20.0)
    console.start()
    try:
        with sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(
                tempfile.mkdtemp(prefix="hb-shots-"), executable_path=CHROMIUM,
                args=CHROMIUM_ARGS, headless=True, viewport=VIEWPORT,
            )  # fmt: skip
            ctx.set_default_timeout(30_000)
            operator = ctx.new_page()
            operator.goto(console.url)
            operator.locator("#hb-run-state").wait_for()
            unlock(operator)
            operator.get_by_role("button", name="EMERGENCY STOP").wait_for()
            operator.get_by_role("button", name="Two arms").click()
            operator.get_by_role("button", name="Start", exact=True).click()
            while link.snapshot().counters.picked < 6:
                time.sleep(0.1)
            _wait_active_targets(link)
            time.sleep(0.6)
            _close_notifications(operator)
            operator.screenshot(path=str(out / "operator-two-arm-run.png"))
            viewer = ctx.new_page()
            viewer.goto(console.url)
            viewer.locator("#hb-run-state").wait_for()
            time.sleep(2.0)
            _close_notifications(viewer)
            viewer.screenshot(path=str(out / "viewer-read-only.png"))
            # A close look at the targets: pause while an arm pushes into its target, so its
            # obstacle blocks and push path stay on screen.
            for _ in range(10):
                _wait_active_targets(link)
                link.send(Command(CommandKind.PAUSE, source="screenshots"))
                time.sleep(0.1)
                if any(a.target_key for a in link.snapshot().arms):
                    break
                link.send(Command(CommandKind.CONTINUE, source="screenshots"))
            cid = max(console.server.get_clients())
            client = console.server.get_clients()[cid]
            snap = link.snapshot()
            key = next(a.target_key for a in snap.arms if a.target_key)
            tx, ty, tz = (
                v / 1000 for v in next(t for t in snap.targets if t.key == key).position_mm
            )
            client.camera.position = (tx + 0.12, ty - 0.42, tz - 0.08)
            client.camera.look_at = (tx, ty, tz - 0.03)
            time.sleep(1.5)
            viewer.screenshot(path=str(out / "paused-target-blocks-and-path.png"))
            operator.get_by_role("button", name="Continue").click()
            operator.get_by_role("button", name="EMERGENCY STOP").click()
            while link.snapshot().run_state is not RunState.ESTOPPED:
                time.sleep(0.02)
            time.sleep(1.0)
            _close_notifications(operator)
            operator.screenshot(path=str(out / "operator-emergency-stop.png"))
            ctx.close()
    finally:
        link.send(Command(CommandKind.RESET))
        console.stop()
        link.stop()
    for f in sorted(out.glob("*.png")):
        print(f)


if __name__ == "__main__":
    main(*sys.argv[1:])
