"""The gripper framing: CRC, COBS, frames, the stream decoder, and the spec's byte examples."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from harvestbot.drivers.gripper import messages as m
from harvestbot.drivers.gripper.codec import (
    MAX_ENCODED,
    MAX_PAYLOAD,
    Frame,
    FrameDecoder,
    FrameError,
    cobs_decode,
    cobs_encode,
    crc16,
    decode_frame,
    encode_frame,
)

DOC = Path(__file__).resolve().parents[3] / "docs" / "protocols" / "gripper.md"

frames = st.builds(
    Frame,
    st.integers(0, 255),
    st.integers(0, 255),
    st.binary(max_size=MAX_PAYLOAD),
)


def test_crc_check_value():
    # CRC-16/CCITT-FALSE check value from the CRC catalogue.
    assert crc16(b"123456789") == 0x29B1


def test_cobs_known_vectors():
    # Vectors from Cheshire & Baker's COBS paper / the Wikipedia table.
    assert cobs_encode(b"\x00") == b"\x01\x01"
    assert cobs_encode(b"\x00\x00") == b"\x01\x01\x01"
    assert cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert cobs_encode(b"\x11\x00\x00\x00") == b"\x02\x11\x01\x01\x01"
    assert cobs_encode(bytes(range(1, 255))) == b"\xff" + bytes(range(1, 255)) + b"\x01"


@given(st.binary(max_size=700))
def test_cobs_round_trip_has_no_zero(data):
    enc = cobs_encode(data)
    assert 0 not in enc
    assert cobs_decode(enc) == data


@given(frames)
def test_frame_round_trip(frame):
    wire = encode_frame(frame)
    assert wire[0] == 0 and wire[-1] == 0
    assert 0 not in wire[1:-1]
    assert len(wire) - 2 <= MAX_ENCODED
    assert decode_frame(wire[1:-1]) == frame


def test_encode_rejects_a_long_payload():
    with pytest.raises(ValueError, match="exceeds"):
        encode_frame(Frame(1, 1, bytes(MAX_PAYLOAD + 1)))


@given(frames, st.integers(0, 1000), st.integers(0, 7))
def test_any_single_bit_flip_is_detected(frame, pos, bit):
    wire = bytearray(encode_frame(frame)[1:-1])
    i = pos % len(wire)
    wire[i] ^= 1 << bit
    dec = FrameDecoder()
    got = list(dec.feed(b"\x00" + bytes(wire) + b"\x00"))
    # A flip may turn a byte into 0x00 and split the frame; every piece must still be rejected
    # or, at worst, be something other than the original frame (CRC-16 catches all 1-bit errors).
    assert frame not in got
    assert got == []
    assert dec.stats.corrupt >= 1


@given(st.lists(st.tuples(frames, st.binary(max_size=40)), max_size=12))
def test_decoder_recovers_every_frame_between_garbage(items):
    dec = FrameDecoder()
    stream = b"".join(b + encode_frame(f) for f, b in items)
    out = []
    # Feed in awkward chunks to exercise partial frames.
    for i in range(0, len(stream), 7):
        out += list(dec.feed(stream[i : i + 7]))
    sent = [f for f, _ in items]
    # Garbage can at most add frames that pass the CRC by chance (1 in 65536); none are lost.
    it = iter(out)
    assert all(any(f == g for g in it) for f in sent)


def test_decoder_counts_corrupt_frames_and_bounds_memory():
    dec = FrameDecoder()
    good = encode_frame(Frame(3, 0x85, b"\x01\x02"))
    bad = bytearray(good)
    bad[3] ^= 0x10
    assert list(dec.feed(bytes(bad) + good)) == [Frame(3, 0x85, b"\x01\x02")]
    assert dec.stats.corrupt == 1
    assert "CRC" in (dec.stats.last_error or "")
    # A run of noise with no delimiter is discarded as it grows, then counted once.
    assert list(dec.feed(b"\x55" * 10_000)) == []
    assert len(dec._buf) <= MAX_ENCODED
    assert list(dec.feed(good)) == [Frame(3, 0x85, b"\x01\x02")]
    assert dec.stats.corrupt == 2


def test_short_frame_is_rejected():
    with pytest.raises(FrameError, match="shorter"):
        decode_frame(cobs_encode(b"\x01\x02"))


def _doc_examples():
    text = DOC.read_text()
    section = text.split("## Byte-level examples", 1)[1]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and re.fullmatch(r"[0-9A-F]{4}", cells[2]):
            rows.append(
                (cells[0], bytes.fromhex(cells[1]), int(cells[2], 16), bytes.fromhex(cells[3]))
            )
    return rows


def test_the_spec_has_examples():
    assert len(_doc_examples()) >= 12


@pytest.mark.parametrize(("name", "body", "crc", "wire"), _doc_examples())
def test_spec_byte_examples(name, body, crc, wire):
    assert crc16(body) == crc, name
    frame = Frame(body[0], body[1], body[2:])
    assert encode_frame(frame) == wire, name
    assert list(FrameDecoder().feed(wire)) == [frame]


def test_spec_examples_mean_what_they_say():
    ex = {name.split(",")[0].split(":")[0]: body for name, body, _, _ in _doc_examples()}
    ir = m.unpack_ir(ex["READ_IR reply"][2:])
    assert ir == m.IrSample(1_000_000, (7.5, 12.0, None))
    assert m.unpack_u16(ex["READ_SUNLIGHT reply"][2:], "x") == 120
    assert m.unpack_punnet(ex["READ_PUNNET reply"][2:]) == m.PunnetSample(True, (84.0, 86.5))
    assert m.unpack_error(ex["ERROR reply to READ_SUNLIGHT"][2:]) == (
        m.MsgType.READ_SUNLIGHT,
        m.ErrorCode.MOUTH_CLOSED,
    )
    boot = m.unpack_boot(ex["BOOT banner"][2:])
    assert boot.reset_cause is m.ResetCause.EXTERNAL
    assert boot.firmware == "grip 2.1"
