"""Message types and payload layouts of the gripper protocol (docs/protocols/gripper.md), pure.

Every multi-byte field is little-endian (the AVR's native order). Distances travel as u16 in
tenths of a millimetre; 0xFFFF means "nothing within range".
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

#: Version of this protocol; the BOOT and VERSION frames carry it.
PROTOCOL_VERSION = 1
#: u16 distance meaning "the sensor sees nothing within range".
NO_OBJECT = 0xFFFF
#: Wire resolution of a distance.
DISTANCE_LSB_MM = 0.1


class MsgType(IntEnum):
    """Frame TYPE byte. A reply is its request's type | 0x80."""

    VERSION = 0x01
    STATUS = 0x02
    SET_EMITTERS = 0x03
    READ_SUNLIGHT = 0x04
    READ_IR = 0x05
    STREAM_IR = 0x06
    SET_FINGERS = 0x07
    CUT = 0x08
    SET_CLAMPS = 0x09
    READ_PUNNET = 0x0A
    ERROR = 0x7F  # reply to any request that could not be carried out
    BOOT = 0xF0  # event: the firmware (re)started; the reset banner
    IR_SAMPLE = 0xF1  # event: one sample of the IR stream


#: Requests the controller may send.
REQUESTS = frozenset(
    {
        MsgType.VERSION,
        MsgType.STATUS,
        MsgType.SET_EMITTERS,
        MsgType.READ_SUNLIGHT,
        MsgType.READ_IR,
        MsgType.STREAM_IR,
        MsgType.SET_FINGERS,
        MsgType.CUT,
        MsgType.SET_CLAMPS,
        MsgType.READ_PUNNET,
    }
)

REPLY_BIT = 0x80


def reply_type(request: int) -> int:
    """The TYPE of the reply to ``request``."""
    return request | REPLY_BIT


class ErrorCode(IntEnum):
    """Payload code of an ERROR reply."""

    UNKNOWN_TYPE = 1
    BAD_LENGTH = 2
    BAD_ARGUMENT = 3
    EMITTERS_OFF = 4  # READ_IR / STREAM_IR while the IR emitters are switched off
    MOUTH_CLOSED = 5  # READ_SUNLIGHT while the fingers are closed over the mouth
    ACTUATOR_STALL = 6  # a servo did not reach its position in time


ERROR_TEXT = {
    ErrorCode.UNKNOWN_TYPE: "the firmware does not know this request",
    ErrorCode.BAD_LENGTH: "request payload has the wrong length",
    ErrorCode.BAD_ARGUMENT: "request argument out of range",
    ErrorCode.EMITTERS_OFF: "IR emitters are off; switch them on first",
    ErrorCode.MOUTH_CLOSED: "the sunlight reading needs the mouth open; open the fingers first",
    ErrorCode.ACTUATOR_STALL: "a servo did not reach its position",
}


class ResetCause(IntEnum):
    """Why the firmware (re)started, as the BOOT frame reports it."""

    POWER_ON = 0
    EXTERNAL = 1  # the reset line: DTR asserted when the host opened the port
    WATCHDOG = 2


class PayloadError(ValueError):
    """A frame whose payload does not have the layout its type requires."""


def _unpack(fmt: str, payload: bytes, what: str) -> tuple[int, ...]:
    size = struct.calcsize(fmt)
    if len(payload) != size:
        raise PayloadError(f"{what} payload has {len(payload)} bytes, expected {size}")
    return struct.unpack(fmt, payload)


def distance_to_wire(distance_mm: float | None) -> int:
    """A distance (or None) as its u16 wire value."""
    if distance_mm is None:
        return NO_OBJECT
    return max(0, min(NO_OBJECT - 1, round(distance_mm / DISTANCE_LSB_MM)))


def distance_from_wire(raw: int) -> float | None:
    """A u16 wire distance in mm, None for NO_OBJECT."""
    return None if raw == NO_OBJECT else raw * DISTANCE_LSB_MM


Distances3 = tuple[float | None, float | None, float | None]


@dataclass(frozen=True, slots=True)
class VersionInfo:
    """VERSION reply and BOOT event: protocol version and firmware identification."""

    protocol: int
    firmware: str
    reset_cause: ResetCause | None = None  # BOOT only


def pack_version(info: VersionInfo) -> bytes:
    """VERSION reply payload: u8 protocol, ASCII firmware string."""
    return bytes((info.protocol,)) + info.firmware.encode("ascii")


def unpack_version(payload: bytes) -> VersionInfo:
    """Parse a VERSION reply payload."""
    if len(payload) < 1:
        raise PayloadError("VERSION payload is empty")
    return VersionInfo(payload[0], payload[1:].decode("ascii", "replace"))


def pack_boot(info: VersionInfo) -> bytes:
    """BOOT event payload: u8 protocol, u8 reset cause, ASCII firmware string."""
    cause = ResetCause.POWER_ON if info.reset_cause is None else info.reset_cause
    return bytes((info.protocol, int(cause))) + info.firmware.encode("ascii")


def unpack_boot(payload: bytes) -> VersionInfo:
    """Parse a BOOT event payload."""
    if len(payload) < 2:
        raise PayloadError(f"BOOT payload has {len(payload)} bytes, expected at least 2")
    try:
        cause = ResetCause(payload[1])
    except ValueError:
        raise PayloadError(f"BOOT reset cause {payload[1]} is unknown") from None
    return VersionInfo(payload[0], payload[2:].decode("ascii", "replace"), cause)


@dataclass(frozen=True, slots=True)
class Status:
    """STATUS reply: actuator and link state of the firmware."""

    emitters_on: bool
    fingers_open: bool
    clamps_open: bool
    stream_rate_hz: int
    rx_corrupt: int
    uptime_ms: int


_STATUS = "<BHHI"


def pack_status(s: Status) -> bytes:
    """STATUS reply payload: u8 flags, u16 stream rate, u16 corrupt frames received, u32 uptime."""
    flags = int(s.emitters_on) | int(s.fingers_open) << 1 | int(s.clamps_open) << 2
    return struct.pack(
        _STATUS, flags, s.stream_rate_hz, min(s.rx_corrupt, 0xFFFF), s.uptime_ms & 0xFFFFFFFF
    )


def unpack_status(payload: bytes) -> Status:
    """Parse a STATUS reply payload."""
    flags, rate, corrupt, uptime = _unpack(_STATUS, payload, "STATUS")
    return Status(bool(flags & 1), bool(flags & 2), bool(flags & 4), rate, corrupt, uptime)


def pack_flag(value: bool) -> bytes:
    """A one-byte boolean argument or reply (SET_EMITTERS, SET_FINGERS, SET_CLAMPS)."""
    return bytes((int(value),))


def unpack_flag(payload: bytes, what: str) -> bool:
    """Parse a one-byte boolean; PayloadError unless it is 0 or 1."""
    (v,) = _unpack("<B", payload, what)
    if v > 1:
        raise PayloadError(f"{what} flag must be 0 or 1, got {v}")
    return bool(v)


def pack_u16(value: int) -> bytes:
    """A u16 argument or reply (STREAM_IR rate, READ_SUNLIGHT)."""
    return struct.pack("<H", value)


def unpack_u16(payload: bytes, what: str) -> int:
    """Parse a u16 payload."""
    return _unpack("<H", payload, what)[0]


@dataclass(frozen=True, slots=True)
class IrSample:
    """READ_IR reply and IR_SAMPLE event: firmware time and the three distances."""

    t_us: int
    distances_mm: Distances3


_IR = "<IHHH"


def pack_ir(sample: IrSample) -> bytes:
    """IR payload: u32 firmware microseconds, three u16 distances."""
    d = [distance_to_wire(x) for x in sample.distances_mm]
    return struct.pack(_IR, sample.t_us & 0xFFFFFFFF, *d)


def unpack_ir(payload: bytes) -> IrSample:
    """Parse an IR payload."""
    t_us, a, b, c = _unpack(_IR, payload, "IR")
    return IrSample(t_us, (distance_from_wire(a), distance_from_wire(b), distance_from_wire(c)))


@dataclass(frozen=True, slots=True)
class CutResult:
    """CUT reply: whether the IR sensors verify the berry dropped, and what they see after."""

    verified: bool
    distances_mm: Distances3


_CUT = "<BHHH"


def pack_cut(result: CutResult) -> bytes:
    """CUT reply payload: u8 verified, three u16 distances after the cut."""
    d = [distance_to_wire(x) for x in result.distances_mm]
    return struct.pack(_CUT, int(result.verified), *d)


def unpack_cut(payload: bytes) -> CutResult:
    """Parse a CUT reply payload."""
    v, a, b, c = _unpack(_CUT, payload, "CUT")
    return CutResult(bool(v), (distance_from_wire(a), distance_from_wire(b), distance_from_wire(c)))


@dataclass(frozen=True, slots=True)
class PunnetSample:
    """READ_PUNNET reply: the punnet-attached sensor and the two berry-amount distances."""

    attached: bool
    fill_distances_mm: tuple[float, float]


_PUNNET = "<BHH"


def pack_punnet(p: PunnetSample) -> bytes:
    """READ_PUNNET reply payload: u8 attached, two u16 fill distances."""
    a, b = (distance_to_wire(x) for x in p.fill_distances_mm)
    return struct.pack(_PUNNET, int(p.attached), a, b)


def unpack_punnet(payload: bytes) -> PunnetSample:
    """Parse a READ_PUNNET reply payload (a fill sensor seeing nothing reads as far away)."""
    att, a, b = _unpack(_PUNNET, payload, "READ_PUNNET")
    fa, fb = distance_from_wire(a), distance_from_wire(b)
    far = NO_OBJECT * DISTANCE_LSB_MM
    return PunnetSample(bool(att), (far if fa is None else fa, far if fb is None else fb))


def pack_error(request: int, code: ErrorCode) -> bytes:
    """ERROR reply payload: u8 request type, u8 code."""
    return bytes((request & 0xFF, int(code)))


def unpack_error(payload: bytes) -> tuple[int, ErrorCode | int]:
    """Parse an ERROR payload: (request type, code; an unknown code stays an int)."""
    req, code = _unpack("<BB", payload, "ERROR")
    try:
        return req, ErrorCode(code)
    except ValueError:
        return req, code
