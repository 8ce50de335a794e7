"""One publisher, many subscribers: each subscriber gets every item from its subscription on, in
a bounded queue that drops its oldest item rather than block the publisher (a 40 Hz status must
never wait for a slow observer)."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Generic, TypeVar

T = TypeVar("T")

#: Items a subscriber may fall behind before the oldest are dropped (6 s of 40 Hz status).
DEFAULT_QUEUE = 256


class Fanout(Generic[T]):
    """Publishes items to every live subscription."""

    def __init__(self, queue_size: int = DEFAULT_QUEUE) -> None:
        self._queue_size = queue_size
        self._subscribers: set[asyncio.Queue[T]] = set()

    def subscribe(self) -> AsyncIterator[T]:
        """Every item published from now on, until the iterator is closed."""
        queue: asyncio.Queue[T] = asyncio.Queue(maxsize=self._queue_size)
        self._subscribers.add(queue)
        return self._drain(queue)

    async def _drain(self, queue: asyncio.Queue[T]) -> AsyncIterator[T]:
        try:
            while True:
                yield await queue.get()
        finally:
            self._subscribers.discard(queue)

    def publish(self, item: T) -> None:
        """Hand ``item`` to every subscriber (never blocks; drops a slow one's oldest item)."""
        for queue in self._subscribers:
            if queue.full():
                queue.get_nowait()
            queue.put_nowait(item)
