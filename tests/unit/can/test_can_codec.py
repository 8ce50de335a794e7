"""Pure frame encode/decode, checked against byte transcripts of CiA 301 / CiA 402 frames and
against canopen's CiA 402 state tables (an independent reading of the spec)."""

from __future__ import annotations

import pytest
from canopen.profiles.p402 import State402
from hypothesis import given
from hypothesis import strategies as st

from harvestbot.drivers.can import codec, od
from harvestbot.drivers.can.codec import Cia402State, Frame, FrameError, NmtCommand, NmtState


def hexbytes(text: str) -> bytes:
    return bytes.fromhex(text)


# --- SDO transcripts (CiA 301 7.2.4.3; the 0x1016 write is a CODESYS master trace) ------------
def test_sdo_write_of_a_consumer_heartbeat_entry_matches_the_trace():
    # 0x602 23 16 10 01 2c 01 7f 00: node 2 watches node 127 with a 300 ms consumer time.
    value = od.consumer_heartbeat_value(127, 300)
    frame = codec.encode_sdo_download(2, 0x1016, 1, codec.pack_value(value, 4, False))
    assert frame == Frame(0x602, hexbytes("231610012c017f00"))
    answer = codec.decode_sdo_response(Frame(0x582, hexbytes("6016100100000000")))
    assert (answer.kind, answer.index, answer.subindex) == (codec.SdoKind.DOWNLOAD, 0x1016, 1)


@pytest.mark.parametrize(
    ("data", "command"),
    [(b"\x01", 0x2F), (b"\x0f\x00", 0x2B), (b"\x01\x02\x03", 0x27), (b"\x01\x02\x03\x04", 0x23)],
)
def test_expedited_download_command_specifiers(data, command):
    frame = codec.encode_sdo_download(1, 0x6040, 0, data)
    assert frame.cob_id == 0x601
    assert frame.data[0] == command
    assert frame.data[1:4] == b"\x40\x60\x00"
    request = codec.decode_sdo_request(frame)
    assert request.kind == codec.SdoKind.DOWNLOAD and request.data == data


def test_upload_request_and_expedited_response():
    assert codec.encode_sdo_upload(1, 0x1000, 0) == Frame(0x601, hexbytes("4000100000000000"))
    answer = codec.decode_sdo_response(Frame(0x581, hexbytes("4300100092010200")))
    assert answer.kind == codec.SdoKind.UPLOAD
    assert codec.unpack_value(answer.data, signed=False) == od.DEVICE_TYPE_402
    two = codec.decode_sdo_response(Frame(0x581, hexbytes("4b41600037020000")))
    assert two.data == b"\x37\x02"  # statusword 0x0237: n = 2 unused bytes


def test_abort_transcript_and_text():
    answer = codec.decode_sdo_response(Frame(0x585, hexbytes("8000200000000206")))
    assert answer.kind == codec.SdoKind.ABORT
    assert answer.abort_code == 0x06020000
    assert "does not exist" in codec.sdo_abort_text(answer.abort_code)
    frame = codec.encode_sdo_abort(codec.SDO_RX_BASE, 5, 0x2000, 0, 0x05040000)
    assert frame == Frame(0x605, hexbytes("8000200000000405"))


def test_segmented_transfers_are_refused_clearly():
    with pytest.raises(FrameError, match="segmented"):
        codec.decode_sdo_response(Frame(0x581, hexbytes("4108100014000000")))
    with pytest.raises(FrameError, match=r"1\.\.4"):
        codec.encode_sdo_download(1, 0x2000, 0, b"12345")


# --- NMT, heartbeat, SYNC, EMCY ----------------------------------------------------------------
def test_nmt_transcripts():
    assert codec.encode_nmt(NmtCommand.START, 0) == Frame(0x000, b"\x01\x00")
    assert codec.encode_nmt(NmtCommand.RESET_NODE, 5) == Frame(0x000, b"\x81\x05")
    assert codec.encode_nmt(NmtCommand.ENTER_PRE_OPERATIONAL, 0).data == b"\x80\x00"
    assert codec.decode_nmt(Frame(0, b"\x82\x07")) == (NmtCommand.RESET_COMMUNICATION, 7)
    with pytest.raises(FrameError, match="unknown NMT"):
        codec.decode_nmt(Frame(0, b"\x03\x07"))


def test_heartbeat_transcripts():
    assert codec.encode_heartbeat(5, NmtState.OPERATIONAL) == Frame(0x705, b"\x05")
    assert codec.decode_heartbeat(Frame(0x705, b"\x00")) == (5, NmtState.BOOT_UP)
    assert codec.decode_heartbeat(Frame(0x77F, b"\x7f")) == (127, NmtState.PRE_OPERATIONAL)
    assert codec.decode_heartbeat(Frame(0x701, b"\x84")) == (1, NmtState.STOPPED)  # toggle bit


def test_sync_and_emcy_transcripts():
    assert codec.encode_sync() == Frame(0x080, b"")
    assert codec.encode_sync(3) == Frame(0x080, b"\x03")
    emcy = codec.decode_emcy(Frame(0x083, hexbytes("1186210000000000")))
    assert (emcy.node_id, emcy.error_code, emcy.error_register) == (3, 0x8611, 0x21)
    assert "following error" in codec.emcy_text(emcy.error_code)
    assert codec.encode_emcy(emcy) == Frame(0x083, hexbytes("1186210000000000"))


# --- CiA 402 statusword against canopen's table ------------------------------------------------
_NAMES = {s: s.name.replace("_", " ") for s in Cia402State}


def test_statusword_decoding_agrees_with_canopen_for_every_word():
    for word in range(0, 1 << 16, 7):  # every 7th word: all bit patterns of bits 0-6 many times
        theirs = [name for name, (mask, value) in State402.SW_MASK.items() if word & mask == value]
        try:
            ours = _NAMES[codec.state_of(word)]
        except FrameError:
            ours = None
        assert [ours] == theirs if theirs else ours is None, hex(word)


def test_state_bits_decode_to_their_state():
    for state, bits in codec.STATE_BITS.items():
        assert codec.state_of(bits | codec.Sw.REMOTE | codec.Sw.TARGET_REACHED) == state


def test_controlword_commands_match_canopen():
    commands = State402.CW_CODE_COMMANDS
    assert commands[codec.CW_SHUTDOWN] == "READY TO SWITCH ON"
    assert commands[codec.CW_SWITCH_ON] == "SWITCHED ON"
    assert commands[codec.CW_ENABLE_OPERATION] == "OPERATION ENABLED"
    assert commands[codec.CW_QUICK_STOP] == "QUICK STOP ACTIVE"
    assert commands[codec.CW_FAULT_RESET] == "SWITCH ON DISABLED"
    assert commands[codec.CW_DISABLE_VOLTAGE] == "DISABLE VOLTAGE"


# --- PDOs --------------------------------------------------------------------------------------
def test_pdo_layouts_and_mapping_values():
    assert od.STATUSWORD.mapping == 0x60410010
    assert od.POSITION_ACTUAL.mapping == 0x60640020
    assert od.MODES_DISPLAY.mapping == 0x60610008
    writes = od.pdo_mapping_writes(3)
    assert writes[0] == (0x1400, 1, (0x203 | 0x80000000).to_bytes(4, "little"))
    assert writes[1] == (0x1600, 0, b"\x00")
    assert (0x1A00, 1, (0x60410010).to_bytes(4, "little")) in writes
    assert (0x1800, 2, b"\x01") in writes  # TPDO1 on every SYNC
    assert writes[-1] == (0x1801, 1, (0x283).to_bytes(4, "little"))  # TPDO2 valid again


def test_tpdo_and_rpdo_round_trip():
    frame = Frame(
        0x181,
        codec.pack_value(0x1237, 2, False) + b"\x01" + (-1500).to_bytes(4, "little", signed=True),
    )
    assert codec.decode_tpdo1(frame) == (0x1237, 1, -1500)
    assert codec.decode_rpdo1(codec.encode_rpdo1(4, 0x3F, 1)) == (0x3F, 1)
    assert codec.encode_rpdo1(4, 0x3F, 6) == Frame(0x204, b"\x3f\x00\x06")
    with pytest.raises(FrameError, match="7 bytes"):
        codec.decode_tpdo1(Frame(0x181, b"\x00\x00"))


@given(
    node=st.integers(1, 127),
    index=st.integers(0, 0xFFFF),
    sub=st.integers(0, 255),
    data=st.binary(min_size=1, max_size=4),
)
def test_sdo_download_round_trips(node, index, sub, data):
    request = codec.decode_sdo_request(codec.encode_sdo_download(node, index, sub, data))
    assert (request.index, request.subindex, request.data) == (index, sub, data)
    answer = codec.decode_sdo_response(codec.encode_sdo_upload_response(node, index, sub, data))
    assert answer.data == data


def test_bad_frames_are_refused():
    with pytest.raises(FrameError, match="11-bit"):
        Frame(0x800, b"")
    with pytest.raises(FrameError, match=r"1\.\.127"):
        codec.encode_heartbeat(0, NmtState.OPERATIONAL)
    with pytest.raises(FrameError, match="fit"):
        codec.pack_value(70000, 2, False)
