"""Keeping the controller's event loop responsive beside CPU-heavy work in the same process.

The loop (CAN reader, 40 Hz status, rail guard) shares the process with perception in worker
threads and the console's threads. Two levers, both measured by ``harvestbot bench can``:

- ``lower_thread_priority``: a worker thread runs at a higher nice value than the loop's thread,
  so when both want a CPU the kernel runs the loop first (Linux schedules threads, and a thread's
  nice value is its own; raising it needs no privilege, lowering it back does);
- ``sys.setswitchinterval``: how long a Python thread may hold the GIL while another waits
  (5 ms by default); a CAN frame can wait that long for the reader.
"""

from __future__ import annotations

import logging
import os
import threading

_log = logging.getLogger(__name__)

#: A nice value to try for worker threads beside the controller (``bench can --worker-nice``).
WORKER_NICE = 10


def lower_thread_priority(nice: int = WORKER_NICE) -> bool:
    """Give the calling thread the nice value ``nice`` (higher = yields sooner); False when the
    platform cannot (no per-thread priority) or refuses."""
    setpriority = getattr(os, "setpriority", None)
    if setpriority is None or not hasattr(threading, "get_native_id"):
        return False
    try:
        setpriority(os.PRIO_PROCESS, threading.get_native_id(), nice)
    except OSError as e:
        _log.debug("cannot set this thread's nice value to %d: %s", nice, e)
        return False
    return True
