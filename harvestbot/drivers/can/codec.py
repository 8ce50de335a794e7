"""Pure encode/decode of the CANopen frames we use (CiA 301 and CiA 402). No IO here.

A frame is a ``Frame(cob_id, data)``; the network module converts it to and from
``can.Message``. COB-IDs follow the CiA 301 predefined connection set: function code in the top
four bits of the 11-bit identifier, node id in the low seven.

Every decoder raises ``FrameError`` for a frame it cannot accept, naming what was wrong.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

# --- COB-ID function codes (CiA 301 predefined connection set) -----------------------------------
NMT_COB_ID = 0x000
SYNC_COB_ID = 0x080
EMCY_BASE = 0x080
TPDO1_BASE = 0x180
RPDO1_BASE = 0x200
TPDO2_BASE = 0x280
RPDO2_BASE = 0x300
SDO_TX_BASE = 0x580  # server -> client (drive answers)
SDO_RX_BASE = 0x600  # client -> server (our requests)
HEARTBEAT_BASE = 0x700

FUNCTION_MASK = 0x780
NODE_MASK = 0x07F


class FrameError(ValueError):
    """A frame that does not decode as the protocol requires."""


@dataclass(frozen=True, slots=True)
class Frame:
    """One CAN data frame: an 11-bit identifier and 0-8 data bytes."""

    cob_id: int
    data: bytes

    def __post_init__(self) -> None:
        if not 0 <= self.cob_id <= 0x7FF:
            raise FrameError(f"COB-ID 0x{self.cob_id:X} is not an 11-bit identifier")
        if len(self.data) > 8:
            raise FrameError(f"a classic CAN frame carries at most 8 bytes, got {len(self.data)}")

    @property
    def function(self) -> int:
        """The function code part of the COB-ID (e.g. 0x580 for an SDO response)."""
        return self.cob_id & FUNCTION_MASK

    @property
    def node_id(self) -> int:
        """The node-id part of the COB-ID."""
        return self.cob_id & NODE_MASK


def cob_id(base: int, node_id: int) -> int:
    """``base + node_id`` after checking the node id is 1..127."""
    _check_node(node_id)
    return base + node_id


def _check_node(node_id: int) -> None:
    if not 1 <= node_id <= 127:
        raise FrameError(f"node id {node_id} is outside 1..127")


# --- NMT -----------------------------------------------------------------------------------------
class NmtCommand(IntEnum):
    """NMT module-control command specifiers (CiA 301 7.2.8.3.1)."""

    START = 0x01
    STOP = 0x02
    ENTER_PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


class NmtState(IntEnum):
    """NMT states as carried in a heartbeat (CiA 301 7.2.8.3.2)."""

    BOOT_UP = 0x00
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


def encode_nmt(command: NmtCommand, node_id: int) -> Frame:
    """NMT module control: COB-ID 0, ``[command, node]``; node 0 addresses every node."""
    if node_id != 0:
        _check_node(node_id)
    return Frame(NMT_COB_ID, bytes([int(command), node_id]))


def decode_nmt(frame: Frame) -> tuple[NmtCommand, int]:
    """``(command, node_id)`` of an NMT module-control frame."""
    if frame.cob_id != NMT_COB_ID or len(frame.data) != 2:
        raise FrameError("an NMT command is COB-ID 0 with two bytes")
    try:
        command = NmtCommand(frame.data[0])
    except ValueError:
        raise FrameError(f"unknown NMT command 0x{frame.data[0]:02X}") from None
    return command, frame.data[1]


def encode_heartbeat(node_id: int, state: NmtState) -> Frame:
    """Heartbeat (or boot-up with BOOT_UP): COB-ID 0x700 + node, one state byte."""
    return Frame(cob_id(HEARTBEAT_BASE, node_id), bytes([int(state)]))


def decode_heartbeat(frame: Frame) -> tuple[int, NmtState]:
    """``(node_id, state)`` of a heartbeat frame (bit 7, the old toggle bit, is ignored)."""
    if frame.function != HEARTBEAT_BASE or len(frame.data) != 1:
        raise FrameError("a heartbeat is COB-ID 0x700+node with one byte")
    try:
        state = NmtState(frame.data[0] & 0x7F)
    except ValueError:
        raise FrameError(f"unknown NMT state 0x{frame.data[0]:02X} in heartbeat") from None
    return frame.node_id, state


# --- SYNC ----------------------------------------------------------------------------------------
def encode_sync(counter: int | None = None) -> Frame:
    """SYNC: COB-ID 0x080, empty, or one counter byte 1..240 when the counter is used."""
    if counter is None:
        return Frame(SYNC_COB_ID, b"")
    if not 1 <= counter <= 240:
        raise FrameError(f"SYNC counter {counter} is outside 1..240")
    return Frame(SYNC_COB_ID, bytes([counter]))


def decode_sync(frame: Frame) -> int | None:
    """The SYNC counter, or None for a SYNC without one."""
    if frame.cob_id != SYNC_COB_ID or len(frame.data) > 1:
        raise FrameError("a SYNC is COB-ID 0x080 with zero or one byte")
    return frame.data[0] if frame.data else None


# --- EMCY ----------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Emergency:
    """One EMCY message: error code (0 = error reset), error register (0x1001), 5 vendor bytes."""

    node_id: int
    error_code: int
    error_register: int
    vendor: bytes = b"\x00" * 5


EMCY_TEXT = {
    0x0000: "error reset / no error",
    0x1000: "generic error",
    0x7121: "motor blocked (stall)",
    0x8130: "controller heartbeat lost",
    0x8611: "following error",
    0xFF10: "end-stop tripped",  # manufacturer-specific area: our drives' limit-switch trip
}


def emcy_text(code: int) -> str:
    """A short text for an EMCY error code (the code itself when unknown)."""
    text = EMCY_TEXT.get(code)
    if text is None:
        text = EMCY_TEXT.get(code & 0xFF00, "error")
    return f"{text} (EMCY 0x{code:04X})"


def encode_emcy(emcy: Emergency) -> Frame:
    """EMCY: COB-ID 0x080 + node, ``<code u16, register u8, 5 vendor bytes>``."""
    if len(emcy.vendor) != 5:
        raise FrameError("the EMCY vendor field is 5 bytes")
    data = struct.pack("<HB", emcy.error_code, emcy.error_register) + emcy.vendor
    return Frame(cob_id(EMCY_BASE, emcy.node_id), data)


def decode_emcy(frame: Frame) -> Emergency:
    """The Emergency carried by an EMCY frame."""
    if frame.function != EMCY_BASE or frame.node_id == 0 or len(frame.data) != 8:
        raise FrameError("an EMCY is COB-ID 0x080+node with eight bytes")
    code, register = struct.unpack_from("<HB", frame.data)
    return Emergency(frame.node_id, code, register, bytes(frame.data[3:8]))


# --- SDO (expedited only) ------------------------------------------------------------------------
# Command specifiers, CiA 301 7.2.4.3: ccs/scs in bits 7-5, n in bits 3-2, e bit 1, s bit 0.
SDO_CCS_DOWNLOAD = 1 << 5  # initiate download request
SDO_CCS_UPLOAD = 2 << 5  # initiate upload request
SDO_SCS_UPLOAD = 2 << 5  # initiate upload response
SDO_SCS_DOWNLOAD = 3 << 5  # initiate download response
SDO_ABORT = 4 << 5
SDO_EXPEDITED = 0x02
SDO_SIZE_INDICATED = 0x01

SDO_ABORT_TEXT = {
    0x05030000: "toggle bit not alternated",
    0x05040000: "SDO protocol timed out",
    0x05040001: "command specifier not valid or unknown",
    0x06010000: "unsupported access to an object",
    0x06010001: "attempt to read a write only object",
    0x06010002: "attempt to write a read only object",
    0x06020000: "object does not exist in the object dictionary",
    0x06040041: "object cannot be mapped to the PDO",
    0x06040042: "number and length of objects to be mapped exceeds PDO length",
    0x06040043: "general parameter incompatibility",
    0x06070010: "data type does not match, length of service parameter does not match",
    0x06090011: "sub-index does not exist",
    0x06090030: "invalid value for parameter",
    0x08000000: "general error",
    0x08000022: "data cannot be transferred because of the present device state",
}


def sdo_abort_text(code: int) -> str:
    """Text of an SDO abort code (CiA 301 table 22), with the code."""
    return f"{SDO_ABORT_TEXT.get(code, 'unknown abort code')} (0x{code:08X})"


class SdoKind(IntEnum):
    """What an SDO frame is."""

    DOWNLOAD = 1  # write request (client) / download acknowledged (server)
    UPLOAD = 2  # read request (client) / expedited upload data (server)
    ABORT = 3


@dataclass(frozen=True, slots=True)
class SdoMessage:
    """A decoded expedited SDO request or response."""

    kind: SdoKind
    index: int
    subindex: int
    data: bytes = b""
    abort_code: int = 0


def _sdo_frame(base: int, node_id: int, command: int, index: int, sub: int, data: bytes) -> Frame:
    if not 0 <= index <= 0xFFFF or not 0 <= sub <= 0xFF:
        raise FrameError(f"object 0x{index:X}:{sub} is out of range")
    body = struct.pack("<BHB", command, index, sub) + data.ljust(4, b"\x00")
    return Frame(cob_id(base, node_id), body)


def encode_sdo_download(node_id: int, index: int, sub: int, data: bytes) -> Frame:
    """Expedited download (write) request: 0x23/0x27/0x2B/0x2F for 4/3/2/1 data bytes."""
    if not 1 <= len(data) <= 4:
        raise FrameError(f"an expedited SDO carries 1..4 bytes, got {len(data)}")
    command = SDO_CCS_DOWNLOAD | ((4 - len(data)) << 2) | SDO_EXPEDITED | SDO_SIZE_INDICATED
    return _sdo_frame(SDO_RX_BASE, node_id, command, index, sub, data)


def encode_sdo_upload(node_id: int, index: int, sub: int) -> Frame:
    """Initiate upload (read) request: 0x40."""
    return _sdo_frame(SDO_RX_BASE, node_id, SDO_CCS_UPLOAD, index, sub, b"")


def encode_sdo_abort(base: int, node_id: int, index: int, sub: int, code: int) -> Frame:
    """An abort (0x80) from client (base 0x600) or server (base 0x580)."""
    return _sdo_frame(base, node_id, SDO_ABORT, index, sub, struct.pack("<I", code))


def encode_sdo_download_response(node_id: int, index: int, sub: int) -> Frame:
    """Server: initiate download response 0x60."""
    return _sdo_frame(SDO_TX_BASE, node_id, SDO_SCS_DOWNLOAD, index, sub, b"")


def encode_sdo_upload_response(node_id: int, index: int, sub: int, data: bytes) -> Frame:
    """Server: expedited upload response 0x43/0x47/0x4B/0x4F for 4/3/2/1 bytes."""
    if not 1 <= len(data) <= 4:
        raise FrameError(f"an expedited SDO carries 1..4 bytes, got {len(data)}")
    command = SDO_SCS_UPLOAD | ((4 - len(data)) << 2) | SDO_EXPEDITED | SDO_SIZE_INDICATED
    return _sdo_frame(SDO_TX_BASE, node_id, command, index, sub, data)


def _decode_sdo(frame: Frame, base: int, download: int, upload: int) -> SdoMessage:
    if frame.function != base or len(frame.data) != 8:
        raise FrameError(f"an SDO is COB-ID 0x{base:03X}+node with eight bytes")
    command, index, sub = struct.unpack_from("<BHB", frame.data)
    payload = bytes(frame.data[4:8])
    cs = command & 0xE0
    if cs == SDO_ABORT:
        return SdoMessage(SdoKind.ABORT, index, sub, abort_code=struct.unpack("<I", payload)[0])
    if cs == download:
        if base == SDO_TX_BASE:
            return SdoMessage(SdoKind.DOWNLOAD, index, sub)
        return SdoMessage(SdoKind.DOWNLOAD, index, sub, _expedited_payload(command, payload))
    if cs == upload:
        if base == SDO_RX_BASE:
            return SdoMessage(SdoKind.UPLOAD, index, sub)
        return SdoMessage(SdoKind.UPLOAD, index, sub, _expedited_payload(command, payload))
    raise FrameError(f"SDO command specifier 0x{command:02X} is not supported (expedited only)")


def _expedited_payload(command: int, payload: bytes) -> bytes:
    if not command & SDO_EXPEDITED:
        raise FrameError("segmented SDO transfer is not supported (expedited only)")
    if command & SDO_SIZE_INDICATED:
        return payload[: 4 - ((command >> 2) & 0x3)]
    return payload


def decode_sdo_response(frame: Frame) -> SdoMessage:
    """A drive's answer (COB-ID 0x580 + node): download ack, upload data or abort."""
    return _decode_sdo(frame, SDO_TX_BASE, SDO_SCS_DOWNLOAD, SDO_SCS_UPLOAD)


def decode_sdo_request(frame: Frame) -> SdoMessage:
    """A client's request (COB-ID 0x600 + node): expedited download, upload, or abort."""
    return _decode_sdo(frame, SDO_RX_BASE, SDO_CCS_DOWNLOAD, SDO_CCS_UPLOAD)


# --- typed values --------------------------------------------------------------------------------
_FORMATS = {("u", 1): "<B", ("u", 2): "<H", ("u", 4): "<I", ("i", 1): "<b", ("i", 2): "<h"}
_FORMATS[("i", 4)] = "<i"


def pack_value(value: int, size: int, signed: bool) -> bytes:
    """``value`` as a little-endian integer of ``size`` bytes (CiA 301 is little-endian)."""
    fmt = _FORMATS.get(("i" if signed else "u", size))
    if fmt is None:
        raise FrameError(f"no {size}-byte integer type")
    try:
        return struct.pack(fmt, value)
    except struct.error:
        kind = "signed" if signed else "unsigned"
        raise FrameError(f"{value} does not fit a {size}-byte {kind} integer") from None


def unpack_value(data: bytes, signed: bool) -> int:
    """The little-endian integer in ``data`` (1, 2 or 4 bytes)."""
    fmt = _FORMATS.get(("i" if signed else "u", len(data)))
    if fmt is None:
        raise FrameError(f"no {len(data)}-byte integer type")
    return int(struct.unpack(fmt, data)[0])


# --- CiA 402 controlword / statusword ------------------------------------------------------------
class Cw(IntEnum):
    """Controlword (0x6040) bits, CiA 402 6.2.1 and the profile-position bits."""

    SWITCH_ON = 1 << 0
    ENABLE_VOLTAGE = 1 << 1
    QUICK_STOP = 1 << 2  # active low: 0 requests a quick stop
    ENABLE_OPERATION = 1 << 3
    NEW_SET_POINT = 1 << 4  # PP: new set-point; homing: start homing
    CHANGE_IMMEDIATELY = 1 << 5  # PP: replace the running set-point
    ABSOLUTE_RELATIVE = 1 << 6  # PP: 1 = relative target
    FAULT_RESET = 1 << 7
    HALT = 1 << 8


# Device-control commands (the low byte pattern that selects a transition).
CW_SHUTDOWN = 0x06
CW_SWITCH_ON = 0x07
CW_ENABLE_OPERATION = 0x0F
CW_DISABLE_VOLTAGE = 0x00
CW_QUICK_STOP = 0x02
CW_DISABLE_OPERATION = 0x07
CW_FAULT_RESET = 0x80


class Sw(IntEnum):
    """Statusword (0x6041) bits."""

    READY_TO_SWITCH_ON = 1 << 0
    SWITCHED_ON = 1 << 1
    OPERATION_ENABLED = 1 << 2
    FAULT = 1 << 3
    VOLTAGE_ENABLED = 1 << 4
    QUICK_STOP = 1 << 5  # active low: 0 while a quick stop is active
    SWITCH_ON_DISABLED = 1 << 6
    WARNING = 1 << 7
    REMOTE = 1 << 9
    TARGET_REACHED = 1 << 10
    INTERNAL_LIMIT = 1 << 11
    SET_POINT_ACK = 1 << 12  # PP: set-point acknowledge; homing: homing attained
    FOLLOWING_ERROR = 1 << 13  # PP: following error; homing: homing error


class Cia402State(IntEnum):
    """The power-drive-system states of CiA 402 figure 5."""

    NOT_READY_TO_SWITCH_ON = 0
    SWITCH_ON_DISABLED = 1
    READY_TO_SWITCH_ON = 2
    SWITCHED_ON = 3
    OPERATION_ENABLED = 4
    QUICK_STOP_ACTIVE = 5
    FAULT_REACTION_ACTIVE = 6
    FAULT = 7


# (mask, value, state): CiA 402 table 30 (bits 0-3, 5, 6).
_STATE_PATTERNS = (
    (0x4F, 0x00, Cia402State.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, Cia402State.SWITCH_ON_DISABLED),
    (0x6F, 0x21, Cia402State.READY_TO_SWITCH_ON),
    (0x6F, 0x23, Cia402State.SWITCHED_ON),
    (0x6F, 0x27, Cia402State.OPERATION_ENABLED),
    (0x6F, 0x07, Cia402State.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, Cia402State.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, Cia402State.FAULT),
)

#: The statusword bits 0-6 each state shows (the emulator's side of table 30).
STATE_BITS = {
    Cia402State.NOT_READY_TO_SWITCH_ON: 0x00,
    Cia402State.SWITCH_ON_DISABLED: 0x40,
    Cia402State.READY_TO_SWITCH_ON: 0x21,
    Cia402State.SWITCHED_ON: 0x23,
    Cia402State.OPERATION_ENABLED: 0x27,
    Cia402State.QUICK_STOP_ACTIVE: 0x07,
    Cia402State.FAULT_REACTION_ACTIVE: 0x0F,
    Cia402State.FAULT: 0x08,
}


def state_of(statusword: int) -> Cia402State:
    """The CiA 402 state shown by a statusword; FrameError for a pattern table 30 lacks."""
    for mask, value, state in _STATE_PATTERNS:
        if statusword & mask == value:
            return state
    raise FrameError(f"statusword 0x{statusword:04X} shows no CiA 402 state")


class OpMode(IntEnum):
    """Modes of operation (0x6060 / 0x6061) we use."""

    NONE = 0
    PROFILE_POSITION = 1
    HOMING = 6


# --- our fixed PDO contents ----------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class DriveStatus:
    """TPDO1 + TPDO2 of one drive: statusword, mode display, position, velocity, inputs."""

    statusword: int
    mode_display: int
    position_counts: int
    velocity_counts_s: int = 0
    digital_inputs: int = 0


TPDO1_FORMAT = "<Hbi"  # 0x6041 statusword, 0x6061 mode display, 0x6064 position actual
TPDO2_FORMAT = "<iI"  # 0x606C velocity actual, 0x60FD digital inputs
RPDO1_FORMAT = "<Hb"  # 0x6040 controlword, 0x6060 modes of operation
RPDO2_FORMAT = "<iI"  # 0x607A target position, 0x6081 profile velocity

#: Digital inputs (0x60FD) bits, CiA 402: negative limit switch, positive limit, home switch.
DI_NEGATIVE_LIMIT = 1 << 0
DI_POSITIVE_LIMIT = 1 << 1
DI_HOME_SWITCH = 1 << 2


def encode_rpdo1(node_id: int, controlword: int, mode: int) -> Frame:
    """RPDO1: controlword and mode of operation."""
    return Frame(cob_id(RPDO1_BASE, node_id), struct.pack(RPDO1_FORMAT, controlword, mode))


def decode_rpdo1(frame: Frame) -> tuple[int, int]:
    """``(controlword, mode)`` of RPDO1."""
    _check_pdo(frame, RPDO1_BASE, RPDO1_FORMAT)
    cw, mode = struct.unpack(RPDO1_FORMAT, frame.data)
    return int(cw), int(mode)


def encode_rpdo2(node_id: int, target_counts: int, velocity_counts_s: int) -> Frame:
    """RPDO2: target position and profile velocity."""
    try:
        data = struct.pack(RPDO2_FORMAT, target_counts, velocity_counts_s)
    except struct.error:
        raise FrameError(
            f"target {target_counts} or velocity {velocity_counts_s} overflows"
        ) from None
    return Frame(cob_id(RPDO2_BASE, node_id), data)


def decode_rpdo2(frame: Frame) -> tuple[int, int]:
    """``(target_counts, velocity_counts_s)`` of RPDO2."""
    _check_pdo(frame, RPDO2_BASE, RPDO2_FORMAT)
    target, velocity = struct.unpack(RPDO2_FORMAT, frame.data)
    return int(target), int(velocity)


def decode_tpdo1(frame: Frame) -> tuple[int, int, int]:
    """``(statusword, mode_display, position_counts)`` of TPDO1."""
    _check_pdo(frame, TPDO1_BASE, TPDO1_FORMAT)
    sw, mode, pos = struct.unpack(TPDO1_FORMAT, frame.data)
    return int(sw), int(mode), int(pos)


def decode_tpdo2(frame: Frame) -> tuple[int, int]:
    """``(velocity_counts_s, digital_inputs)`` of TPDO2."""
    _check_pdo(frame, TPDO2_BASE, TPDO2_FORMAT)
    vel, inputs = struct.unpack(TPDO2_FORMAT, frame.data)
    return int(vel), int(inputs)


def _check_pdo(frame: Frame, base: int, fmt: str) -> None:
    size = struct.calcsize(fmt)
    if frame.function != base or len(frame.data) != size:
        raise FrameError(f"PDO 0x{base:03X}+node must carry {size} bytes, got {len(frame.data)}")
