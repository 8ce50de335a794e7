"""The recorder: one MCAP file written by one thread from a bounded queue.

The control loop only appends to a deque (``put_proto``/``put_json`` never block, and never wake
the writer: a ``queue.Queue`` signals its consumer on every put, and that hand-over of the GIL cost
the loop about a millisecond per message); the writer thread polls every ``POLL_S``. When the
queue holds ``MAX_QUEUE`` messages, or already ``MAX_PENDING_FRAMES`` camera frames, the message
is dropped and counted instead of the loop waiting. The writer thread encodes, serialises and
writes.

Crash safety: the thread closes a chunk and flushes it to the operating system every
``CHUNK_BYTES`` of messages or ``FLUSH_S`` seconds of wall time, whichever comes first. A process
killed with ``kill -9`` leaves a file without its summary section; a streaming reader
(``mcap.stream_reader.StreamReader``) reads it up to the last complete chunk, losing at most the
messages of the last ``FLUSH_S`` seconds.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import mcap.writer
import msgspec
import zstandard
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from harvestbot.core.errors import ConfigurationError

#: Uncompressed bytes after which a chunk is closed and flushed (a colour and depth frame of the
#: default 640x480 camera are about 0.9 MB: roughly one perceived frame per chunk).
CHUNK_BYTES = 1 << 20
#: Wall-clock seconds after which a non-empty chunk is closed and flushed anyway.
FLUSH_S = 0.5
#: Queue bound (messages) and the most camera frames waiting at once (each ~1 MB).
MAX_QUEUE = 20_000
MAX_PENDING_FRAMES = 8
#: How long the writer sleeps when it finds the queue empty (wall s). Each wake-up takes the GIL
#: from the busy control loop: at 10 ms the writer thread used 1.55 CPU s for a tunnel, at 50 ms
#: 1.15 s (the messages then go in batches; the chunks are still flushed every ``FLUSH_S``).
POLL_S = 0.05
PROFILE = "harvestbot"

_LOG = logging.getLogger("harvestbot.recording")
# msgspec encodes a small dict in about a tenth of json.dumps's time: the writer thread holds the
# GIL for less of the control loop's time.
_JSON = msgspec.json.Encoder(enc_hook=str)
#: zstd level of the chunks. mcap's Writer compresses each chunk with ``zstandard.compress``, at
#: zstd's default level 3, and has no option for it: a chunk of one colour and depth frame took
#: 17 ms at level 3 and 2.5 ms at level 1 for 2 % more bytes (this thread's biggest cost).
ZSTD_LEVEL = 1


class _ChunkCompressor:
    """What mcap's writer module calls ``zstandard`` (it only calls ``compress``): a fresh
    compressor at ``ZSTD_LEVEL`` per chunk (a compressor must not be shared between threads)."""

    @staticmethod
    def compress(data: bytes) -> bytes:
        return zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress(data)


mcap.writer.zstandard = _ChunkCompressor  # type: ignore[attr-defined]


@dataclass(frozen=True, slots=True)
class _Item:
    topic: str
    time_s: float
    build: Callable[..., Any] | None  # protobuf builder (None: ``args[0]`` is a JSON dict)
    args: tuple[Any, ...]
    frame: bool


@dataclass(frozen=True, slots=True)
class RecordingStats:
    """What a recording holds and lost."""

    path: str
    messages: dict[str, int]
    dropped: dict[str, int]
    errors: int
    bytes: int
    chunks: int
    writer_cpu_s: float

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "path": self.path,
            "messages": dict(sorted(self.messages.items())),
            "total_messages": sum(self.messages.values()),
            "dropped": dict(sorted(self.dropped.items())),
            "errors": self.errors,
            "bytes": self.bytes,
            "chunks": self.chunks,
            "writer_cpu_s": round(self.writer_cpu_s, 2),
        }


class Recorder:
    """An MCAP file being written (see the module docstring). Thread-safe producers."""

    def __init__(
        self,
        path: str | Path,
        *,
        chunk_bytes: int = CHUNK_BYTES,
        flush_s: float = FLUSH_S,
        max_queue: int = MAX_QUEUE,
        max_pending_frames: int = MAX_PENDING_FRAMES,
    ) -> None:
        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise ConfigurationError(
                f"folder {str(self.path.parent)!r} does not exist", key="--record"
            )
        if self.path.exists() and not self.path.is_file():
            raise ConfigurationError("not a regular file (expected an MCAP file)", key="--record")
        try:
            self._file: BinaryIO = open(self.path, "wb")  # noqa: SIM115 (closed by close())
        except OSError as e:
            raise ConfigurationError(f"cannot write: {e}", key="--record") from None
        # Chunks are closed by this class (size or time), never by the library's own size rule.
        self._writer = Writer(self._file, chunk_size=1 << 40, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="harvestbot")
        self._chunk_bytes = chunk_bytes
        self._flush_s = flush_s
        self._max_frames = max_pending_frames
        self._items: deque[_Item] = deque()
        self._max_queue = max_queue
        self._stopping = False
        self._lock = threading.Lock()
        self._pending_frames = 0
        self._dropped: Counter[str] = Counter()
        self._messages: Counter[str] = Counter()
        self._errors = 0
        self._chunks = 0
        self._cpu_s = 0.0
        self._channels: dict[str, int] = {}
        self._last_ns: dict[str, int] = {}
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()

    # Producers (any thread) ---------------------------------------------------------------------

    def put_proto(
        self,
        topic: str,
        time_s: float,
        build: Callable[..., Any],
        *args: Any,
        frame: bool = False,
    ) -> bool:
        """Queue ``build(*args)`` (a Foxglove protobuf message, built on the writer thread) at
        ``time_s`` on the robot's clock. ``frame`` marks a camera frame (bounded separately).
        False when it was dropped."""
        return self._put(_Item(topic, time_s, build, args, frame))

    def put_json(self, topic: str, time_s: float, data: dict[str, Any]) -> bool:
        """Queue a JSON message (``data`` must not change afterwards). False when dropped."""
        return self._put(_Item(topic, time_s, None, (data,), False))

    def _put(self, item: _Item) -> bool:
        if self._closed:
            return False
        if len(self._items) >= self._max_queue:
            with self._lock:
                self._dropped[item.topic] += 1
            return False
        if item.frame:
            with self._lock:
                if self._pending_frames >= self._max_frames:
                    self._dropped[item.topic] += 1
                    return False
                self._pending_frames += 1
        self._items.append(item)  # atomic; the writer finds it within POLL_S
        return True

    # The writer thread --------------------------------------------------------------------------

    def _run(self) -> None:
        pending = 0
        last_flush = time.monotonic()
        items = self._items
        while True:
            if items:
                pending += self._write(items.popleft())
            elif self._stopping:
                self._cpu_s = time.thread_time()
                break
            else:
                time.sleep(POLL_S)
            now = time.monotonic()
            if pending and (pending >= self._chunk_bytes or now - last_flush >= self._flush_s):
                self._flush()
                pending, last_flush = 0, now
            elif not pending:
                last_flush = now

    def _flush(self) -> None:
        self._writer.flush()  # closes the chunk, writes it and flushes the stream
        self._chunks += 1

    def _write(self, item: _Item) -> int:
        try:
            if item.build is None:
                data = _JSON.encode(item.args[0])
                channel = self._channel_json(item.topic)
            else:
                message = item.build(item.time_s, *item.args)
                data = message.SerializeToString()
                channel = self._channel_proto(item.topic, type(message))
        except Exception:
            _LOG.exception("recording: could not encode a message on %s", item.topic)
            self._errors += 1
            return 0
        finally:
            if item.frame:
                with self._lock:
                    self._pending_frames -= 1
        # One channel, one source: times only go forwards (two arms' reports may interleave).
        ns = max(round(item.time_s * 1e9), self._last_ns.get(item.topic, 0))
        self._last_ns[item.topic] = ns
        self._writer.add_message(channel, log_time=ns, data=data, publish_time=ns)
        self._messages[item.topic] += 1
        return len(data)

    def _channel_proto(self, topic: str, message_class: type) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            schema = register_schema(self._writer, message_class)
            channel = self._writer.register_channel(topic, MessageEncoding.Protobuf, schema)
            self._channels[topic] = channel
        return channel

    def _channel_json(self, topic: str) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            schema = {"title": topic, "type": "object"}
            sid = self._writer.register_schema(
                f"harvestbot{topic.replace('/', '.')}",
                SchemaEncoding.JSONSchema,
                json.dumps(schema).encode(),
            )
            channel = self._writer.register_channel(topic, MessageEncoding.JSON, sid)
            self._channels[topic] = channel
        return channel

    # Closing ------------------------------------------------------------------------------------

    def stats(self) -> RecordingStats:
        """Counts so far (exact after ``close``)."""
        with self._lock:
            dropped = dict(self._dropped)
        size = self.path.stat().st_size if self.path.exists() else 0
        return RecordingStats(
            str(self.path),
            dict(self._messages),
            dropped,
            self._errors,
            size,
            self._chunks,
            self._cpu_s,
        )

    def close(self) -> RecordingStats:
        """Write everything queued, the summary and the index; close the file."""
        with self._lock:
            if self._closed:
                return self.stats()
            self._closed = True
        self._stopping = True  # the thread writes what is queued, then ends
        self._thread.join()
        with self._lock:
            dropped = dict(self._dropped)
        self._writer.add_metadata(
            "harvestbot.recording",
            {
                "dropped": json.dumps(dropped, sort_keys=True),
                "errors": str(self._errors),
            },
        )
        self._writer.finish()
        self._file.close()
        stats = self.stats()
        if dropped:
            _LOG.warning(
                "recording %s: %d message(s) dropped (%s)",
                self.path,
                sum(dropped.values()),
                ", ".join(f"{k} {v}" for k, v in sorted(dropped.items())),
            )
        return stats
