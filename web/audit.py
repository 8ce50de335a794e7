"""The console's audit trail: logins, commands and refused requests on ``harvestbot.audit``.

Lines go through the standard ``logging`` module (the CLI configures handlers, timestamps and
levels): INFO for logins and commands, WARNING for refusals. Each names who (the viser client
id and the remote address) and what. Refusals a client can repeat cheaply are throttled per
client, so a flood cannot fill the disk: the first few per window are logged, then one line
says how many were left out.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

log = logging.getLogger("harvestbot.audit")

#: Refusal lines per client per window before the rest are only counted.
LINES_PER_WINDOW = 5
WINDOW_S = 10.0


def who(client_id: int | None, remote: str | None) -> str:
    """How a client is named in the audit log."""
    return f"client {client_id if client_id is not None else '?'} ({remote or 'address unknown'})"


class ThrottledWarnings:
    """WARNING lines keyed by client, at most LINES_PER_WINDOW per WINDOW_S each (thread-safe)."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._lock = threading.Lock()
        self._windows: dict[object, tuple[float, int]] = {}

    def warn(self, key: object, msg: str, *args: object) -> None:
        """Log ``msg % args`` unless ``key`` already used its lines in this window."""
        now = self._clock()
        with self._lock:
            start, n = self._windows.get(key, (now, 0))
            if now - start >= WINDOW_S:
                if n > LINES_PER_WINDOW:
                    log.warning("%s: %d more refusals not logged", _name(key), n - LINES_PER_WINDOW)
                start, n = now, 0
            self._windows[key] = (start, n + 1)
        if n < LINES_PER_WINDOW:
            log.warning(msg, *args)

    def forget(self, key: object) -> None:
        """Drop ``key``'s window (its client is gone), saying what was left out."""
        with self._lock:
            _, n = self._windows.pop(key, (0.0, 0))
        if n > LINES_PER_WINDOW:
            log.warning("%s: %d more refusals not logged", _name(key), n - LINES_PER_WINDOW)

    def __len__(self) -> int:
        with self._lock:
            return len(self._windows)


def _name(key: object) -> str:
    if isinstance(key, int):
        return f"client {key}"
    if isinstance(key, tuple):
        return " ".join(str(k) for k in key)
    return str(key)
