"""The event log: every task reports what it did here; observers (console, records, CLI) read it.

Observers never modify what they observe: they get frozen ``Event``s from a bounded history or
from their own queue.
"""

from __future__ import annotations

import asyncio
import logging
from collections import deque
from collections.abc import Callable

from harvestbot.core.clock import Clock
from harvestbot.state import Event, EventLevel

#: How many events the log keeps for late observers (the console shows the newest ones).
HISTORY = 500

_LOG = logging.getLogger("harvestbot")
_LEVELS = {
    EventLevel.INFO: logging.INFO,
    EventLevel.WARNING: logging.WARNING,
    EventLevel.ERROR: logging.ERROR,
}


class EventLog:
    """Collects events, keeps the newest ``HISTORY`` and fans them out to listeners."""

    def __init__(self, clock: Clock) -> None:
        self._clock = clock
        self._history: deque[Event] = deque(maxlen=HISTORY)
        self._listeners: list[Callable[[Event], None]] = []
        self._queues: list[asyncio.Queue[Event]] = []

    def emit(
        self, level: EventLevel, source: str, message: str, **data: float | int | str | bool | None
    ) -> Event:
        """Record one event now; returns it."""
        event = Event(self._clock.now(), level, source, message, dict(data))
        self._history.append(event)
        _LOG.log(_LEVELS[level], "%s: %s", source, message)
        for listener in self._listeners:
            listener(event)
        for q in self._queues:
            q.put_nowait(event)
        return event

    def info(self, source: str, message: str, **data: float | int | str | bool | None) -> Event:
        """An informational event."""
        return self.emit(EventLevel.INFO, source, message, **data)

    def warning(self, source: str, message: str, **data: float | int | str | bool | None) -> Event:
        """Something went wrong but the robot goes on."""
        return self.emit(EventLevel.WARNING, source, message, **data)

    def error(self, source: str, message: str, **data: float | int | str | bool | None) -> Event:
        """Something stopped a device or the run."""
        return self.emit(EventLevel.ERROR, source, message, **data)

    def add_listener(self, listener: Callable[[Event], None]) -> None:
        """Call ``listener(event)`` synchronously for every future event (keep it cheap)."""
        self._listeners.append(listener)

    def subscribe(self) -> asyncio.Queue[Event]:
        """A queue receiving every future event."""
        q: asyncio.Queue[Event] = asyncio.Queue()
        self._queues.append(q)
        return q

    def recent(self, n: int = 50) -> tuple[Event, ...]:
        """The newest ``n`` events, oldest first."""
        items = list(self._history)[-n:]
        return tuple(items)
