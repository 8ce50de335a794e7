"""The gripper's Arduino firmware, emulated: speaks the framed protocol of
docs/protocols/gripper.md from the device side, on a pty pair (``PtyLink``, the default, a real
termios serial path) or a TCP socket (``TcpLink``, for a fake gripper in another process).

Sensor values come from a ``GripperWorld``; actuator moves take the configured servo times and are
reported to the world when they finish. Like an Uno, the emulated board resets when the host opens
the port (DTR): it ignores input while its bootloader runs (``FirmwareTiming.boot_s``), then sends
the BOOT banner. Fault injection (``GripperFirmware`` methods and ``PtyLink.unplug``): garbage
bytes, CRC errors, lost replies, a reset, a stalled servo, the port vanishing (and coming back
under the same stable path, like ``/dev/serial/by-id/...`` after a USB replug).

Time: the board's timers (boot, servo moves, the IR stream) run on the firmware's ``clock`` (real
time unless given). A ``PtyLink`` on a VirtualClock counts every byte it reads and writes on a
``Wire`` of that clock (``link.wire``; the driver counts its side on the same wire), so simulated
time waits for bytes in flight and the firmware sees each request at the instant it was sent.

The UART's bit rate is modelled only when a link is given ``baud`` (bytes then take 10 bits each
in both directions; otherwise a pty moves them at memory speed). What it does not model: the
bootloader's reaction to bytes sent during the boot window (they are dropped), and a sketch's
``Serial.write`` blocking when the line is saturated (bytes queue instead).
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import fcntl
import os
import random
import shutil
import tempfile
import tty
from collections.abc import AsyncIterator, Callable, Coroutine
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harvestbot.config import GripperConfig, MotionConfig
from harvestbot.core.clock import Clock, SystemClock, VirtualClock, Wire
from harvestbot.drivers.gripper import messages as m
from harvestbot.drivers.gripper.codec import Frame, FrameDecoder, encode_frame
from harvestbot.sim.gripper_world import GripperWorld

if TYPE_CHECKING:
    from harvestbot.drivers.gripper import SerialGripper

FIRMWARE_ID = "harvestbot-gripper-emu 2.1"
#: The firmware's ADC range for the sunlight reading (10-bit).
SUNLIGHT_MAX_RAW = 1023
#: Highest IR stream rate the firmware accepts (the sensors' ADC sampling limit).
MAX_STREAM_HZ = 1000
#: While no host has the pty open, look for one this often (a real board needs no polling).
OPEN_POLL_S = 0.005
#: Settling time of the IR receivers after the emitters switch off for a sunlight reading.
SUNLIGHT_SETTLE_S = 0.002


@dataclass(frozen=True)
class FirmwareTiming:
    """How long the emulated board takes for each thing (seconds)."""

    boot_s: float = 0.05  # a real Uno's bootloader: 0.5-2 s (libraries.md section 4)
    fingers_s: float = 0.3
    cut_s: float = 0.6
    clamps_s: float = 0.4

    @classmethod
    def from_config(
        cls, gripper: GripperConfig, motion: MotionConfig, *, boot_s: float = 0.05
    ) -> FirmwareTiming:
        """Servo times from the robot config."""
        return cls(boot_s, motion.fingers_time_s, motion.cut_time_s, gripper.clamps_time_s)

    @classmethod
    def fast(cls) -> FirmwareTiming:
        """Short times for tests and commissioning demos."""
        return cls(boot_s=0.02, fingers_s=0.01, cut_s=0.02, clamps_s=0.01)


@dataclass
class FirmwareCounters:
    """What the emulated board has seen and done."""

    boots: int = 0
    requests: int = 0
    duplicates: int = 0  # retried requests answered from the reply cache
    replies_dropped: int = 0
    replies_corrupted: int = 0
    garbage_bytes: int = 0
    stream_samples: int = 0
    ignored_while_booting: int = 0


def corrupt_frame_bytes(wire: bytes) -> bytes:
    """Flip bits in the middle of an encoded frame so its CRC fails (never creating a 0x00)."""
    b = bytearray(wire)
    body = [i for i, x in enumerate(b) if x != 0]
    i = body[len(body) // 2]
    flipped = b[i] ^ 0x55
    b[i] = flipped if flipped else b[i] ^ 0xAA
    return bytes(b)


class GripperFirmware:
    """The device side of the protocol, independent of the byte transport.

    A link calls ``attach(write)`` when a host opens the port, ``feed(data)`` with bytes from the
    host and ``detach()`` when it goes away. Every task it starts is named and ends in ``detach``.
    """

    def __init__(
        self,
        world: GripperWorld,
        *,
        timing: FirmwareTiming | None = None,
        seed: int = 0,
        clock: Clock | None = None,
    ) -> None:
        self.world = world
        self.timing = timing or FirmwareTiming()
        #: The board's timers (``timing``, the IR stream, its microsecond stamps) run on this.
        self.clock: Clock = clock or SystemClock()
        self.counters = FirmwareCounters()
        self._rng = random.Random(seed)
        self._write: Callable[[bytes], None] | None = None
        self._decoder = FrameDecoder()
        self._queue: asyncio.Queue[Frame] = asyncio.Queue()
        self._tasks: set[asyncio.Task[None]] = set()
        self._worker: asyncio.Task[None] | None = None
        self._stream: asyncio.Task[None] | None = None
        self._booting = False
        self._boot_time = 0.0
        self._event_seq = 0
        self._last: tuple[int, int, Frame] | None = None  # (seq, type, reply) for retries
        self._drop_replies = 0
        self._corrupt_replies = 0
        self._stall_next = False
        self._power_on()

    # ---- state -------------------------------------------------------------------------------

    def _power_on(self) -> None:
        self.emitters_on = True
        self.fingers_open = True
        self.clamps_open = False
        self.stream_rate_hz = 0
        self._last = None
        self._decoder.reset()

    @property
    def connected(self) -> bool:
        """True while a host has the port open."""
        return self._write is not None

    @property
    def rx_corrupt(self) -> int:
        """Corrupt frames received from the host."""
        return self._decoder.stats.corrupt

    def _loop_time(self) -> float:
        return self.clock.now()

    # ---- link side ---------------------------------------------------------------------------

    def attach(
        self, write: Callable[[bytes], None], *, cause: m.ResetCause, reset: bool = True
    ) -> None:
        """A host opened the port: the board resets (DTR) and boots. With ``reset`` False (the
        board's reset line decoupled, ``stty -hupcl``) it keeps running and sends no banner."""
        self._write = write
        if reset:
            self.reset(cause)
            return
        self._booting = False
        if self._boot_time == 0.0:
            self._boot_time = self._loop_time()
        self._worker = self._spawn(self._serve(), "gripper-fw-loop")

    def detach(self) -> None:
        """The host closed the port or the link went away: stop everything."""
        self._write = None
        self._stop_tasks()

    def feed(self, data: bytes) -> None:
        """Bytes from the host."""
        if self._booting:
            self.counters.ignored_while_booting += len(data)
            return
        for frame in self._decoder.feed(data):
            self._queue.put_nowait(frame)

    def _spawn(self, coro: Coroutine[Any, Any, None], name: str) -> asyncio.Task[None]:
        task = asyncio.get_running_loop().create_task(coro, name=name)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    def _stop_tasks(self) -> None:
        for t in list(self._tasks):
            t.cancel()
        self._worker = None
        self._stream = None
        self._queue = asyncio.Queue()

    async def wait_idle(self) -> None:
        """Wait until every task of the firmware has ended (after ``detach``)."""
        while self._tasks:
            await asyncio.gather(*list(self._tasks), return_exceptions=True)

    # ---- fault injection ---------------------------------------------------------------------

    def reset(self, cause: m.ResetCause = m.ResetCause.WATCHDOG) -> None:
        """Reset the board now: state lost, stream stopped, BOOT banner after ``boot_s``."""
        self._stop_tasks()
        self._power_on()
        if self._write is None:
            return
        self._booting = True
        self._spawn(self._boot(cause), "gripper-fw-boot")

    def inject_garbage(self, n_bytes: int = 16, *, data: bytes | None = None) -> None:
        """Send line noise (random bytes, or ``data``) to the host now."""
        noise = (
            data if data is not None else bytes(self._rng.randrange(256) for _ in range(n_bytes))
        )
        self.counters.garbage_bytes += len(noise)
        self._out(noise)

    def corrupt_next_replies(self, n: int = 1) -> None:
        """Damage the next ``n`` replies on the wire (their CRC fails at the host)."""
        self._corrupt_replies += n

    def drop_next_replies(self, n: int = 1) -> None:
        """Carry out the next ``n`` requests but lose their replies."""
        self._drop_replies += n

    def stall_next_action(self) -> None:
        """The next finger, cutter or clamp move stalls (ERROR ACTUATOR_STALL)."""
        self._stall_next = True

    # ---- output ------------------------------------------------------------------------------

    def _out(self, data: bytes) -> None:
        if self._write is not None:
            self._write(data)

    def _send_reply(self, reply: Frame) -> None:
        if self._drop_replies > 0:
            self._drop_replies -= 1
            self.counters.replies_dropped += 1
            return
        wire = encode_frame(reply)
        if self._corrupt_replies > 0:
            self._corrupt_replies -= 1
            self.counters.replies_corrupted += 1
            wire = corrupt_frame_bytes(wire)
        self._out(wire)

    def _send_event(self, type_: m.MsgType, payload: bytes) -> None:
        self._event_seq = (self._event_seq + 1) & 0xFF
        self._out(encode_frame(Frame(self._event_seq, type_, payload)))

    def _t_us(self) -> int:
        return int((self._loop_time() - self._boot_time) * 1e6) & 0xFFFFFFFF

    # ---- boot and the main loop --------------------------------------------------------------

    async def _boot(self, cause: m.ResetCause) -> None:
        await self.clock.sleep(self.timing.boot_s)
        self._booting = False
        self._boot_time = self._loop_time()
        self._event_seq = 0
        self.counters.boots += 1
        self.world.on_fingers(True)
        self.world.on_clamps(False)
        info = m.VersionInfo(m.PROTOCOL_VERSION, FIRMWARE_ID, cause)
        self._send_event(m.MsgType.BOOT, m.pack_boot(info))
        self._worker = self._spawn(self._serve(), "gripper-fw-loop")

    async def _serve(self) -> None:
        while True:
            frame = await self._queue.get()
            if frame.type >= m.REPLY_BIT:
                continue  # the host does not send replies or events; ignore
            self.counters.requests += 1
            last = self._last
            if last is not None and last[0] == frame.seq and last[1] == frame.type:
                self.counters.duplicates += 1
                self._send_reply(last[2])
                continue
            reply = await self._handle(frame)
            self._last = (frame.seq, frame.type, reply)
            self._send_reply(reply)

    def _error(self, frame: Frame, code: m.ErrorCode) -> Frame:
        return Frame(frame.seq, m.MsgType.ERROR, m.pack_error(frame.type, code))

    def _ok(self, frame: Frame, payload: bytes) -> Frame:
        return Frame(frame.seq, m.reply_type(frame.type), payload)

    async def _handle(self, f: Frame) -> Frame:
        try:
            t = m.MsgType(f.type)
        except ValueError:
            return self._error(f, m.ErrorCode.UNKNOWN_TYPE)
        if t not in m.REQUESTS:
            return self._error(f, m.ErrorCode.UNKNOWN_TYPE)
        try:
            return await self._dispatch(t, f)
        except m.PayloadError:
            return self._error(f, m.ErrorCode.BAD_LENGTH)

    async def _dispatch(self, t: m.MsgType, f: Frame) -> Frame:
        no_args = (m.MsgType.VERSION, m.MsgType.STATUS, m.MsgType.READ_SUNLIGHT, m.MsgType.READ_IR)
        if t in no_args and f.payload:
            return self._error(f, m.ErrorCode.BAD_LENGTH)
        if t is m.MsgType.VERSION:
            return self._ok(f, m.pack_version(m.VersionInfo(m.PROTOCOL_VERSION, FIRMWARE_ID)))
        if t is m.MsgType.STATUS:
            status = m.Status(
                self.emitters_on,
                self.fingers_open,
                self.clamps_open,
                self.stream_rate_hz,
                self.rx_corrupt,
                int((self._loop_time() - self._boot_time) * 1000),
            )
            return self._ok(f, m.pack_status(status))
        if t is m.MsgType.SET_EMITTERS:
            on = m.unpack_flag(f.payload, "SET_EMITTERS")
            self.emitters_on = on
            if not on:
                self._set_stream(0)  # no emitters, no IR stream
            return self._ok(f, m.pack_flag(on))
        if t is m.MsgType.READ_SUNLIGHT:
            if not self.fingers_open:
                return self._error(f, m.ErrorCode.MOUTH_CLOSED)
            # Emitters off for the reading so only ambient IR reaches the receivers.
            await self.clock.sleep(SUNLIGHT_SETTLE_S)
            raw = max(0, min(SUNLIGHT_MAX_RAW, round(self.world.sunlight())))
            return self._ok(f, m.pack_u16(raw))
        if t is m.MsgType.READ_IR:
            if not self.emitters_on:
                return self._error(f, m.ErrorCode.EMITTERS_OFF)
            sample = m.IrSample(self._t_us(), self.world.ir_distances_mm())
            return self._ok(f, m.pack_ir(sample))
        if t is m.MsgType.STREAM_IR:
            rate = m.unpack_u16(f.payload, "STREAM_IR")
            if rate > MAX_STREAM_HZ:
                return self._error(f, m.ErrorCode.BAD_ARGUMENT)
            if rate and not self.emitters_on:
                return self._error(f, m.ErrorCode.EMITTERS_OFF)
            self._set_stream(rate)
            return self._ok(f, m.pack_u16(rate))
        if t is m.MsgType.SET_FINGERS:
            open_ = m.unpack_flag(f.payload, "SET_FINGERS")
            if not await self._move(self.timing.fingers_s):
                return self._error(f, m.ErrorCode.ACTUATOR_STALL)
            self.fingers_open = open_
            self.world.on_fingers(open_)
            return self._ok(f, m.pack_flag(open_))
        if t is m.MsgType.CUT:
            if f.payload:
                return self._error(f, m.ErrorCode.BAD_LENGTH)
            if not self.emitters_on:
                return self._error(f, m.ErrorCode.EMITTERS_OFF)  # no way to verify the cut
            if not await self._move(self.timing.cut_s):
                return self._error(f, m.ErrorCode.ACTUATOR_STALL)
            self.world.on_cut()
            after = self.world.ir_distances_mm()
            verified = all(d is None for d in after)
            return self._ok(f, m.pack_cut(m.CutResult(verified, after)))
        if t is m.MsgType.SET_CLAMPS:
            open_ = m.unpack_flag(f.payload, "SET_CLAMPS")
            if not await self._move(self.timing.clamps_s):
                return self._error(f, m.ErrorCode.ACTUATOR_STALL)
            self.clamps_open = open_
            self.world.on_clamps(open_)
            return self._ok(f, m.pack_flag(open_))
        if t is m.MsgType.READ_PUNNET:
            if f.payload:
                return self._error(f, m.ErrorCode.BAD_LENGTH)
            punnet = m.PunnetSample(self.world.punnet_attached(), self.world.fill_distances_mm())
            return self._ok(f, m.pack_punnet(punnet))
        return self._error(f, m.ErrorCode.UNKNOWN_TYPE)

    async def _move(self, duration_s: float) -> bool:
        """Run a servo move; False when it stalls (fault injection)."""
        await self.clock.sleep(duration_s)
        if self._stall_next:
            self._stall_next = False
            return False
        return True

    def _set_stream(self, rate_hz: int) -> None:
        if self._stream is not None:
            self._stream.cancel()
            self._stream = None
        self.stream_rate_hz = rate_hz
        if rate_hz:
            self._stream = self._spawn(self._stream_loop(rate_hz), "gripper-fw-stream")

    async def _stream_loop(self, rate_hz: int) -> None:
        # Absolute deadlines so the rate does not drift with the loop's scheduling latency.
        period = 1.0 / rate_hz
        next_t = self._loop_time()
        while True:
            sample = m.IrSample(self._t_us(), self.world.ir_distances_mm())
            self._send_event(m.MsgType.IR_SAMPLE, m.pack_ir(sample))
            self.counters.stream_samples += 1
            next_t += period
            delay = next_t - self._loop_time()
            if delay < -period:
                next_t = self._loop_time()  # fell far behind (loop blocked): skip, don't burst
                delay = 0.0
            await self.clock.sleep(max(0.0, delay))


class SerialLine:
    """One direction of a UART at ``baud`` (8N1: 10 bits a byte): when each chunk has arrived."""

    def __init__(self, baud: int) -> None:
        self.byte_s = 10.0 / baud
        self.busy_until = 0.0

    def delay_s(self, n_bytes: int, now: float) -> float:
        """Seconds from ``now`` until the last of ``n_bytes`` sent now has crossed the line."""
        start = max(now, self.busy_until)
        self.busy_until = start + n_bytes * self.byte_s
        return self.busy_until - now


#: The emulator's pty link lives in a temporary folder named after the process that made it.
LINK_FOLDER_PREFIX = "harvestbot-gripper-"


def remove_stale_link_folders(tmp_root: str | None = None) -> list[Path]:
    """Remove the link folders of processes that no longer run (a ``kill -9`` leaves them
    behind: nothing else would); returns those removed."""
    root = Path(tmp_root or tempfile.gettempdir())
    removed = []
    for folder in root.glob(f"{LINK_FOLDER_PREFIX}*"):
        pid_text = folder.name[len(LINK_FOLDER_PREFIX) :].split("-", 1)[0]
        if not folder.is_dir() or not pid_text.isdigit() or _alive(int(pid_text)):
            continue
        shutil.rmtree(folder, ignore_errors=True)
        removed.append(folder)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # somebody else's process: alive
        return True
    return True


class PtyLink:
    """Serves a ``GripperFirmware`` on a pty pair under a stable path (a symlink to the slave).

    The host opens ``path`` like ``/dev/ttyUSB0``. The link notices the host opening the port (the
    board resets and boots, as an Uno does on DTR) and closing it. ``unplug`` makes the device
    disappear, optionally coming back after a delay under the same ``path`` (a new pty behind it).
    With ``baud`` the link delays bytes in both directions as a UART at that rate would (a pty
    alone moves them at memory speed); when the firmware sends more than the line carries, its
    bytes queue (a real sketch's ``Serial.write`` would block instead).
    """

    def __init__(
        self,
        firmware: GripperFirmware,
        *,
        path: str | Path | None = None,
        reset_on_open: bool = True,
        baud: int | None = None,
    ) -> None:
        self.firmware = firmware
        self.clock = firmware.clock
        self.reset_on_open = reset_on_open
        self.baud = baud
        self._rx = SerialLine(baud) if baud else None
        self._tx = SerialLine(baud) if baud else None
        self._generation = 0  # bumps on every plug/unplug so delayed bytes of an old port vanish
        self._tmpdir: str | None = None
        if path is None:
            remove_stale_link_folders()
            self._tmpdir = tempfile.mkdtemp(prefix=f"{LINK_FOLDER_PREFIX}{os.getpid()}-")
            path = Path(self._tmpdir) / "ttyGRIPPER"
        self.path = Path(path)
        #: On a VirtualClock: the bytes between host and board (both sides count on it).
        self.wire: Wire | None = None
        if isinstance(self.clock, VirtualClock):
            self.wire = self.clock.wire(f"gripper serial link {self.path}")
        self._delayed: set[asyncio.Task[None]] = set()
        self._master: int | None = None
        self._task: asyncio.Task[None] | None = None
        self._replug: asyncio.Task[None] | None = None
        self._out = bytearray()
        self.plugged = False
        self.unplugs = 0

    @property
    def url(self) -> str:
        """What to give the driver as its port."""
        return str(self.path)

    async def start(self) -> PtyLink:
        """Create the pty and start watching for the host."""
        self._plug()
        return self

    def _plug(self) -> None:
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        name = os.ttyname(slave)
        os.close(slave)  # nobody holds the slave: reads on the master report EIO until a host opens
        flags = fcntl.fcntl(master, fcntl.F_GETFL)
        fcntl.fcntl(master, fcntl.F_SETFL, flags | os.O_NONBLOCK)
        self._master = master
        self._generation += 1
        tmp = self.path.with_name(self.path.name + ".new")
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        tmp.symlink_to(name)
        tmp.replace(self.path)
        self.plugged = True
        self._task = asyncio.get_running_loop().create_task(self._watch(), name="gripper-pty-link")

    async def _watch(self) -> None:
        master = self._master
        assert master is not None
        loop = asyncio.get_running_loop()
        while True:
            # Wait for a host: EIO means the slave is not open.
            while True:
                try:
                    first = os.read(master, 4096)
                    break
                except BlockingIOError:
                    first = b""
                    break
                except OSError as e:
                    if e.errno != errno.EIO:
                        raise
                await asyncio.sleep(OPEN_POLL_S)
            if self.wire is not None:
                self.wire.taken(1)  # the host's open (DTR), which the driver counted as sent
            self.firmware.attach(self._write, cause=m.ResetCause.EXTERNAL, reset=self.reset_on_open)
            if first:
                self._receive(first)
            closed: asyncio.Future[None] = loop.create_future()

            def readable(fut: asyncio.Future[None] = closed) -> None:
                try:
                    data = os.read(master, 4096)
                except BlockingIOError:
                    return
                except OSError:
                    data = b""
                if not data:
                    if not fut.done():
                        fut.set_result(None)
                    return
                self._receive(data)

            loop.add_reader(master, readable)
            try:
                await closed
            finally:
                loop.remove_reader(master)
                self._lose_output()
                self.firmware.detach()

    def _receive(self, data: bytes) -> None:
        """Bytes from the host reach the firmware once the line has carried them."""
        if self.wire is not None:
            self.wire.taken(len(data))
        if self._rx is None:
            self.firmware.feed(data)
            return
        delay = self._rx.delay_s(len(data), self.clock.now())
        self._later(delay, self._generation, data, True)

    def _later(self, delay_s: float, generation: int, data: bytes, to_firmware: bool) -> None:
        """Deliver ``data`` after the line's transmission time (on the firmware's clock)."""
        if not isinstance(self.clock, VirtualClock):
            loop = asyncio.get_running_loop()
            loop.call_later(delay_s, self._deliver, generation, data, to_firmware)
            return
        clock = self.clock

        async def deliver() -> None:
            await clock.sleep(delay_s)
            self._delayed.discard(task)
            self._deliver(generation, data, to_firmware)

        task = asyncio.get_running_loop().create_task(deliver(), name="gripper-pty-line")
        self._delayed.add(task)

    def _queue_out(self, data: bytes) -> None:
        if self.wire is not None:
            self.wire.sent(len(data))
        self._out += data
        self._flush()

    def _lose_output(self) -> None:
        """The host went away: bytes not yet read are lost, not on their way."""
        self._out.clear()
        if self.wire is not None:
            self.wire.clear()

    def _deliver(self, generation: int, data: bytes, to_firmware: bool) -> None:
        if generation != self._generation or self._master is None:
            return  # the port was unplugged meanwhile
        if to_firmware:
            if self.firmware.connected:
                self.firmware.feed(data)
            return
        self._queue_out(data)

    def _write(self, data: bytes) -> None:
        if self._master is None:
            return
        if self._tx is not None:
            delay = self._tx.delay_s(len(data), self.clock.now())
            self._later(delay, self._generation, data, False)
            return
        self._queue_out(data)

    def _flush(self) -> None:
        master = self._master
        if master is None:
            return
        loop = asyncio.get_running_loop()
        try:
            n = os.write(master, self._out)
            del self._out[:n]
        except BlockingIOError:
            pass
        except OSError:
            self._lose_output()  # host gone; the watcher notices
            return
        if self._out:
            loop.add_writer(master, self._writable)

    def _writable(self) -> None:
        master = self._master
        if master is not None:
            asyncio.get_running_loop().remove_writer(master)
        self._flush()

    async def unplug(self, replug_after_s: float | None = None) -> None:
        """The device vanishes (USB cable pulled); with ``replug_after_s`` it comes back."""
        await self._unplug_now()
        self.unplugs += 1
        if replug_after_s is not None:
            self._replug = asyncio.get_running_loop().create_task(
                self._replug_later(replug_after_s), name="gripper-pty-replug"
            )

    async def _replug_later(self, delay_s: float) -> None:
        await self.clock.sleep(delay_s)
        self._plug()

    async def _unplug_now(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        self.firmware.detach()
        await self.firmware.wait_idle()
        for task in self._delayed:
            task.cancel()
        self._delayed.clear()
        self._generation += 1
        self._lose_output()
        if self._master is not None:
            loop = asyncio.get_running_loop()
            loop.remove_writer(self._master)
            loop.remove_reader(self._master)
            os.close(self._master)
            self._master = None
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        self.plugged = False

    async def close(self) -> None:
        """Remove the device for good and every task of it."""
        if self._replug is not None:
            self._replug.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._replug
            self._replug = None
        await self._unplug_now()
        if self.wire is not None and isinstance(self.clock, VirtualClock):
            self.clock.drop_wire(self.wire)
        if self._tmpdir is not None:
            with contextlib.suppress(OSError):
                os.rmdir(self._tmpdir)


class TcpLink:
    """Serves a ``GripperFirmware`` on ``socket://127.0.0.1:PORT`` (one host at a time)."""

    def __init__(
        self, firmware: GripperFirmware, *, host: str = "127.0.0.1", port: int = 0
    ) -> None:
        self.firmware = firmware
        self._host, self._port = host, port
        self._server: asyncio.Server | None = None
        self._client: asyncio.StreamWriter | None = None
        self._handlers: set[asyncio.Task[None]] = set()

    @property
    def url(self) -> str:
        """``socket://HOST:PORT`` for the driver."""
        return f"socket://{self._host}:{self._port}"

    async def start(self) -> TcpLink:
        """Listen for the host."""
        self._server = await asyncio.start_server(self._serve, self._host, self._port)
        self._port = self._server.sockets[0].getsockname()[1]
        return self

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        if task is not None:
            self._handlers.add(task)
        if self._client is not None:
            writer.close()
            return
        self._client = writer
        self.firmware.attach(writer.write, cause=m.ResetCause.EXTERNAL)
        try:
            while data := await reader.read(4096):
                self.firmware.feed(data)
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            self.firmware.detach()
            self._client = None
            writer.close()
            if task is not None:
                self._handlers.discard(task)

    async def unplug(self) -> None:
        """Drop the host's connection (the device vanishing)."""
        if self._client is not None:
            self._client.close()
        self.firmware.detach()
        await self.firmware.wait_idle()

    async def close(self) -> None:
        """Stop listening and drop the host."""
        await self.unplug()
        if self._server is not None:
            self._server.close()
            for t in list(self._handlers):
                t.cancel()
            await asyncio.gather(*self._handlers, return_exceptions=True)
            await self._server.wait_closed()
            self._server = None
        await self.firmware.wait_idle()


async def start_emulated_gripper(
    world: GripperWorld,
    *,
    timing: FirmwareTiming | None = None,
    path: str | Path | None = None,
    seed: int = 0,
    reset_on_open: bool = True,
    baud: int | None = None,
) -> PtyLink:
    """A firmware emulator on a new pty; give ``link.url`` to the driver, ``await link.close()``
    at the end. The composition root resolves a ``sim://NAME`` gripper port with this. ``baud``
    models the UART's transmission time (None: a pty's memory speed)."""
    firmware = GripperFirmware(world, timing=timing, seed=seed)
    link = PtyLink(firmware, path=path, reset_on_open=reset_on_open, baud=baud)
    return await link.start()


@contextlib.asynccontextmanager
async def emulated_serial_gripper(
    world: GripperWorld,
    *,
    gripper: GripperConfig,
    motion: MotionConfig,
    device: str = "gripper1",
    boot_s: float = 0.05,
    baud: int | None = None,
) -> AsyncIterator[SerialGripper]:
    """The real driver connected to a firmware emulator on a pty, both from the robot config: how
    the composition root serves a ``sim://`` gripper port. Closes both on exit."""
    from harvestbot.drivers.gripper import GripperTimeouts, SerialGripper

    timing = FirmwareTiming.from_config(gripper, motion, boot_s=boot_s)
    link = await start_emulated_gripper(world, timing=timing, baud=baud)
    driver = SerialGripper(
        link.url,
        device=device,
        config=gripper,
        timeouts=GripperTimeouts.from_config(gripper, motion),
    )
    try:
        await driver.open()
        yield driver
    finally:
        await driver.close()
        await link.close()
