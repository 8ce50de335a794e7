"""Shared test set-up: every asyncio test fails if it leaves tasks running.

Hardware-in-the-loop tests run only when a flag names the hardware (``--can-channel can0``,
``--gripper-port /dev/ttyUSB0``, ``--camera realsense``), as in bleak's integration tests.
"""

from __future__ import annotations

import asyncio
import inspect

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--can-channel", default=None, help="run CAN hardware tests on this channel")
    parser.addoption("--gripper-port", default=None, help="run gripper hardware tests on this port")
    parser.addoption("--camera", default=None, help="run camera hardware tests (realsense)")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        fn = getattr(item, "function", None)
        if fn is not None and inspect.iscoroutinefunction(fn):
            # First fixture set up, last torn down: runs after every other async fixture cleaned up.
            item.fixturenames.insert(0, "_no_leaked_tasks")
        if item.get_closest_marker("hardware") is not None:
            needed = ("--can-channel", "--gripper-port", "--camera")
            if not any(config.getoption(flag) for flag in needed):
                item.add_marker(pytest.mark.skip(reason="hardware test: pass --can-channel etc."))


@pytest.fixture
async def _no_leaked_tasks():
    yield
    for _ in range(3):
        await asyncio.sleep(0)
    current = asyncio.current_task()
    leaked = [t for t in asyncio.all_tasks() if t is not current and not t.done()]
    if leaked:
        names = ", ".join(sorted(t.get_name() for t in leaked))
        for t in leaked:
            t.cancel()
        await asyncio.gather(*leaked, return_exceptions=True)
        pytest.fail(f"test left {len(leaked)} asyncio task(s) running: {names}")
