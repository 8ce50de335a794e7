"""The bus owner: one reader task and one writer task on a python-can bus, plus the CiA 301
services the arms need (NMT, expedited SDO client, SYNC producer, heartbeat producer and consumer,
EMCY consumer) and the per-node frame dispatch the axes subscribe to.

Wire timeouts (SDO answers, heartbeat consumer) run on ``wire_clock``: real time by default (the
robot; a ScaledClock simulation, whose CAN latency and loop stalls do not scale with the clock),
the simulated clock when the whole wire is simulated on a VirtualClock that waits for every frame
(``harvestbot.app``). Periods (SYNC, heartbeat production) run on the injected Clock, so a
sped-up simulation only makes heartbeats more frequent, never late.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from harvestbot.config.models import CanConfig
from harvestbot.core.clock import Clock, SystemClock
from harvestbot.core.clock import timeout as clock_timeout
from harvestbot.core.errors import DeviceError, DeviceTimeout
from harvestbot.drivers.can import codec
from harvestbot.drivers.can.reception import BusReader

log = logging.getLogger(__name__)

#: A send that fails (TX buffer full) is retried after this pause, a few times.
WRITE_RETRY_DELAY_S = 0.002
WRITE_RETRIES = 5
#: Error frames within one heartbeat period above this count are reported as a bus warning.
ERROR_FRAME_WARNING = 10

FrameHandler = Callable[[codec.Frame, float], None]
NodeCallback = Callable[[int], None]
EmcyCallback = Callable[[codec.Emergency], None]


@dataclass
class NodeLink:
    """What the network knows about one drive: names for errors, heartbeat, PDO counters."""

    node_id: int
    device: str
    axis: str | None
    state: codec.NmtState | None = None
    last_heartbeat_s: float | None = None  # wire-clock time of the last heartbeat
    online: bool = False
    expect_pdos: bool = False
    tpdo_cycle: list[int] = field(default_factory=lambda: [-1, -1])
    tpdo_expected: int = 0  # TPDOs owed for closed SYNC cycles
    tpdo_received: int = 0
    tpdo_open: int = 0  # TPDOs received in the still open cycle
    tpdo_late: int = 0  # TPDOs missing when their cycle closed (late or lost)

    @property
    def tpdo_lost(self) -> int:
        """TPDOs owed for closed cycles and never received (a late one is not lost)."""
        return max(0, self.tpdo_expected - (self.tpdo_received - self.tpdo_open))


@dataclass
class NetworkStats:
    """Counters for the bench and can-scan."""

    frames_rx: int = 0
    frames_tx: int = 0
    error_frames: int = 0
    tx_errors: int = 0
    undecodable: int = 0
    sync_cycles: int = 0
    stale_sdo: int = 0


class CanNetwork:
    """Owns one python-can bus. Use ``await start()`` and ``await close()`` (or ``async with``)."""

    def __init__(
        self, bus: can.BusABC, clock: Clock, config: CanConfig, wire_clock: Clock | None = None
    ) -> None:
        self.bus = bus
        self.clock = clock
        #: What wire timeouts are measured on (real time unless the wire itself is simulated).
        self.wire_clock: Clock = wire_clock or SystemClock()
        self.config = config
        self.stats = NetworkStats()
        self.nodes: dict[int, NodeLink] = {}
        self.cycle = 0
        self.sync_s = 0.0  # clock time of the latest SYNC (the drives sample on it)
        self.bus_fault: str | None = None
        self.dispatch_wall_s = 0.0
        self._handlers: dict[int, list[FrameHandler]] = {}
        self._sync_callbacks: list[Callable[[int], None]] = []
        self._tick_callbacks: list[Callable[[], None]] = []
        self._lost_callbacks: list[NodeCallback] = []
        self._bootup_callbacks: list[NodeCallback] = []
        self._emcy_callbacks: dict[int, list[EmcyCallback]] = {}
        self._sdo_pending: dict[int, asyncio.Future[codec.SdoMessage]] = {}
        self._sdo_wanted: dict[int, tuple[int, int]] = {}
        self._sdo_locks: dict[int, asyncio.Lock] = {}
        self._queue: asyncio.Queue[codec.Frame] = asyncio.Queue()
        self._reader = can.AsyncBufferedReader()
        self._notifier: BusReader | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._sync_task: asyncio.Task[None] | None = None
        self._error_frames_window = 0
        self._error_window_start = self.wire_clock.now()
        self.error_frame_bursts = 0  # watchdog windows with more than ERROR_FRAME_WARNING

    # --- lifecycle -------------------------------------------------------------------------------
    async def start(self) -> None:
        """Attach the bus reader and start the reader, writer, heartbeat and watchdog tasks."""
        loop = asyncio.get_running_loop()
        self._notifier = BusReader(self.bus, self._reader, loop)
        self._tasks = [
            asyncio.create_task(self._read_loop(), name="can-reader"),
            asyncio.create_task(self._write_loop(), name="can-writer"),
            asyncio.create_task(self._heartbeat_loop(), name="can-heartbeat"),
            asyncio.create_task(self._watchdog_loop(), name="can-watchdog"),
        ]

    def start_sync(self) -> None:
        """Start producing SYNC every ``sync_period_s`` (the TPDOs answer each one)."""
        if self._sync_task is None:
            self._sync_task = asyncio.create_task(self._sync_loop(), name="can-sync")

    async def close(self) -> None:
        """Stop every task, flush nothing further, detach the bus reader (the bus stays open)."""
        tasks = [*self._tasks, *([self._sync_task] if self._sync_task else [])]
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        self._tasks = []
        self._sync_task = None
        for fut in self._sdo_pending.values():
            if not fut.done():
                fut.cancel()
        if self._notifier is not None:
            self._notifier.stop()
            self._notifier = None

    async def flush(self, timeout_s: float = 0.5) -> None:
        """Wait until every queued frame has been handed to the bus."""
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(timeout_s):
                await self._queue.join()

    # --- registration ----------------------------------------------------------------------------
    def add_node(self, node_id: int, device: str, axis: str | None) -> NodeLink:
        """Declare a drive so its heartbeat is consumed and its errors are named."""
        link = NodeLink(node_id, device, axis)
        self.nodes[node_id] = link
        self._sdo_locks[node_id] = asyncio.Lock()
        return link

    def on_frame(self, cob_id: int, handler: FrameHandler) -> None:
        """Call ``handler(frame, receive_wall_time_s)`` for every frame with this COB-ID."""
        self._handlers.setdefault(cob_id, []).append(handler)

    def on_sync(self, callback: Callable[[int], None]) -> None:
        """Call ``callback(cycle)`` right after each SYNC is queued."""
        self._sync_callbacks.append(callback)

    def on_tick(self, callback: Callable[[], None]) -> None:
        """Call ``callback()`` from the watchdog (at least every heartbeat period)."""
        self._tick_callbacks.append(callback)

    def on_heartbeat_lost(self, callback: NodeCallback) -> None:
        """Call ``callback(node)`` when a drive's heartbeat stops."""
        self._lost_callbacks.append(callback)

    def on_bootup(self, callback: NodeCallback) -> None:
        """Call ``callback(node)`` when a drive sends its boot-up message (it restarted)."""
        self._bootup_callbacks.append(callback)

    def on_emcy(self, node_id: int, callback: EmcyCallback) -> None:
        """Call ``callback(emcy)`` for each EMCY from ``node_id``."""
        self._emcy_callbacks.setdefault(node_id, []).append(callback)

    # --- sending ---------------------------------------------------------------------------------
    def send(self, frame: codec.Frame) -> None:
        """Queue a frame for the writer task (never blocks)."""
        if self.bus_fault is not None:
            raise DeviceError("can", self.bus_fault)
        self._queue.put_nowait(frame)

    def nmt(self, command: codec.NmtCommand, node_id: int = 0) -> None:
        """Send an NMT command to one node (0 = all)."""
        self.send(codec.encode_nmt(command, node_id))

    def _names(self, node_id: int) -> tuple[str, str | None]:
        link = self.nodes.get(node_id)
        return (link.device, link.axis) if link else (f"node{node_id}", None)

    async def sdo_read(self, node_id: int, index: int, sub: int) -> bytes:
        """Expedited upload of one entry; DeviceTimeout / DeviceError on no answer or abort."""
        msg = await self._sdo(node_id, codec.encode_sdo_upload(node_id, index, sub), index, sub)
        return msg.data

    async def sdo_write(self, node_id: int, index: int, sub: int, data: bytes) -> None:
        """Expedited download of one entry (1-4 bytes)."""
        frame = codec.encode_sdo_download(node_id, index, sub, data)
        await self._sdo(node_id, frame, index, sub)

    async def _sdo(
        self, node_id: int, request: codec.Frame, index: int, sub: int
    ) -> codec.SdoMessage:
        device, axis = self._names(node_id)
        where = f"SDO 0x{index:04X}:{sub:02X}"
        lock = self._sdo_locks.setdefault(node_id, asyncio.Lock())
        async with lock:
            loop = asyncio.get_running_loop()
            for _attempt in range(self.config.sdo_retries + 1):
                fut: asyncio.Future[codec.SdoMessage] = loop.create_future()
                self._sdo_pending[node_id] = fut
                self._sdo_wanted[node_id] = (index, sub)
                self.send(request)
                try:
                    async with clock_timeout(self.wire_clock, self.config.sdo_timeout_s):
                        msg = await fut
                except TimeoutError:
                    continue
                finally:
                    self._sdo_pending.pop(node_id, None)
                if msg.kind == codec.SdoKind.ABORT:
                    reason = f"{where} aborted: {codec.sdo_abort_text(msg.abort_code)}"
                    raise DeviceError(device, reason, axis=axis)
                if (msg.index, msg.subindex) != (index, sub):
                    reason = f"{where} answered for 0x{msg.index:04X}:{msg.subindex:02X}"
                    raise DeviceError(device, reason, axis=axis)
                return msg
            # Tell the server we gave up, so a late answer cannot be taken for the next request.
            self.send(codec.encode_sdo_abort(codec.SDO_RX_BASE, node_id, index, sub, 0x05040000))
            tries = self.config.sdo_retries + 1
            reason = f"{where}: no answer within {self.config.sdo_timeout_s} s ({tries} tries)"
            raise DeviceTimeout(device, reason, axis=axis)

    # --- tasks -----------------------------------------------------------------------------------
    async def _read_loop(self) -> None:
        while True:
            msg = await self._reader.get_message()
            self._dispatch(msg)

    def _dispatch(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            self.stats.error_frames += 1
            self._error_frames_window += 1
            return
        if msg.is_extended_id or msg.is_remote_frame:
            return
        self.stats.frames_rx += 1
        self.dispatch_wall_s = time.time()  # when our reader task got the frame (bench probe)
        try:
            frame = codec.Frame(msg.arbitration_id, bytes(msg.data))
            self._handle(frame, msg.timestamp)
        except codec.FrameError as e:
            self.stats.undecodable += 1
            log.warning("undecodable CAN frame 0x%03X %s: %s", msg.arbitration_id, msg.data, e)

    def _handle(self, frame: codec.Frame, wall_s: float) -> None:
        function, node = frame.function, frame.node_id
        if function == codec.SDO_TX_BASE:
            fut = self._sdo_pending.get(node)
            answer = codec.decode_sdo_response(frame)
            wanted = self._sdo_wanted.get(node)
            if fut is None or fut.done():
                return
            if answer.kind != codec.SdoKind.ABORT and (answer.index, answer.subindex) != wanted:
                self.stats.stale_sdo += 1  # a late answer to an earlier, timed-out request
                return
            fut.set_result(answer)
            return
        if function == codec.HEARTBEAT_BASE:
            self._heartbeat(*codec.decode_heartbeat(frame))
            return
        if function == codec.EMCY_BASE and node != 0:
            emcy = codec.decode_emcy(frame)
            for cb in self._emcy_callbacks.get(node, ()):
                cb(emcy)
            return
        link = self.nodes.get(node)
        if link is not None and function in (codec.TPDO1_BASE, codec.TPDO2_BASE):
            link.tpdo_cycle[0 if function == codec.TPDO1_BASE else 1] = self.cycle
            link.tpdo_received += 1
            link.tpdo_open += 1
        for handler in self._handlers.get(frame.cob_id, ()):
            handler(frame, wall_s)

    def _heartbeat(self, node_id: int, state: codec.NmtState) -> None:
        link = self.nodes.get(node_id)
        if link is None:
            return
        link.last_heartbeat_s = self.wire_clock.now()
        link.state = state
        link.online = True
        if state == codec.NmtState.BOOT_UP:
            for cb in self._bootup_callbacks:
                cb(node_id)

    async def _write_loop(self) -> None:
        while True:
            frame = await self._queue.get()
            try:
                await self._send_now(frame)
            finally:
                self._queue.task_done()

    async def _send_now(self, frame: codec.Frame) -> None:
        msg = can.Message(arbitration_id=frame.cob_id, data=frame.data, is_extended_id=False)
        for attempt in range(WRITE_RETRIES + 1):
            try:
                self.bus.send(msg)
                self.stats.frames_tx += 1
                return
            except can.CanError as e:
                self.stats.tx_errors += 1
                if attempt == WRITE_RETRIES:
                    self.bus_fault = f"bus error: cannot send ({e})"
                    log.error("CAN send failed: %s", e)
                    return
                await asyncio.sleep(WRITE_RETRY_DELAY_S)

    async def _sync_loop(self) -> None:
        period = self.config.sync_period_s
        deadline = self.clock.now()
        while True:
            deadline += period
            await self.clock.sleep(max(0.0, deadline - self.clock.now()))
            self._count_lost_pdos()
            self.cycle += 1
            self.sync_s = self.clock.now()
            self.stats.sync_cycles += 1
            self.send(codec.encode_sync())
            for cb in self._sync_callbacks:
                cb(self.cycle)

    def _count_lost_pdos(self) -> None:
        # Called just before the next SYNC: each expecting node owed two TPDOs for this cycle.
        for link in self.nodes.values():
            open_count, link.tpdo_open = link.tpdo_open, 0
            if not link.expect_pdos or self.cycle == 0:
                link.tpdo_received -= open_count  # not owed: do not count them either
                continue
            link.tpdo_expected += 2
            for k in (0, 1):
                if link.tpdo_cycle[k] != self.cycle:
                    link.tpdo_late += 1

    async def _heartbeat_loop(self) -> None:
        me = self.config.controller_node_id
        while True:
            with contextlib.suppress(DeviceError):
                self.send(codec.encode_heartbeat(me, codec.NmtState.OPERATIONAL))
            await self.clock.sleep(self.config.heartbeat_period_s)

    async def _watchdog_loop(self) -> None:
        # At least once per status period, so a lost heartbeat reaches the arms' status (and the
        # controller's fault watch) within one period of its timeout.
        period = min(
            self.config.heartbeat_period_s,
            self.config.heartbeat_timeout_s / 2,
            self.config.sync_period_s,
        )
        while True:
            await self.clock.sleep(period)
            now = self.wire_clock.now()  # consumer timeouts are wire timeouts
            # Frames still waiting for the reader mean this process, not the drives, was late
            # (a stalled loop): judge heartbeats only once the backlog is read.
            backlog = not self._reader.buffer.empty()
            for link in self.nodes.values():
                seen = link.last_heartbeat_s
                if (
                    not backlog
                    and link.online
                    and seen is not None
                    and now - seen > self.config.heartbeat_timeout_s
                ):
                    link.online = False
                    for cb in self._lost_callbacks:
                        cb(link.node_id)
            # The window is one watchdog period of *clock* time; report the wire time it spanned
            # (real on the robot; on a ScaledClock at 10x a 0.1 s clock period is 10 ms of bus
            # time).
            window_s, self._error_window_start = now - self._error_window_start, now
            if self._error_frames_window > ERROR_FRAME_WARNING:
                self.error_frame_bursts += 1
                log.warning(
                    "%d CAN error frames in %.0f ms", self._error_frames_window, window_s * 1000
                )
            self._error_frames_window = 0
            rx_error = self._notifier.error() if self._notifier is not None else None
            if rx_error is not None:
                self.bus_fault = f"bus error: reception stopped ({rx_error})"
            for tick in self._tick_callbacks:
                tick()

    # --- helpers ---------------------------------------------------------------------------------
    def lost_pdos(self) -> int:
        """TPDOs owed but never received since start, over every node."""
        return sum(link.tpdo_lost for link in self.nodes.values())

    def late_pdos(self) -> int:
        """TPDOs that missed the end of their SYNC cycle (late or lost), over every node."""
        return sum(link.tpdo_late for link in self.nodes.values())

    def wall_time(self) -> float:
        """Wall time in the bus timestamps' base (``time.time``), for latency figures."""
        return time.time()
