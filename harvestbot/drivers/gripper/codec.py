"""The gripper wire framing (docs/protocols/gripper.md), pure: no IO, no asyncio.

A frame on the wire is ``0x00 COBS(SEQ TYPE PAYLOAD CRC16) 0x00``:

- ``SEQ``: one byte; a request's sequence number, echoed by its reply; events carry the
  firmware's own event counter;
- ``TYPE``: one byte (request, reply = request | 0x80, error, event);
- ``PAYLOAD``: 0..MAX_PAYLOAD bytes, little-endian fields (see ``messages``);
- ``CRC16``: CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection) over SEQ..PAYLOAD,
  big-endian;
- COBS (consistent overhead byte stuffing) removes every 0x00 from the body, so 0x00 delimits
  frames and a receiver resynchronises at the next delimiter after any corruption. Senders
  also put a delimiter *before* each frame, so line noise between frames (a bootloader's output,
  a glitch) spoils only itself, never the next frame; empty frames are ignored.
"""

from __future__ import annotations

import binascii
from collections.abc import Iterator
from dataclasses import dataclass

#: Frame delimiter on the wire.
DELIMITER = 0x00
#: Largest payload either side sends (the Arduino's receive buffer is 64 bytes).
MAX_PAYLOAD = 48
#: SEQ + TYPE + CRC.
HEADER_AND_CRC = 4
#: Longest COBS-encoded frame, delimiter excluded.
MAX_ENCODED = HEADER_AND_CRC + MAX_PAYLOAD + 1 + (HEADER_AND_CRC + MAX_PAYLOAD) // 254


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (check value of b"123456789" is 0x29B1)."""
    return binascii.crc_hqx(data, 0xFFFF)


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data``: the result holds no 0x00 byte and is at most len/254 + 1 longer."""
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Invert :func:`cobs_encode`; ValueError for a malformed encoding."""
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise ValueError("COBS data contains a zero byte")
        end = i + code
        if end > n:
            raise ValueError("COBS block runs past the end of the frame")
        block = data[i + 1 : end]
        if 0 in block:
            raise ValueError("COBS data contains a zero byte")
        out += block
        i = end
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)


@dataclass(frozen=True, slots=True)
class Frame:
    """One decoded frame: sequence number, type and payload."""

    seq: int
    type: int
    payload: bytes = b""


def encode_frame(frame: Frame) -> bytes:
    """The bytes on the wire for ``frame``: leading delimiter, COBS body, trailing delimiter."""
    if not 0 <= frame.seq <= 255 or not 0 <= frame.type <= 255:
        raise ValueError(f"seq and type must be bytes, got {frame.seq}, {frame.type}")
    if len(frame.payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(frame.payload)} bytes exceeds {MAX_PAYLOAD}")
    body = bytes((frame.seq, frame.type)) + frame.payload
    body += crc16(body).to_bytes(2, "big")
    return bytes((DELIMITER,)) + cobs_encode(body) + bytes((DELIMITER,))


class FrameError(ValueError):
    """A frame that cannot be accepted (bad COBS, too short or long, CRC mismatch)."""


def decode_frame(encoded: bytes) -> Frame:
    """Decode one frame without its delimiter; FrameError when it is corrupt."""
    if len(encoded) > MAX_ENCODED:
        raise FrameError(f"frame of {len(encoded)} bytes is longer than {MAX_ENCODED}")
    try:
        body = cobs_decode(encoded)
    except ValueError as e:
        raise FrameError(str(e)) from None
    if len(body) < HEADER_AND_CRC:
        raise FrameError(f"frame of {len(body)} bytes is shorter than {HEADER_AND_CRC}")
    expected = crc16(body[:-2])
    got = int.from_bytes(body[-2:], "big")
    if got != expected:
        raise FrameError(f"CRC mismatch: frame says {got:#06x}, computed {expected:#06x}")
    return Frame(body[0], body[1], body[2:-2])


@dataclass(slots=True)
class DecoderStats:
    """What a FrameDecoder has seen."""

    frames: int = 0
    corrupt: int = 0
    bytes_in: int = 0
    last_error: str | None = None


class FrameDecoder:
    """Splits a byte stream into frames at each delimiter; corrupt frames are counted and dropped.

    Bytes before the first delimiter after start-up are treated like any other frame: if they do
    not decode (bootloader noise, a frame cut by a reset) they count as one corrupt frame.
    Overlong runs without a delimiter are discarded as they grow, so memory stays bounded.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._overflow = False
        self.stats = DecoderStats()

    def reset(self) -> None:
        """Forget a partial frame (after the port was reopened)."""
        self._buf.clear()
        self._overflow = False

    def feed(self, data: bytes) -> Iterator[Frame]:
        """Frames completed by ``data``, in order."""
        self.stats.bytes_in += len(data)
        start = 0
        while True:
            end = data.find(DELIMITER, start)
            if end < 0:
                self._append(data[start:])
                return
            self._append(data[start:end])
            chunk, overflow = bytes(self._buf), self._overflow
            self._buf.clear()
            self._overflow = False
            start = end + 1
            if not chunk and not overflow:
                continue  # empty frame: consecutive delimiters are allowed as padding
            if overflow:
                self._corrupt(f"no delimiter within {MAX_ENCODED} bytes")
                continue
            try:
                frame = decode_frame(chunk)
            except FrameError as e:
                self._corrupt(str(e))
                continue
            self.stats.frames += 1
            yield frame

    def _append(self, data: bytes) -> None:
        if self._overflow:
            return
        self._buf += data
        if len(self._buf) > MAX_ENCODED:
            self._buf.clear()
            self._overflow = True

    def _corrupt(self, reason: str) -> None:
        self.stats.corrupt += 1
        self.stats.last_error = reason
