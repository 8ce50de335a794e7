"""Device incidents: every fault the robot rode out (and the one that stopped it) as an event.

An incident is one device and one kind of trouble (``firmware_reset``, ``port_lost``,
``stale_status``, ``camera_outage`` ...) from its first occurrence until it is over. Repeated
occurrences while it is open are counted into it. Opening one is a warning in the EventLog (the
console's log); closing it is an info event when the device recovered and an error when it did
not; the closed incident goes to ``sink`` (the records' ``device_incidents`` table). The console's
device panel shows the open ones and a count per device (``health_note``).

Observers only: nothing here commands a device.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, replace

from harvestbot.control.events import EventLog
from harvestbot.core.clock import Clock

#: A counted incident (counter-based: resets, corrupt frames, late frames) with no new
#: occurrence for this long is over, and recovered.
QUIET_S = 2.0
#: Closed incidents kept in memory (the records keep them all; a long run must not grow).
KEEP_CLOSED = 200


@dataclass(frozen=True, slots=True)
class Incident:
    """One incident; ``ended_s`` and ``recovered`` are None while it is open."""

    device: str
    kind: str
    started_s: float
    count: int = 1
    detail: str = ""
    last_s: float = 0.0
    ended_s: float | None = None
    recovered: bool | None = None
    #: Counted incidents end by themselves when quiet; an outage ends when its owner says so.
    ends_when_quiet: bool = True


Sink = Callable[[Incident], Awaitable[None]]


class IncidentLog:
    """Open and closed incidents of one run."""

    def __init__(self, clock: Clock, events: EventLog, sink: Sink | None = None) -> None:
        self.clock = clock
        self.events = events
        self.sink = sink
        self._open: dict[tuple[str, str], Incident] = {}
        self.closed: deque[Incident] = deque(maxlen=KEEP_CLOSED)
        self._closed_per_device: Counter[str] = Counter()

    def note(
        self,
        device: str,
        kind: str,
        detail: str = "",
        count: int = 1,
        *,
        ends_when_quiet: bool = True,
    ) -> Incident:
        """``count`` more occurrences of ``kind`` on ``device`` now (opens the incident).
        ``ends_when_quiet`` False: it stays open until ``end`` (an outage being retried)."""
        now = self.clock.now()
        key = (device, kind)
        inc = self._open.get(key)
        if inc is None:
            inc = Incident(device, kind, now, count, detail, now, ends_when_quiet=ends_when_quiet)
            self.events.warning(
                device, f"{kind.replace('_', ' ')}: {detail}" if detail else kind, kind=kind
            )
        else:
            inc = replace(inc, count=inc.count + count, last_s=now, detail=detail or inc.detail)
        self._open[key] = inc
        return inc

    def is_open(self, device: str, kind: str) -> bool:
        """True while that incident is open."""
        return (device, kind) in self._open

    async def end(self, device: str, kind: str, *, recovered: bool, detail: str = "") -> None:
        """Close the incident (nothing when none is open)."""
        inc = self._open.pop((device, kind), None)
        if inc is None:
            return
        now = self.clock.now()
        done = replace(inc, ended_s=now, recovered=recovered, detail=detail or inc.detail)
        self.closed.append(done)
        self._closed_per_device[device] += 1
        span = now - inc.started_s
        what = f"{kind.replace('_', ' ')} ({done.count} times over {span:.2f} s)"
        if recovered:
            self.events.info(device, f"{what}: recovered", kind=kind, count=done.count)
        else:
            self.events.error(device, f"{what}: not recovered: {done.detail}", kind=kind)
        if self.sink is not None:
            await self.sink(done)

    async def close_quiet(self, quiet_s: float = QUIET_S) -> None:
        """Close, as recovered, every open incident with no occurrence for ``quiet_s``."""
        now = self.clock.now()
        quiet = [
            k for k, i in self._open.items() if i.ends_when_quiet and now - i.last_s >= quiet_s
        ]
        for device, kind in quiet:
            await self.end(device, kind, recovered=True)

    async def finish(self, fault_device: str | None = None, reason: str = "") -> None:
        """The run ended: the incidents of the device that stopped it did not recover, nor did
        an outage still being ridden out; counted ones (nothing new since) did."""
        for device, kind in list(self._open):
            inc = self._open[(device, kind)]
            if device == fault_device:
                await self.end(device, kind, recovered=False, detail=reason)
            elif not inc.ends_when_quiet:
                await self.end(device, kind, recovered=False, detail="still out when the run ended")
            else:
                await self.end(device, kind, recovered=True)

    def devices(self) -> set[str]:
        """Every device that had an incident this run."""
        return set(self._closed_per_device) | {i.device for i in self._open.values()}

    def open_incidents(self) -> list[Incident]:
        """The incidents still open, oldest first."""
        return sorted(self._open.values(), key=lambda i: i.started_s)

    def health_note(self, device: str) -> str:
        """What the device panel adds to a device's health: its open incidents and how many it
        had this run ("" when none)."""
        now_open = [i for i in self._open.values() if i.device == device]
        total = self._closed_per_device[device] + len(now_open)
        if not total:
            return ""
        parts = [f"{i.kind.replace('_', ' ')} x{i.count}" for i in now_open]
        head = f"; now: {', '.join(parts)}" if parts else ""
        return f" ({total} incident{'s' if total != 1 else ''} this run{head})"
