"""Fixtures of the browser tests (defined in browser_helpers, a uniquely named module)."""

from browser_helpers import (
    artifact,
    browser,
    browser_context,
    console,
    fake_link,
    open_page,
    pytest_collection_modifyitems,
)

__all__ = [
    "artifact",
    "browser",
    "browser_context",
    "console",
    "fake_link",
    "open_page",
    "pytest_collection_modifyitems",
]
