"""The console in Debian's headless Chromium, driven by Playwright (never a browser download).

Each test gets a fresh fake robot link and console (in this process, port 0) and pages of one
headless Chromium with a fresh profile. Screenshots go to out/browser-artifacts/.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from harvestbot.config.models import ConsoleConfig
from web.console import Console
from web.fake_link import FakeRobotLink

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
TOKEN = "browser-test-token-42"
ARTIFACTS = Path(__file__).resolve().parents[2] / "out" / "browser-artifacts"
#: Page load with software WebGL on a busy 2-core CI box stays well under this (ms).
LOAD_TIMEOUT_MS = 30_000
#: Waits for something the server changes (panels refresh at 4 Hz) (ms).
UPDATE_TIMEOUT_MS = 15_000
VIEWPORT = {"width": 1024, "height": 640}
#: Scene updates per second in these tests: software WebGL on a shared CI box must keep up.
RENDER_HZ = 8.0


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not Path(CHROMIUM).exists():
        skip = pytest.mark.skip(
            reason=f"{CHROMIUM} missing: apt-get install chromium (.ci/run does)"
        )
        for item in items:
            if item.get_closest_marker("browser") is not None:
                item.add_marker(skip)


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    """One headless Chromium per test module (Playwright gives it a fresh temporary profile).

    Module scope, not session: Playwright's sync API runs an asyncio loop while it is open, and
    async tests that run later in the same worker would find "a running event loop"."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        yield b
        b.close()


@pytest.fixture
def browser_context(browser) -> Iterator[object]:
    """A fresh context per test: closing it also closes its idle HTTP connections, which the
    viser server would otherwise wait for (seconds) when it stops."""
    context = browser.new_context(viewport=VIEWPORT)
    context.set_default_timeout(UPDATE_TIMEOUT_MS)
    yield context
    context.close()


@pytest.fixture
def fake_link() -> Iterator[FakeRobotLink]:
    link = FakeRobotLink()
    link.start()
    yield link
    link.stop()


@pytest.fixture
def console(fake_link: FakeRobotLink) -> Iterator[Console]:
    c = Console(
        fake_link, ConsoleConfig(host="127.0.0.1", port=0), token=TOKEN, render_hz=RENDER_HZ
    )
    c.start()
    yield c
    c.stop()


@pytest.fixture
def open_page(browser_context, console: Console) -> Iterator[Callable[[], object]]:
    pages = []

    def open_() -> object:
        page = browser_context.new_page()
        pages.append(page)
        page.goto(console.url, timeout=LOAD_TIMEOUT_MS)
        page.locator("canvas").first.wait_for(state="visible", timeout=LOAD_TIMEOUT_MS)
        page.locator("#hb-run-state").wait_for(timeout=LOAD_TIMEOUT_MS)
        return page

    yield open_
    for page in pages:
        page.close()
    browser_context.close()


@pytest.fixture
def artifact(request: pytest.FixtureRequest) -> Callable[[object, str], Path]:
    def save(page, name: str) -> Path:
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        path = ARTIFACTS / f"{request.node.name}-{name}.png"
        page.screenshot(path=str(path))
        return path

    return save


def unlock(page, token: str = TOKEN) -> None:
    """Enter the operator token and wait for the controls."""
    label = page.locator("label", has_text="Operator token")
    row = label.locator("xpath=ancestor::div[contains(@class, 'Flex-root')][1]")
    row.locator("input:not([type='hidden'])").fill(token)
    page.get_by_role("button", name="Unlock controls").click()


def wait_for(predicate: Callable[[], bool], timeout_s: float = UPDATE_TIMEOUT_MS / 1000) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.02)
    raise AssertionError(f"condition not met within {timeout_s} s")
