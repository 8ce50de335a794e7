"""Reading a python-can bus into an ``AsyncBufferedReader``, every waiting frame at once.

python-can's ``Notifier`` with a loop watches a bus that has a file descriptor (SocketCAN, the
simulation's ``LoopVirtualBus``) with ``loop.add_reader`` and takes *one* frame per wake-up, so a
burst (the 14 status PDOs that answer one SYNC) costs one loop iteration per frame; on a busy loop
the frames queue in the socket and the 40 Hz status falls behind by whole cycles. ``BusReader``
takes every frame waiting (up to ``DRAIN_MAX``) per wake-up instead. A bus without a file
descriptor (``virtual`` without a loop reader, most USB adapters' drivers) gets a Notifier thread
as before.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

import can

log = logging.getLogger(__name__)

#: python-can's Notifier polls a bus without a file descriptor with this timeout (its default of
#: 1 s would make stop() slow).
NOTIFIER_TIMEOUT_S = 0.05
#: Frames taken per wake-up at most, so one flooded bus cannot hold the loop for long (a full
#: 40 Hz cycle of two arms and the station is 21 frames).
DRAIN_MAX = 256


def _fileno(bus: can.BusABC) -> int | None:
    try:
        fd = bus.fileno()
    except NotImplementedError:
        return None
    return fd if fd >= 0 else None


class BusReader:
    """Feeds ``reader`` with every frame ``bus`` receives, on ``loop``; ``stop()`` detaches."""

    def __init__(
        self, bus: can.BusABC, reader: can.AsyncBufferedReader, loop: asyncio.AbstractEventLoop
    ) -> None:
        self.bus = bus
        self.reader = reader
        self.loop = loop
        #: Why reception stopped (a receive error), or None while it runs.
        self.exception: BaseException | None = None
        self._fd = _fileno(bus)
        self._notifier: can.Notifier | None = None
        if self._fd is not None:
            loop.add_reader(self._fd, self._drain)
        else:
            self._notifier = can.Notifier(bus, [reader], timeout=NOTIFIER_TIMEOUT_S, loop=loop)

    @property
    def on_loop(self) -> bool:
        """True when the bus is read on the event loop (no thread)."""
        return self._fd is not None

    def _drain(self) -> None:
        try:
            for _ in range(DRAIN_MAX):
                msg = self.bus.recv(0)
                if msg is None:
                    return
                self.reader.on_message_received(msg)
        except (can.CanError, OSError, ValueError) as e:
            self.exception = e
            log.error("CAN reception stopped: %s", e)
            self._remove()

    def _remove(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(ValueError, OSError):
                self.loop.remove_reader(self._fd)
            self._fd = None

    def error(self) -> BaseException | None:
        """The exception that stopped reception, if any (ours or the Notifier's)."""
        if self._notifier is not None:
            return self._notifier.exception
        return self.exception

    def stop(self) -> None:
        """Stop reading (the bus stays open)."""
        self._remove()
        if self._notifier is not None:
            self._notifier.stop()
            self._notifier = None
