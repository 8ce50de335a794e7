"""Fixtures of the console tests (defined in console_helpers, a uniquely named module)."""

from console_helpers import link, make_console, raw_clients

__all__ = ["link", "make_console", "raw_clients"]
