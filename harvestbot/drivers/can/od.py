"""The object-dictionary entries we use (CiA 301 communication area, CiA 402 drive profile) and
the fixed PDO mapping written to every drive at start-up. Pure data and pure functions.

Sizes are in bytes; ``signed`` says how the value is packed. Both the driver (to configure the
drives) and the drive emulator (to serve them) read this table; what a drive *does* with an entry
lives in the emulator, not here.
"""

from __future__ import annotations

from dataclasses import dataclass

from harvestbot.drivers.can import codec


@dataclass(frozen=True, slots=True)
class Entry:
    """One object-dictionary entry: index, sub-index, size in bytes, signedness, name."""

    index: int
    sub: int
    size: int
    signed: bool
    name: str

    @property
    def mapping(self) -> int:
        """The 32-bit PDO mapping value: index << 16 | sub << 8 | length in bits (CiA 301)."""
        return (self.index << 16) | (self.sub << 8) | (self.size * 8)


def _u(index: int, sub: int, size: int, name: str) -> Entry:
    return Entry(index, sub, size, False, name)


def _i(index: int, sub: int, size: int, name: str) -> Entry:
    return Entry(index, sub, size, True, name)


DEVICE_TYPE = _u(0x1000, 0, 4, "device type")
ERROR_REGISTER = _u(0x1001, 0, 1, "error register")
COMMUNICATION_CYCLE = _u(0x1006, 0, 4, "communication cycle period (us)")
CONSUMER_HEARTBEAT_1 = _u(0x1016, 1, 4, "consumer heartbeat time 1")
PRODUCER_HEARTBEAT = _u(0x1017, 0, 2, "producer heartbeat time (ms)")
VENDOR_ID = _u(0x1018, 1, 4, "identity: vendor id")
PRODUCT_CODE = _u(0x1018, 2, 4, "identity: product code")

CONTROLWORD = _u(0x6040, 0, 2, "controlword")
STATUSWORD = _u(0x6041, 0, 2, "statusword")
QUICK_STOP_OPTION = _i(0x605A, 0, 2, "quick stop option code")
HALT_OPTION = _i(0x605D, 0, 2, "halt option code")
MODES_OF_OPERATION = _i(0x6060, 0, 1, "modes of operation")
MODES_DISPLAY = _i(0x6061, 0, 1, "modes of operation display")
POSITION_ACTUAL = _i(0x6064, 0, 4, "position actual value")
FOLLOWING_ERROR_WINDOW = _u(0x6065, 0, 4, "following error window")
VELOCITY_ACTUAL = _i(0x606C, 0, 4, "velocity actual value")
TARGET_POSITION = _i(0x607A, 0, 4, "target position")
HOME_OFFSET = _i(0x607C, 0, 4, "home offset")
SOFTWARE_LIMIT_MIN = _i(0x607D, 1, 4, "software position limit: min")
SOFTWARE_LIMIT_MAX = _i(0x607D, 2, 4, "software position limit: max")
PROFILE_VELOCITY = _u(0x6081, 0, 4, "profile velocity")
PROFILE_ACCELERATION = _u(0x6083, 0, 4, "profile acceleration")
PROFILE_DECELERATION = _u(0x6084, 0, 4, "profile deceleration")
QUICK_STOP_DECELERATION = _u(0x6085, 0, 4, "quick stop deceleration")
HOMING_METHOD = _i(0x6098, 0, 1, "homing method")
HOMING_SPEED_SEARCH = _u(0x6099, 1, 4, "homing speed: search for switch")
HOMING_SPEED_ZERO = _u(0x6099, 2, 4, "homing speed: search for zero")
HOMING_ACCELERATION = _u(0x609A, 0, 4, "homing acceleration")
DIGITAL_INPUTS = _u(0x60FD, 0, 4, "digital inputs")

#: The CiA 402 device type of a servo drive: profile 402 in the low 16 bits.
DEVICE_TYPE_402 = 0x00020192

#: Quick stop option 2: slow down on the quick stop ramp, then switch-on disabled.
QUICK_STOP_OPTION_RAMP_THEN_DISABLE = 2
#: Halt option 2: slow down on the quick stop ramp and stay in operation enabled (pause <= 50 ms).
HALT_OPTION_QUICK_STOP_RAMP = 2

# --- the fixed PDO mapping ------------------------------------------------------------------------
#: Transmission type 1: the TPDO goes out after every SYNC (40 Hz with a 25 ms SYNC).
TRANSMISSION_SYNC_EVERY = 1
#: Transmission type 255: an RPDO acts as soon as it arrives (event driven).
TRANSMISSION_EVENT = 255
#: COB-ID bit 31: the PDO is not valid (disabled while its mapping is rewritten).
PDO_INVALID = 1 << 31


@dataclass(frozen=True, slots=True)
class PdoLayout:
    """One PDO: which one (communication and mapping index), its COB-ID base and contents."""

    communication_index: int
    mapping_index: int
    cob_base: int
    entries: tuple[Entry, ...]
    transmission_type: int


RPDO1 = PdoLayout(0x1400, 0x1600, codec.RPDO1_BASE, (CONTROLWORD, MODES_OF_OPERATION), 255)
RPDO2 = PdoLayout(0x1401, 0x1601, codec.RPDO2_BASE, (TARGET_POSITION, PROFILE_VELOCITY), 255)
TPDO1 = PdoLayout(0x1800, 0x1A00, codec.TPDO1_BASE, (STATUSWORD, MODES_DISPLAY, POSITION_ACTUAL), 1)
TPDO2 = PdoLayout(0x1801, 0x1A01, codec.TPDO2_BASE, (VELOCITY_ACTUAL, DIGITAL_INPUTS), 1)
PDO_LAYOUTS = (RPDO1, RPDO2, TPDO1, TPDO2)

Write = tuple[int, int, bytes]  # (index, sub, little-endian value)


def _w(index: int, sub: int, value: int, size: int, signed: bool = False) -> Write:
    return (index, sub, codec.pack_value(value, size, signed))


def pdo_mapping_writes(node_id: int) -> list[Write]:
    """The SDO writes that install our fixed mapping on one drive (CiA 301 7.5.2.35-36):
    invalidate the PDO, clear its map, write the entries, set the count, set the transmission
    type, validate the COB-ID."""
    writes: list[Write] = []
    for pdo in PDO_LAYOUTS:
        cob = pdo.cob_base + node_id
        writes.append(_w(pdo.communication_index, 1, cob | PDO_INVALID, 4))
        writes.append(_w(pdo.mapping_index, 0, 0, 1))
        for n, entry in enumerate(pdo.entries, start=1):
            writes.append(_w(pdo.mapping_index, n, entry.mapping, 4))
        writes.append(_w(pdo.mapping_index, 0, len(pdo.entries), 1))
        writes.append(_w(pdo.communication_index, 2, pdo.transmission_type, 1))
        writes.append(_w(pdo.communication_index, 1, cob, 4))
    return writes


def consumer_heartbeat_value(producer_node: int, timeout_ms: int) -> int:
    """0x1016 sub-entry: producer node id in bits 16-23, consumer time (ms) in bits 0-15."""
    if not 1 <= producer_node <= 127 or not 0 <= timeout_ms <= 0xFFFF:
        raise codec.FrameError("consumer heartbeat needs node 1..127 and a time of 0..65535 ms")
    return (producer_node << 16) | timeout_ms


def write_for(entry: Entry, value: int) -> Write:
    """``(index, sub, bytes)`` writing ``value`` to ``entry``."""
    return (entry.index, entry.sub, codec.pack_value(value, entry.size, entry.signed))
