"""A minimal MCAP reader written from the format's specification (mcap.dev/spec), independent of
the recorder and of the ``mcap`` library's writer: it walks the records of the data section,
opens chunks (zstd, lz4 or none) and stops at the first incomplete record, which is how a file
cut by ``kill -9`` must be read. Protobuf messages are decoded with the schema the file carries
(a FileDescriptorSet), not with the package the writer used."""

from __future__ import annotations

import io
import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lz4.frame
import zstandard
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6


@dataclass
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Channel:
    id: int
    schema_id: int
    topic: str
    encoding: str


@dataclass
class Message:
    channel_id: int
    log_time: int
    data: bytes


@dataclass
class McapFile:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    complete_chunks: int = 0
    has_footer: bool = False

    def by_topic(self) -> dict[str, list[Message]]:
        out: dict[str, list[Message]] = {}
        for m in self.messages:
            out.setdefault(self.channels[m.channel_id].topic, []).append(m)
        return out

    def decode(self, message: Message) -> Any:
        """A JSON message as a dict, a protobuf message as a message object."""
        ch = self.channels[message.channel_id]
        if ch.encoding == "json":
            return json.loads(message.data)
        assert ch.encoding == "protobuf", ch.encoding
        return _proto_class(self.schemas[ch.schema_id]).FromString(message.data)


_CLASSES: dict[tuple[str, bytes], Any] = {}


def _proto_class(schema: Schema) -> Any:
    key = (schema.name, schema.data)
    if key not in _CLASSES:
        pool = descriptor_pool.DescriptorPool()
        fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
        for f in fds.file:
            pool.Add(f)
        _CLASSES[key] = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    return _CLASSES[key]


class _Buf:
    def __init__(self, data: bytes) -> None:
        self.b = io.BytesIO(data)

    def take(self, n: int) -> bytes:
        out = self.b.read(n)
        if len(out) != n:
            raise EOFError
        return out

    def u16(self) -> int:
        return int(struct.unpack("<H", self.take(2))[0])

    def u32(self) -> int:
        return int(struct.unpack("<I", self.take(4))[0])

    def u64(self) -> int:
        return int(struct.unpack("<Q", self.take(8))[0])

    def string(self) -> str:
        return self.take(self.u32()).decode()


def _records(data: bytes) -> list[tuple[int, bytes]]:
    """(opcode, content) of every complete record; an incomplete one ends the list."""
    buf, out = _Buf(data), []
    while True:
        try:
            op = buf.take(1)[0]
            out.append((op, buf.take(buf.u64())))
        except EOFError:
            return out


def _apply(f: McapFile, op: int, content: bytes) -> None:
    b = _Buf(content)
    if op == OP_SCHEMA:
        sid, name, enc = b.u16(), b.string(), b.string()
        f.schemas[sid] = Schema(sid, name, enc, b.take(b.u32()))
    elif op == OP_CHANNEL:
        cid, sid, topic, enc = b.u16(), b.u16(), b.string(), b.string()
        f.channels[cid] = Channel(cid, sid, topic, enc)
    elif op == OP_MESSAGE:
        cid, _seq, log_time, _pub = b.u16(), b.u32(), b.u64(), b.u64()
        f.messages.append(Message(cid, log_time, content[22:]))


def read(path: str | Path) -> McapFile:
    """Every schema, channel and message of the file's complete records."""
    data = Path(path).read_bytes()
    assert data[:8] == MAGIC, "not an MCAP file"
    f = McapFile()
    for op, content in _records(data[8:]):
        if op == OP_CHUNK:
            b = _Buf(content)
            b.u64(), b.u64()
            size, _crc, compression = b.u64(), b.u32(), b.string()
            raw = b.take(b.u64())
            if compression == "zstd":
                raw = zstandard.ZstdDecompressor().decompress(raw, max_output_size=size)
            elif compression == "lz4":
                raw = lz4.frame.decompress(raw)
            assert len(raw) == size, "chunk size mismatch"
            for inner_op, inner in _records(raw):
                _apply(f, inner_op, inner)
            f.complete_chunks += 1
        elif op == OP_FOOTER:
            f.has_footer = True
        else:
            _apply(f, op, content)
    return f
