"""The gripper driver: ``harvestbot.devices.Gripper`` over the framed serial protocol of
docs/protocols/gripper.md, on pyserial-asyncio-fast.

- One request in flight at a time (the Arduino handles them in order); each waits for the reply
  with the same sequence number, with a per-command timeout and ``retries`` resends of the same
  frame (same SEQ, so the firmware answers a duplicate from its reply cache instead of cutting
  twice). A reply that never comes raises ``DeviceTimeout`` naming the gripper and the command.
- Corrupt frames (bad COBS, CRC, length) are dropped and counted (``stats.corrupt_frames``).
- Opening the port resets an Uno (DTR); the driver waits for the BOOT banner. A board that did not
  reset (``-hupcl``, a socket) is accepted when it answers VERSION instead.
- If the port vanishes (USB unplugged) a supervisor task reopens it every
  ``RECONNECT_INTERVAL_S``; requests meanwhile wait up to ``reconnect_timeout_s`` for it.
- ``stream_ir`` starts the firmware's IR stream and yields readings; it restarts the stream after a
  firmware reset or reconnect and stops it when the iterator is closed
  (use ``contextlib.aclosing``).
- A firmware reset (an unexpected BOOT, or a reopened port) puts the board back to its power-on
  state. Before any further request (the retry of the one it interrupted included) the driver
  restores what the running action needs (emitters, fingers, clamps: the last state each was
  set to), verifies it with STATUS (the servos' positions) and the punnet sensor (still
  attached under closed clamps) and only then sends the request; when it cannot, the
  request fails with ``DeviceError("gripper<n>", "firmware reset during <REQUEST>: ...")``.

The connection states follow aioesphomeapi's explicit enum (DESIGN.md section 9).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections import deque
from collections.abc import AsyncGenerator, Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, TypeVar

import serial
import serial_asyncio_fast

from harvestbot.config import GripperConfig, MotionConfig
from harvestbot.core.clock import Clock, SystemClock, Wire, wait_for
from harvestbot.core.errors import (
    ConfigurationError,
    DeviceError,
    DeviceTimeout,
    ResetNotRestored,
)
from harvestbot.core.ir_section import MouthGeometry, estimate_section, fill_fraction
from harvestbot.core.types import IrReading, PunnetReading
from harvestbot.drivers.gripper import messages as m
from harvestbot.drivers.gripper.codec import Frame, FrameDecoder, encode_frame

log = logging.getLogger(__name__)
T = TypeVar("T")

#: Between attempts to reopen a vanished port: USB re-enumeration takes about 0.5-1 s, so polling
#: five times a second brings the gripper back within a fifth of a second of it reappearing.
RECONNECT_INTERVAL_S = 0.2
#: Margin on top of a servo's travel time before its reply counts as lost (servo jitter, USB).
ACTION_MARGIN_S = 0.3
#: IR readings buffered for a slow stream consumer; older ones are dropped (stale IR is useless
#: for closed-loop scanning).
STREAM_QUEUE_LEN = 32
#: Periods without a stream sample before the driver restarts the stream (at least 50 ms).
STREAM_STALL_PERIODS = 20
STREAM_STALL_MIN_S = 0.05
#: Stream restarts in a row without a sample in between before giving up with DeviceTimeout.
STREAM_MAX_RESTARTS = 3
#: Stop the stream on close: a short timeout, the stream is harmless if the stop is lost.
STREAM_STOP_TIMEOUT_S = 0.1
#: Highest rate the firmware streams at (messages/firmware limit).
MAX_STREAM_HZ = 1000
#: Closing the port flushes and closes it in a worker thread; a hung-up tty returns at once.
CLOSE_TIMEOUT_S = 2.0
#: Round-trip times kept for statistics.
RTT_HISTORY = 2000


class _ResetMidRequest(Exception):
    """The board reset while a request waited for its reply: restore before resending."""


class LinkState(StrEnum):
    """Where the serial link is."""

    DISCONNECTED = "disconnected"
    CONNECTING = "connecting"  # port open, waiting for the reset banner
    READY = "ready"
    CLOSED = "closed"


@dataclass(frozen=True)
class GripperTimeouts:
    """Every timeout of the driver, in seconds (see ``from_config`` for where each comes from)."""

    reply_s: float = 0.2  # a short request at 115200 baud answers in a few ms; 0.2 s covers USB
    retries: int = 2
    banner_s: float = 3.0  # the Uno bootloader swallows the first 0.5-2 s after DTR
    reconnect_s: float = 5.0  # how long a request waits for a vanished port to come back
    fingers_s: float = 0.3 + ACTION_MARGIN_S + 0.2
    cut_s: float = 0.6 + ACTION_MARGIN_S + 0.2
    clamps_s: float = 0.4 + ACTION_MARGIN_S + 0.2

    @classmethod
    def from_config(cls, gripper: GripperConfig, motion: MotionConfig) -> GripperTimeouts:
        """Reply timeout, retries and banner wait from ``[gripper]``; each action's timeout is its
        servo travel (``motion.fingers_time_s``, ``motion.cut_time_s``, ``gripper.clamps_time_s``)
        plus ``ACTION_MARGIN_S`` plus the reply timeout."""
        r = gripper.reply_timeout_s
        return cls(
            reply_s=r,
            retries=gripper.retries,
            banner_s=gripper.reset_banner_timeout_s,
            reconnect_s=gripper.reconnect_timeout_s,
            fingers_s=motion.fingers_time_s + ACTION_MARGIN_S + r,
            cut_s=motion.cut_time_s + ACTION_MARGIN_S + r,
            clamps_s=gripper.clamps_time_s + ACTION_MARGIN_S + r,
        )


@dataclass
class LinkStats:
    """Counters of the link since the driver was made."""

    frames_tx: int = 0
    frames_rx: int = 0
    corrupt_frames: int = 0
    bad_payloads: int = 0
    retries: int = 0
    timeouts: int = 0
    stale_replies: int = 0
    resets_seen: int = 0
    reconnects: int = 0
    stream_samples: int = 0
    stream_lost: int = 0  # gaps in the firmware's event sequence numbers
    stream_dropped: int = 0  # readings dropped because the consumer was slow
    stream_restarts: int = 0
    rtt_s: deque[float] = field(default_factory=lambda: deque(maxlen=RTT_HISTORY))

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready counters (round-trip times summarised)."""
        out = {k: v for k, v in self.__dict__.items() if k != "rtt_s"}
        out["requests_timed"] = len(self.rtt_s)
        return out


def _sets(type_: m.MsgType, what: str) -> bool:
    """True when a request of ``type_`` sets ``what`` itself (no need to restore it first)."""
    return {
        m.MsgType.SET_EMITTERS: "emitters on",
        m.MsgType.SET_FINGERS: "fingers open",
        m.MsgType.SET_CLAMPS: "clamps open",
    }.get(type_) == what


class _Connection(asyncio.Protocol):
    """The asyncio protocol of one open port: feeds bytes to the driver, reports loss."""

    def __init__(self, driver: SerialGripper) -> None:
        self.driver = driver
        self.transport: asyncio.Transport | None = None
        self.lost: asyncio.Future[Exception | None] = asyncio.get_running_loop().create_future()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def data_received(self, data: bytes) -> None:
        self.driver._on_bytes(data)

    def connection_lost(self, exc: Exception | None) -> None:
        if self.driver.wire is not None:
            self.driver.wire.clear()  # what was on its way to or from this port is gone
        if not self.lost.done():
            self.lost.set_result(exc)


@dataclass
class _Pending:
    seq: int
    type: int
    future: asyncio.Future[Frame]


class SerialGripper:
    """A gripper on a serial port (``/dev/ttyUSB0``, ``/dev/serial/by-id/...``,
    ``socket://host:port``). Make it with ``await SerialGripper.connect(url, ...)``."""

    def __init__(
        self,
        url: str,
        *,
        device: str = "gripper",
        config: GripperConfig | None = None,
        timeouts: GripperTimeouts | None = None,
        clock: Clock | None = None,
        wire_clock: Clock | None = None,
        wire: Wire | None = None,
    ) -> None:
        """``clock`` stamps the readings; the link's timeouts run on ``wire_clock`` (real time
        unless given: the robot). A simulation on a VirtualClock passes its clock as both and the
        emulator link's ``wire``, on which every byte written or read is counted, so simulated
        time waits for the bytes (``harvestbot.core.clock.Wire``)."""
        if url.startswith("sim://"):
            raise ConfigurationError(
                "a sim:// port names an emulated gripper; the composition root starts it "
                "(harvestbot.sim.gripper_fw.start_emulated_gripper) and passes its pty path",
                key="gripper_port",
            )
        cfg = config or GripperConfig()
        self.url = url
        self.device = device
        self.baud = cfg.baud
        self.timeouts = timeouts or GripperTimeouts.from_config(cfg, MotionConfig())
        self.geometry = MouthGeometry(cfg.mouth_diameter_mm, cfg.ir_angles_deg, cfg.ir_range_mm)
        self._fill_empty_mm, self._fill_full_mm = cfg.fill_empty_mm, cfg.fill_full_mm
        self.clock: Clock = clock or SystemClock()
        self.wire_clock: Clock = wire_clock or SystemClock()
        self.wire = wire
        self.state = LinkState.DISCONNECTED
        self.stats = LinkStats()
        self.firmware: m.VersionInfo | None = None
        self.last_error: str | None = None
        self._decoder = FrameDecoder()
        self._conn: _Connection | None = None
        self._ready = asyncio.Event()
        self._banner: asyncio.Future[m.VersionInfo] | None = None
        self._lock = asyncio.Lock()
        self._seq = 0
        self._pending: _Pending | None = None
        self._supervisor: asyncio.Task[None] | None = None
        self._stream_queue: asyncio.Queue[IrReading | None] | None = None
        self._last_event_seq: int | None = None
        # What the running action has set up (None: never set, the power-on state is fine), to
        # restore after a firmware reset; the board's resets and what has been restored so far.
        self._want_emitters: bool | None = None
        self._want_fingers_open: bool | None = None
        self._want_clamps_open: bool | None = None
        self._punnet_attached: bool | None = None
        self._boots = 0
        self._restored_boots = 0
        self.restores = 0

    @property
    def closed(self) -> bool:
        """True after ``close``."""
        return self.state is LinkState.CLOSED

    # ---- life cycle --------------------------------------------------------------------------

    @classmethod
    async def connect(cls, url: str, **kwargs: Any) -> SerialGripper:
        """Open the port and wait until the firmware is ready (see ``open``)."""
        gripper = cls(url, **kwargs)
        await gripper.open()
        return gripper

    async def open(self) -> None:
        """Open the port, wait for the reset banner (or a VERSION reply), then keep the link up.

        Raises DeviceError when the port cannot be opened and DeviceTimeout when the firmware
        does not announce itself within the banner timeout.
        """
        if self.state is LinkState.CLOSED:
            raise DeviceError(self.device, "driver is closed")
        try:
            await self._open_once()
        except BaseException:
            await self._drop_connection()
            self.state = LinkState.DISCONNECTED
            raise
        self._supervisor = asyncio.get_running_loop().create_task(
            self._supervise(), name=f"{self.device}-link"
        )

    async def close(self) -> None:
        """Stop the supervisor and release the port (idempotent)."""
        if self.state is LinkState.CLOSED:
            return
        if self._stream_queue is not None and self._ready.is_set():
            with contextlib.suppress(DeviceError):
                await self._request(
                    m.MsgType.STREAM_IR, m.pack_u16(0), timeout_s=STREAM_STOP_TIMEOUT_S, retries=0
                )
        self.state = LinkState.CLOSED
        self._ready.clear()
        if self._supervisor is not None:
            self._supervisor.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._supervisor
            self._supervisor = None
        await self._drop_connection()
        self._wake_stream()

    async def _open_serial(self) -> _Connection:
        loop = asyncio.get_running_loop()
        conn: _Connection | None = None

        def factory() -> _Connection:
            nonlocal conn
            conn = _Connection(self)
            return conn

        # A second process on the same port (``hw gripper ping`` while the robot runs) would steal
        # replies: lock the tty (flock) for real ports.
        extra = {} if self.url.startswith("socket://") else {"exclusive": True}
        # Opening the port (DTR) is a signal the device has to see: on the wire before it can.
        if self.wire is not None:
            self.wire.sent(1)
        try:
            async with self.wire_clock.busy():  # the port opens in a worker thread
                await serial_asyncio_fast.create_serial_connection(
                    loop, factory, self.url, baudrate=self.baud, **extra
                )
        except (serial.SerialException, OSError, ValueError) as e:
            if self.wire is not None:
                self.wire.taken(1)  # nothing was opened
            raise DeviceError(self.device, f"cannot open {self.url}: {e}") from None
        assert conn is not None
        return conn

    async def _open_once(self) -> None:
        self.state = LinkState.CONNECTING
        self._decoder.reset()
        self._last_event_seq = None
        self._banner = asyncio.get_running_loop().create_future()
        self._conn = await self._open_serial()
        try:
            info = await wait_for(
                self.wire_clock, asyncio.shield(self._banner), self.timeouts.banner_s
            )
        except TimeoutError:
            # No reset on open (hupcl off, a socket): a board that answers VERSION is up.
            try:
                reply = await self._exchange(
                    m.MsgType.VERSION, b"", self.timeouts.reply_s, self.timeouts.retries
                )
            except DeviceTimeout:
                raise DeviceTimeout(
                    self.device,
                    f"no reset banner within {self.timeouts.banner_s:g} s and no reply to VERSION "
                    f"on {self.url}",
                ) from None
            info = self._parse(reply, m.unpack_version)
        if info.protocol != m.PROTOCOL_VERSION:
            raise DeviceError(
                self.device,
                f"firmware {info.firmware!r} speaks protocol {info.protocol}, "
                f"expected {m.PROTOCOL_VERSION}",
            )
        self.firmware = info
        self.state = LinkState.READY
        self._ready.set()

    async def _drop_connection(self) -> None:
        conn, self._conn = self._conn, None
        if conn is None:
            return
        if conn.transport is not None and not conn.transport.is_closing():
            conn.transport.close()
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(asyncio.shield(conn.lost), CLOSE_TIMEOUT_S)
        await asyncio.sleep(0)  # let the transport's close task finish

    async def _supervise(self) -> None:
        """Wait for the port to be lost, then reopen it until it is back."""
        while True:
            conn = self._conn
            if conn is not None:
                # shield: cancelling the supervisor must not cancel the connection's own future
                exc = await asyncio.shield(conn.lost)
                self.last_error = f"port lost: {exc}" if exc else "port closed"
                log.warning("%s: %s; reconnecting", self.device, self.last_error)
            self._ready.clear()
            self.state = LinkState.DISCONNECTED
            self._conn = None
            self._fail_pending(DeviceError(self.device, f"serial link lost ({self.url})"))
            while True:
                await self.wire_clock.sleep(RECONNECT_INTERVAL_S)
                try:
                    await self._open_once()
                except DeviceError as e:
                    self.last_error = str(e)
                    await self._drop_connection()
                    self.state = LinkState.DISCONNECTED
                    continue
                self.stats.reconnects += 1
                self._boots += 1  # the reopened board reset (DTR): its state is power-on
                self._wake_stream()  # restart the stream now rather than after a stall
                break

    # ---- receive -----------------------------------------------------------------------------

    def _on_bytes(self, data: bytes) -> None:
        if self.wire is not None:
            self.wire.taken(len(data))
        before = self._decoder.stats.corrupt
        for frame in self._decoder.feed(data):
            self.stats.frames_rx += 1
            self._on_frame(frame)
        self.stats.corrupt_frames += self._decoder.stats.corrupt - before

    def _on_frame(self, frame: Frame) -> None:
        if frame.type == m.MsgType.IR_SAMPLE:
            self._on_ir_sample(frame)
        elif frame.type == m.MsgType.BOOT:
            self._on_boot(frame)
        elif frame.type >= m.REPLY_BIT or frame.type == m.MsgType.ERROR:
            p = self._pending
            if p is None or frame.seq != p.seq or p.future.done():
                self.stats.stale_replies += 1
                return
            if frame.type == m.MsgType.ERROR or frame.type == m.reply_type(p.type):
                p.future.set_result(frame)
            else:
                self.stats.stale_replies += 1

    def _on_boot(self, frame: Frame) -> None:
        try:
            info = m.unpack_boot(frame.payload)
        except m.PayloadError:
            self.stats.bad_payloads += 1
            return
        self._last_event_seq = frame.seq
        if self._banner is not None and not self._banner.done():
            self._banner.set_result(info)
            return
        # An unexpected banner: the board reset under us. Its state is back to power-on
        # (emitters on, fingers open, stream off); a request in flight is retried by its caller.
        self.stats.resets_seen += 1
        self._boots += 1
        log.warning("%s: firmware reset (%s)", self.device, info.reset_cause)
        self._wake_stream()

    def _wake_stream(self) -> None:
        """Make a running stream restart (None in its queue) after a reset or reconnect."""
        queue = self._stream_queue
        if queue is None:
            return
        if queue.full():
            with contextlib.suppress(asyncio.QueueEmpty):
                queue.get_nowait()
        queue.put_nowait(None)

    def _on_ir_sample(self, frame: Frame) -> None:
        if self._last_event_seq is not None:
            gap = (frame.seq - self._last_event_seq - 1) & 0xFF
            self.stats.stream_lost += gap
        self._last_event_seq = frame.seq
        queue = self._stream_queue
        if queue is None:
            return
        try:
            sample = m.unpack_ir(frame.payload)
        except m.PayloadError:
            self.stats.bad_payloads += 1
            return
        self.stats.stream_samples += 1
        reading = self._reading(sample.distances_mm)
        if queue.full():
            with contextlib.suppress(asyncio.QueueEmpty):
                queue.get_nowait()
            self.stats.stream_dropped += 1
        queue.put_nowait(reading)

    def _fail_pending(self, error: Exception) -> None:
        p = self._pending
        if p is not None and not p.future.done():
            p.future.set_exception(error)

    # ---- requests ----------------------------------------------------------------------------

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFF
        return self._seq

    async def _exchange(
        self, type_: m.MsgType, payload: bytes, timeout_s: float, retries: int
    ) -> Frame:
        """Send one request (resending the same frame up to ``retries`` times) on the current
        connection and return its reply frame."""
        seq = self._next_seq()
        wire = encode_frame(Frame(seq, type_, payload))
        loop = asyncio.get_running_loop()
        boots = self._boots
        for attempt in range(retries + 1):
            if self._boots != boots and self.state is LinkState.READY:
                raise _ResetMidRequest()  # the retry would meet a board in power-on state
            conn = self._conn
            # A transport that is closing lost its port (a failed write aborts it at once, the
            # connection_lost callback follows from a worker thread): wait for the reconnect.
            if conn is None or conn.transport is None or conn.transport.is_closing():
                if self.state is LinkState.READY:
                    self._ready.clear()  # the supervisor sets it again once reconnected
                    self.state = LinkState.DISCONNECTED
                raise DeviceError(self.device, f"serial link lost ({self.url})")
            future: asyncio.Future[Frame] = loop.create_future()
            self._pending = _Pending(seq, type_, future)
            if attempt:
                self.stats.retries += 1
            t0 = loop.time()
            conn.transport.write(wire)
            if self.wire is not None:
                self.wire.sent(len(wire))
            self.stats.frames_tx += 1
            try:
                reply = await wait_for(self.wire_clock, future, timeout_s)
            except TimeoutError:
                self.stats.timeouts += 1
                continue
            finally:
                self._pending = None
            self.stats.rtt_s.append(loop.time() - t0)
            return reply
        raise DeviceTimeout(
            self.device,
            f"no reply to {type_.name} within {timeout_s:g} s ({retries + 1} attempts)",
        )

    async def _request(
        self,
        type_: m.MsgType,
        payload: bytes = b"",
        *,
        timeout_s: float | None = None,
        retries: int | None = None,
    ) -> Frame:
        """A request on a ready link: waits (bounded) for the link, retries, maps ERROR replies to
        DeviceError. A link lost mid-request is waited for and the request sent again."""
        if self.state is LinkState.CLOSED:
            raise DeviceError(self.device, "driver is closed")
        timeout = self.timeouts.reply_s if timeout_s is None else timeout_s
        tries = self.timeouts.retries if retries is None else retries
        async with self._lock:
            for _ in range(tries + 1):
                await self._wait_ready()
                try:
                    if self._boots != self._restored_boots:
                        await self._restore(type_)
                    reply = await self._exchange(type_, payload, timeout, tries)
                except _ResetMidRequest:
                    continue  # restored on the next pass, then sent again
                except (DeviceTimeout, ResetNotRestored):
                    raise
                except DeviceError:
                    if self.closed:
                        raise
                    continue  # link lost while waiting: wait for it and resend
                break
            else:
                raise DeviceError(self.device, f"serial link kept dropping during {type_.name}")
            if reply.type != m.MsgType.ERROR:
                self._remember(type_, payload, reply)
        if reply.type == m.MsgType.ERROR:
            _, code = self._parse(reply, m.unpack_error)
            text = m.ERROR_TEXT[code] if isinstance(code, m.ErrorCode) else f"firmware error {code}"
            raise DeviceError(self.device, f"{type_.name}: {text}")
        return reply

    def _remember(self, type_: m.MsgType, payload: bytes, reply: Frame) -> None:
        """Keep the actuator state a completed request set (what a reset must restore)."""
        if type_ is m.MsgType.SET_FINGERS:
            self._want_fingers_open = m.unpack_flag(payload, "SET_FINGERS")
        elif type_ is m.MsgType.SET_CLAMPS:
            self._want_clamps_open = m.unpack_flag(payload, "SET_CLAMPS")
            self._punnet_attached = None  # opened: released; closed: READ_PUNNET will say
        elif type_ is m.MsgType.SET_EMITTERS:
            self._want_emitters = m.unpack_flag(payload, "SET_EMITTERS")
        elif type_ is m.MsgType.READ_PUNNET:
            with contextlib.suppress(m.PayloadError):
                self._punnet_attached = m.unpack_punnet(reply.payload).attached

    async def _ask(self, type_: m.MsgType, payload: bytes = b"", timeout_s: float = 0.0) -> Frame:
        """One request inside a restore (the lock is held): an ERROR reply is a DeviceError."""
        reply = await self._exchange(
            type_, payload, timeout_s or self.timeouts.reply_s, self.timeouts.retries
        )
        if reply.type == m.MsgType.ERROR:
            _, code = self._parse(reply, m.unpack_error)
            raise DeviceError(self.device, f"{type_.name}: error {code}")
        return reply

    async def _restore(self, next_type: m.MsgType) -> None:
        """After a firmware reset: put back what the running action set up, except what
        ``next_type`` sets itself, and verify it; DeviceError naming the reset otherwise."""
        boots = self._boots
        what = f"firmware reset during {next_type.name}"
        try:
            steps: list[tuple[m.MsgType, bool, float]] = []
            if self._want_emitters is False and next_type is not m.MsgType.SET_EMITTERS:
                steps.append((m.MsgType.SET_EMITTERS, False, 0.0))
            if self._want_fingers_open is False and next_type is not m.MsgType.SET_FINGERS:
                steps.append((m.MsgType.SET_FINGERS, False, self.timeouts.fingers_s))
            if self._want_clamps_open is True and next_type is not m.MsgType.SET_CLAMPS:
                steps.append((m.MsgType.SET_CLAMPS, True, self.timeouts.clamps_s))
            for type_, flag, timeout in steps:
                await self._ask(type_, m.pack_flag(flag), timeout)
            status = self._parse(await self._ask(m.MsgType.STATUS), m.unpack_status)
        except _ResetMidRequest:
            raise
        except DeviceError as e:
            if self.state is not LinkState.READY or self._conn is None:
                raise  # the port went away meanwhile: wait for it, then restore again
            raise ResetNotRestored(
                self.device, f"{what}: could not restore the gripper ({e.reason})"
            ) from None
        wrong = [
            name
            for name, want, have in (
                ("emitters on", self._want_emitters, status.emitters_on),
                ("fingers open", self._want_fingers_open, status.fingers_open),
                ("clamps open", self._want_clamps_open, status.clamps_open),
            )
            if want is not None and want != have and not _sets(next_type, name)
        ]
        if wrong:
            raise ResetNotRestored(self.device, f"{what}: still wrong after the restore: {wrong}")
        await self._verify_held(what)
        if self._boots == boots:
            self._restored_boots = boots
            self.restores += 1
            log.warning("%s: %s: gripper state restored and verified", self.device, what)

    async def _verify_held(self, what: str) -> None:
        """The punnet sensor agrees with what is held: still attached under the closed clamps.
        (Nothing senses a berry held for the cut: by then the scan has lifted the IR sensors
        past it; STATUS says the fingers are closed again.)"""
        if self._punnet_attached and not self._want_clamps_open:
            punnet = self._parse(await self._ask(m.MsgType.READ_PUNNET), m.unpack_punnet)
            if not punnet.attached:
                raise ResetNotRestored(self.device, f"{what}: the punnet is no longer attached")

    async def _wait_ready(self) -> None:
        if self._ready.is_set():
            return
        if self.state is LinkState.CLOSED:
            raise DeviceError(self.device, "driver is closed")
        try:
            await wait_for(self.wire_clock, self._ready.wait(), self.timeouts.reconnect_s)
        except TimeoutError:
            why = f" ({self.last_error})" if self.last_error else ""
            raise DeviceError(
                self.device,
                f"offline: {self.url} not back within {self.timeouts.reconnect_s:g} s{why}",
            ) from None
        if self.closed:
            raise DeviceError(self.device, "driver is closed")

    def _parse(self, frame: Frame, unpack: Callable[[bytes], T]) -> T:
        try:
            return unpack(frame.payload)
        except m.PayloadError as e:
            self.stats.bad_payloads += 1
            raise DeviceError(self.device, f"malformed reply: {e}") from None

    def _reading(self, distances: m.Distances3) -> IrReading:
        est = estimate_section(distances, self.geometry)
        return IrReading(
            distances_mm=distances,
            centroid_mm=None if est is None else est.centroid_mm,
            diameter_mm=None if est is None else est.diameter_mm,
            timestamp_s=self.clock.now(),
        )

    def fault_counters(self) -> dict[tuple[str, str], int]:
        """What the link rode out, for the controller's incidents (``control.fault_watch``)."""
        s = self.stats
        return {
            (self.device, "firmware_reset"): s.resets_seen,
            (self.device, "port_lost"): s.reconnects,
            (self.device, "corrupt_frames"): s.corrupt_frames + s.bad_payloads,
            (self.device, "reply_lost"): s.timeouts,
            (self.device, "ir_stream_stall"): s.stream_restarts,
        }

    # ---- the Gripper protocol ----------------------------------------------------------------

    async def version(self) -> m.VersionInfo:
        """The firmware's protocol version and identification."""
        return self._parse(await self._request(m.MsgType.VERSION), m.unpack_version)

    async def status(self) -> m.Status:
        """Actuator state, stream rate and the firmware's own corrupt-frame count."""
        return self._parse(await self._request(m.MsgType.STATUS), m.unpack_status)

    async def set_emitters(self, on: bool) -> None:
        """Switch the IR emitters on or off (off also stops the IR stream)."""
        await self._request(m.MsgType.SET_EMITTERS, m.pack_flag(on))

    async def sunlight(self) -> float:
        """Ambient IR with the emitters off; DeviceError while the fingers close the mouth."""
        reply = await self._request(m.MsgType.READ_SUNLIGHT)
        return float(self._parse(reply, lambda p: m.unpack_u16(p, "READ_SUNLIGHT")))

    async def read_ir(self) -> IrReading:
        """One reading of the three IR sensors with the section estimate."""
        sample: m.IrSample = self._parse(await self._request(m.MsgType.READ_IR), m.unpack_ir)
        return self._reading(sample.distances_mm)

    async def stream_ir(self, rate_hz: float) -> AsyncGenerator[IrReading, None]:
        """IR readings at ``rate_hz`` until the iterator is closed (``contextlib.aclosing``)."""
        if not 0 < rate_hz <= MAX_STREAM_HZ:
            raise ValueError(f"IR stream rate must be in (0, {MAX_STREAM_HZ}] Hz, got {rate_hz}")
        if self._stream_queue is not None:
            raise DeviceError(self.device, "an IR stream is already running")
        rate = max(1, round(rate_hz))
        stall_s = max(STREAM_STALL_MIN_S, STREAM_STALL_PERIODS / rate)
        queue: asyncio.Queue[IrReading | None] = asyncio.Queue(maxsize=STREAM_QUEUE_LEN)
        self._stream_queue = queue
        try:
            await self._request(m.MsgType.STREAM_IR, m.pack_u16(rate))
            restarts = 0
            while True:
                try:
                    item = await wait_for(self.wire_clock, queue.get(), stall_s)
                except TimeoutError:
                    item = None
                if item is not None:
                    restarts = 0
                    yield item
                    continue
                if self.state is LinkState.CLOSED:
                    raise DeviceError(self.device, "driver closed during the IR stream")
                restarts += 1
                if restarts > STREAM_MAX_RESTARTS:
                    raise DeviceTimeout(
                        self.device,
                        f"IR stream stalled: no sample after {STREAM_MAX_RESTARTS} restarts",
                    )
                self.stats.stream_restarts += 1
                await self._request(m.MsgType.STREAM_IR, m.pack_u16(rate))
        finally:
            self._stream_queue = None
            if self._ready.is_set() and self.state is LinkState.READY:
                with contextlib.suppress(DeviceError):
                    await self._request(
                        m.MsgType.STREAM_IR,
                        m.pack_u16(0),
                        timeout_s=STREAM_STOP_TIMEOUT_S,
                        retries=1,
                    )

    async def set_fingers(self, open_: bool) -> None:
        """Open or close the fingers (returns when the servo has arrived)."""
        await self._request(
            m.MsgType.SET_FINGERS, m.pack_flag(open_), timeout_s=self.timeouts.fingers_s
        )

    async def cut(self) -> bool:
        """Close the cutter; True when the IR sensors no longer see the berry afterwards."""
        reply = await self._request(m.MsgType.CUT, timeout_s=self.timeouts.cut_s)
        result: m.CutResult = self._parse(reply, m.unpack_cut)
        return result.verified

    async def set_clamps(self, open_: bool) -> None:
        """Open or close the four punnet clamps (returns when the servo has arrived)."""
        await self._request(
            m.MsgType.SET_CLAMPS, m.pack_flag(open_), timeout_s=self.timeouts.clamps_s
        )

    async def punnet(self) -> PunnetReading:
        """The punnet-attached sensor and the two berry-amount sensors."""
        sample: m.PunnetSample = self._parse(
            await self._request(m.MsgType.READ_PUNNET), m.unpack_punnet
        )
        return PunnetReading(
            attached=sample.attached,
            fill_distances_mm=sample.fill_distances_mm,
            fill_fraction=fill_fraction(
                sample.fill_distances_mm, self._fill_empty_mm, self._fill_full_mm
            ),
        )
