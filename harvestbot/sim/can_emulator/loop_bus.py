"""python-can's virtual bus, read on the event loop: the wire of a simulation on a VirtualClock.

A plain ``VirtualBus`` has no file descriptor, so a ``can.Notifier`` reads it in a thread of its
own and hands each frame to the loop with ``call_soon_threadsafe``: between the thread taking a
frame off the queue and the loop seeing it, nobody can tell it is on its way, and a VirtualClock
could move time past it. ``LoopVirtualBus`` is the same bus with an eventfd that is readable while
its queue holds frames; a Notifier or the drivers' ``BusReader`` then watches it with
``loop.add_reader`` (no thread), as they watch SocketCAN, and ``channel_wire`` tells the clock how
many frames wait in the queues of a channel's loop buses.
Frames from any sender (a plain VirtualBus of a probe or a test too) wake it.
"""

from __future__ import annotations

import contextlib
import os
import queue
import threading
from typing import Any

import can
from can.interfaces.virtual import VirtualBus

from harvestbot.core.clock import VirtualClock, Wire

_registry_lock = threading.Lock()
_by_channel: dict[object, list[LoopVirtualBus]] = {}


class _SignallingQueue(queue.Queue[can.Message]):
    """A queue that makes an eventfd readable whenever a frame is put in."""

    def __init__(self, maxsize: int, fd: int) -> None:
        super().__init__(maxsize)
        self._fd = fd

    def _put(self, item: can.Message) -> None:
        super()._put(item)
        with contextlib.suppress(OSError):  # closed by shutdown: the frame is moot
            os.eventfd_write(self._fd, 1)


class LoopVirtualBus(VirtualBus):
    """A ``VirtualBus`` with a file descriptor, so a Notifier with a loop reads it on the loop."""

    def __init__(self, channel: str | int = "channel-0", **kwargs: Any) -> None:
        super().__init__(channel=channel, **kwargs)
        self._fd = os.eventfd(0, os.EFD_NONBLOCK | os.EFD_CLOEXEC)
        signalling = _SignallingQueue(self.queue.maxsize, self._fd)
        with can.interfaces.virtual.channels_lock:
            index = self.channel.index(self.queue)
            self.channel[index] = signalling
        self.queue = signalling
        with _registry_lock:
            _by_channel.setdefault(self.channel_id, []).append(self)

    def fileno(self) -> int:
        """The eventfd a Notifier watches (readable while frames wait)."""
        return self._fd

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg, filtered = super()._recv_internal(timeout)
        # Reset the eventfd, then set it again if frames are left (a put racing with the reset
        # sets it itself): readable exactly while the queue is not empty.
        with contextlib.suppress(BlockingIOError):
            os.eventfd_read(self._fd)
        if not self.queue.empty():
            os.eventfd_write(self._fd, 1)
        return msg, filtered

    def shutdown(self) -> None:
        """Leave the channel and close the eventfd."""
        with _registry_lock:
            buses = _by_channel.get(self.channel_id, [])
            if self in buses:
                buses.remove(self)
            if not buses:
                _by_channel.pop(self.channel_id, None)
        was_open = self._open
        super().shutdown()
        if was_open:
            os.close(self._fd)


def frames_waiting(channel: object) -> int:
    """Frames put on ``channel`` that its loop buses have not handed to their Notifier yet."""
    with _registry_lock:
        buses = list(_by_channel.get(channel, ()))
    return sum(bus.queue.qsize() for bus in buses)


def channel_wire(clock: VirtualClock, channel: object) -> Wire:
    """A wire of ``clock`` that carries what waits in ``channel``'s loop buses."""
    return clock.wire(f"CAN channel {channel!r}", count=lambda: frames_waiting(channel))
