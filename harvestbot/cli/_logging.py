"""Logging for every command: one handler on stderr with time, level and logger name.

Levels: warnings and errors by default, plus the console's audit log (``harvestbot.audit``: logins,
commands, refused messages) at info; ``-v`` shows info from every logger, ``-vv`` or
``--log-level debug`` debug. A logged exception shows its traceback only at debug level; otherwise
its one-line reason and where to get the rest.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from collections.abc import Iterator

#: The console's audit trail (another module logs to it); shown at info whatever the level.
AUDIT_LOGGER = "harvestbot.audit"
LEVELS = ("debug", "info", "warning", "error")
_FORMAT = "%(asctime)s.%(msecs)03d %(levelname)-7s %(name)s: %(message)s"
_DATE = "%Y-%m-%d %H:%M:%S"


def add_logging_options(parser: argparse.ArgumentParser, *, top_level: bool) -> None:
    """``--log-level LEVEL`` and ``-v/--verbose`` (the top level sets their defaults; a
    command's own copy leaves them alone unless given, so they work before or after it)."""
    taken = {s for a in parser._actions for s in a.option_strings}
    if taken & {"--log-level", "-v", "--verbose"}:
        return  # the command uses these names itself
    default_level = None if top_level else argparse.SUPPRESS
    default_count = 0 if top_level else argparse.SUPPRESS
    parser.add_argument(
        "--log-level",
        choices=LEVELS,
        default=default_level,
        help="log messages from this level up (default: warning, and the audit log at info)",
    )
    parser.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=default_count,
        help="-v: info, -vv: debug",
    )


def level_from_args(args: argparse.Namespace) -> int:
    """The logging level the options ask for (``--log-level`` wins over ``-v``)."""
    name = getattr(args, "log_level", None)
    if name is not None:
        return int(logging.getLevelName(name.upper()))
    verbose = int(getattr(args, "verbose", 0) or 0)
    return {0: logging.WARNING, 1: logging.INFO}.get(verbose, logging.DEBUG)


class _StderrHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """Writes to whatever ``sys.stderr`` is at the time (tests swap it)."""

    def __init__(self) -> None:
        super().__init__()

    @property  # type: ignore[override]
    def stream(self) -> object:
        return sys.stderr

    @stream.setter
    def stream(self, _value: object) -> None:
        pass


class CliFormatter(logging.Formatter):
    """Time, level, logger: message; tracebacks only when debug output is on."""

    def __init__(self, show_tracebacks: bool) -> None:
        super().__init__(_FORMAT, _DATE)
        self.show_tracebacks = show_tracebacks

    def format(self, record: logging.LogRecord) -> str:
        if self.show_tracebacks or not record.exc_info:
            return super().format(record)
        exc = record.exc_info[1]
        brief = logging.makeLogRecord(record.__dict__)
        brief.exc_info = None
        brief.exc_text = None
        text = super().format(brief)
        if exc is not None:
            text += f" ({type(exc).__name__}: {exc}; traceback with --log-level debug)"
        return text


@contextlib.contextmanager
def cli_logging(level: int) -> Iterator[logging.Handler]:
    """Log to stderr at ``level`` while the command runs; restore the previous set-up after."""
    root = logging.getLogger()
    audit = logging.getLogger(AUDIT_LOGGER)
    saved = (root.level, audit.level)
    handler = _StderrHandler()
    handler.setFormatter(CliFormatter(show_tracebacks=level <= logging.DEBUG))
    root.addHandler(handler)
    root.setLevel(level)
    audit.setLevel(min(level, logging.INFO))
    try:
        yield handler
    finally:
        root.removeHandler(handler)
        root.setLevel(saved[0])
        audit.setLevel(saved[1])
