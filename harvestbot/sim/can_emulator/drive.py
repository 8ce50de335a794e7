"""One emulated CiA 402 stepper-servo drive: the device side of the wire.

It serves an object dictionary over expedited SDO, follows NMT, honours whatever PDO mapping the
master writes (the power-up default maps only the statusword, so a master that skips configuration
gets nothing useful), runs the CiA 402 state machine, profile-position motion with the set-point
handshake and change-immediately, halt and quick stop on the quick-stop ramp, homing to a simulated
proximity end-stop, and raises following-error, stall, end-stop and heartbeat-loss faults with EMCY.

Motion uses the project's one motion model (``harvestbot.planning.motion.Trapezoid``) in encoder
counts; the only kinematics added here is the constant-deceleration stop (halt, quick stop, fault
reaction, a set-point changed while moving), which the trapezoid model does not cover.

What it does not model: CAN arbitration and bit timing, segmented/block SDO, RPDO timeouts,
velocity blending of change-immediately (the drive stops on the profile deceleration, then starts
the new profile), and any vendor-specific object.

Physical model: ``physical_mm = zero_mm + sign * counts / counts_per_mm + transmission_error_mm``.
``zero_mm`` is where the incremental encoder read 0 (the power-up spot until homed); the
transmission error (belt / rack backlash and compliance) is resampled at the end of each move and
the switch trigger point at each homing, with standard deviations per axis chosen so that the
ISO 9283 repeatability lands near the paper's Figure 18 values (x 0.109 / 0.209 mm, y 0.011 /
0.032 mm, z 0.007 / 0.006 mm without / with homing).
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from harvestbot.drivers.can import codec, od
from harvestbot.drivers.can.codec import STATE_BITS, Cia402State, Cw, OpMode, Sw
from harvestbot.planning.motion import Trapezoid

S = Cia402State

#: CiA 402 device type of a servo drive (profile 402).
DEVICE_TYPE = od.DEVICE_TYPE_402
#: Vendor id reported in 0x1018:1 ("HBOT").
VENDOR_ID = 0x48424F54
#: Error register bits set with a fault: generic error and device-profile specific.
ERROR_REGISTER_FAULT = 0x01 | 0x20
#: EMCY codes this drive raises.
EMCY_FOLLOWING_ERROR = 0x8611
EMCY_MOTOR_BLOCKED = 0x7121
EMCY_HEARTBEAT = 0x8130
EMCY_END_STOP = 0xFF10
EMCY_GENERIC = 0x1000
#: Homing method 17/18: homing on the negative/positive limit switch.
HOMING_NEGATIVE_SWITCH = 17
HOMING_POSITIVE_SWITCH = 18
HOMING_CURRENT_POSITION = 37
#: Leaving the switch before searching it again (method 17 starting on the switch).
SWITCH_CLEAR_MM = 5.0
#: Target-reached window in counts (0x6067 in a real drive).
POSITION_WINDOW_COUNTS = 2


@dataclass
class DriveParams:
    """The physical axis behind one drive."""

    node_id: int
    name: str  # "arm1.x", "station"
    counts_per_mm: float
    sign: int  # +1: counts grow with arm-frame mm (homes to min); -1: homes to max
    switch_mm: float  # arm-frame position where the end-stop (home switch) triggers
    travel_min_mm: float  # mechanical travel (hard stops)
    travel_max_mm: float
    initial_mm: float  # where the carriage is at power-up
    max_speed_mm_s: float = 800.0  # what the motor can do (above the 600 mm/s of Table 1)
    transmission_sd_mm: float = 0.0
    switch_sd_mm: float = 0.0


@dataclass
class _Ramp:
    """Constant deceleration from ``v0`` to rest (counts, counts/s, counts/s^2)."""

    p0: float
    v0: float
    decel: float

    @property
    def duration(self) -> float:
        return abs(self.v0) / self.decel if self.decel > 0 else 0.0

    @property
    def end(self) -> float:
        return self.position(self.duration)

    def position(self, t: float) -> float:
        t = min(max(t, 0.0), self.duration)
        return self.p0 + self.v0 * t - math.copysign(0.5 * self.decel * t * t, self.v0)

    def velocity(self, t: float) -> float:
        if t >= self.duration:
            return 0.0
        return self.v0 - math.copysign(self.decel * max(t, 0.0), self.v0)


@dataclass
class _Profile:
    """A trapezoid from the shared motion model."""

    trapezoid: Trapezoid

    @property
    def duration(self) -> float:
        return self.trapezoid.duration

    @property
    def end(self) -> float:
        return self.trapezoid.end

    def position(self, t: float) -> float:
        return self.trapezoid.position(t)

    def velocity(self, t: float) -> float:
        return self.trapezoid.velocity(t)


Segment = _Ramp | _Profile


@dataclass
class _Motion:
    """Demand trajectory: segments back to back from ``t0``; holds the last position after."""

    t0: float
    hold: float
    segments: list[Segment] = field(default_factory=list)

    def _locate(self, now: float) -> tuple[Segment | None, float]:
        t = now - self.t0
        for seg in self.segments:
            if t < seg.duration:
                return seg, t
            t -= seg.duration
        return None, 0.0

    def position(self, now: float) -> float:
        seg, t = self._locate(now)
        if seg is None:
            return self.segments[-1].end if self.segments else self.hold
        return seg.position(t)

    def velocity(self, now: float) -> float:
        seg, t = self._locate(now)
        return 0.0 if seg is None else seg.velocity(t)

    def done(self, now: float) -> bool:
        return self._locate(now)[0] is None

    @property
    def end_time(self) -> float:
        return self.t0 + sum(s.duration for s in self.segments)


def _entries() -> dict[tuple[int, int], od.Entry]:
    table = {
        (e.index, e.sub): e
        for e in (
            od.DEVICE_TYPE,
            od.ERROR_REGISTER,
            od.COMMUNICATION_CYCLE,
            od.CONSUMER_HEARTBEAT_1,
            od.PRODUCER_HEARTBEAT,
            od.VENDOR_ID,
            od.PRODUCT_CODE,
            od.CONTROLWORD,
            od.STATUSWORD,
            od.QUICK_STOP_OPTION,
            od.HALT_OPTION,
            od.MODES_OF_OPERATION,
            od.MODES_DISPLAY,
            od.POSITION_ACTUAL,
            od.FOLLOWING_ERROR_WINDOW,
            od.VELOCITY_ACTUAL,
            od.TARGET_POSITION,
            od.HOME_OFFSET,
            od.SOFTWARE_LIMIT_MIN,
            od.SOFTWARE_LIMIT_MAX,
            od.PROFILE_VELOCITY,
            od.PROFILE_ACCELERATION,
            od.PROFILE_DECELERATION,
            od.QUICK_STOP_DECELERATION,
            od.HOMING_METHOD,
            od.HOMING_SPEED_SEARCH,
            od.HOMING_SPEED_ZERO,
            od.HOMING_ACCELERATION,
            od.DIGITAL_INPUTS,
        )
    }
    for n in range(4):
        for base in (0x1400, 0x1800):
            table[(base + n, 1)] = od.Entry(base + n, 1, 4, False, "PDO COB-ID")
            table[(base + n, 2)] = od.Entry(base + n, 2, 1, False, "transmission type")
        for base in (0x1600, 0x1A00):
            table[(base + n, 0)] = od.Entry(base + n, 0, 1, False, "number of mapped objects")
            for sub in range(1, 9):
                table[(base + n, sub)] = od.Entry(base + n, sub, 4, False, "mapped object")
    return table


ENTRIES = _entries()
READ_ONLY = {
    (0x1000, 0),
    (0x1001, 0),
    (0x1018, 1),
    (0x1018, 2),
    (0x6041, 0),
    (0x6061, 0),
    (0x6064, 0),
    (0x606C, 0),
    (0x60FD, 0),
}
LIVE = {(0x6041, 0), (0x6061, 0), (0x6064, 0), (0x606C, 0), (0x60FD, 0), (0x1001, 0)}


def _defaults(node_id: int) -> dict[tuple[int, int], int]:
    """Power-up values: a vendor default mapping that is *not* ours (statusword only)."""
    v: dict[tuple[int, int], int] = {key: 0 for key in ENTRIES if key not in LIVE}
    v[(0x1000, 0)] = DEVICE_TYPE
    v[(0x1018, 1)] = VENDOR_ID
    v[(0x1018, 2)] = 0x402
    v[(0x605A, 0)] = 2
    v[(0x605D, 0)] = 1
    v[(0x6060, 0)] = 0
    v[(0x6065, 0)] = 1000
    v[(0x607D, 1)] = -(2**31)
    v[(0x607D, 2)] = 2**31 - 1
    v[(0x6081, 0)] = 10_000
    v[(0x6083, 0)] = 100_000
    v[(0x6084, 0)] = 100_000
    v[(0x6085, 0)] = 1_000_000
    v[(0x6098, 0)] = HOMING_NEGATIVE_SWITCH
    v[(0x6099, 1)] = 2000
    v[(0x6099, 2)] = 500
    v[(0x609A, 0)] = 100_000
    for n, base in enumerate((codec.RPDO1_BASE, codec.RPDO2_BASE)):
        v[(0x1400 + n, 1)] = base + node_id if n == 0 else (base + node_id) | od.PDO_INVALID
        v[(0x1400 + n, 2)] = 255
    for n, base in enumerate((codec.TPDO1_BASE, codec.TPDO2_BASE)):
        v[(0x1800 + n, 1)] = base + node_id if n == 0 else (base + node_id) | od.PDO_INVALID
        v[(0x1800 + n, 2)] = 255
    for n in (2, 3):
        v[(0x1400 + n, 1)] = od.PDO_INVALID
        v[(0x1800 + n, 1)] = od.PDO_INVALID
    v[(0x1600, 0)], v[(0x1600, 1)] = 1, od.CONTROLWORD.mapping
    v[(0x1A00, 0)], v[(0x1A00, 1)] = 1, od.STATUSWORD.mapping
    return v


class SdoAbort(Exception):
    """An SDO request the object dictionary refuses (carries the CiA 301 abort code)."""

    def __init__(self, code: int) -> None:
        super().__init__(codec.sdo_abort_text(code))
        self.code = code


class DriveEmulator:
    """One drive. ``handle(frame, now)`` for every frame on the bus; ``update(now)`` often."""

    def __init__(
        self,
        params: DriveParams,
        controller_node: int,
        send: Callable[[codec.Frame], None],
        rng: random.Random,
    ) -> None:
        self.p = params
        self.node = params.node_id
        self.controller_node = controller_node
        self._send = send
        self.rng = rng
        self.values = _defaults(self.node)
        self.nmt = codec.NmtState.PRE_OPERATIONAL
        self.state = S.SWITCH_ON_DISABLED
        self.zero_mm = params.initial_mm
        self.transmission_error_mm = 0.0
        self.actual = 0.0  # counts
        self.last_actual = 0.0
        self.velocity = 0.0  # counts/s
        self.motion = _Motion(0.0, 0.0)
        self.last_update_s = 0.0
        self.controlword = 0
        self.target: float | None = None  # accepted PP set-point (counts)
        self.pending: tuple[float, float] | None = None  # buffered set-point (no bit 5)
        self.ack = False
        self.internal_limit = False
        self.homing = False
        self.homing_attained = False
        self.homing_error = False
        self.homing_phase = 0
        self.trigger_mm = params.switch_mm
        self.fault_code = 0
        self.following_error_flag = False
        self.switch_was_active = False
        self.external_switch = False  # the collision frame (arm 2 tripping arm 1's sensor)
        self.blocked = False  # an external stall: the carriage cannot move
        self.fault_on_next_set_point: int | None = None
        self.controller_seen_s: float | None = None
        #: The clock the controller-heartbeat consumer times out on (the hardware sets it).
        self.wire_now: Callable[[], float] = time.monotonic
        self.last_heartbeat_s = -math.inf
        self.sync_count = 0
        # Timing records for the bench: clock time a halt / quick stop arrived and was done.
        self.stop_requested_s: float | None = None
        self.stop_done_s: float | None = None
        self.on_end_stop: Callable[[DriveEmulator], None] | None = None

    # --- physical quantities ---------------------------------------------------------------------
    @property
    def physical_mm(self) -> float:
        """Where the carriage really is (arm frame), what a dial indicator would read."""
        return (
            self.zero_mm
            + self.p.sign * self.actual / self.p.counts_per_mm
            + self.transmission_error_mm
        )

    def _counts_at(self, mm: float) -> float:
        return (mm - self.zero_mm) * self.p.sign * self.p.counts_per_mm

    def switch_active(self) -> bool:
        """The end-stop input: the carriage at or beyond the trigger point, or the frame."""
        beyond = self.p.sign * (self.physical_mm - self.trigger_mm) <= 1e-6
        return beyond or self.external_switch

    # --- output ----------------------------------------------------------------------------------
    def send(self, frame: codec.Frame) -> None:
        self._send(frame)

    def boot(self, now: float) -> None:
        """Power-up: boot-up message, pre-operational."""
        self.last_update_s = now
        self.motion = _Motion(now, self.actual)
        self.nmt = codec.NmtState.PRE_OPERATIONAL
        self.send(codec.encode_heartbeat(self.node, codec.NmtState.BOOT_UP))
        self.last_heartbeat_s = now

    def _emcy(self, code: int) -> None:
        register = ERROR_REGISTER_FAULT if code else 0
        self.send(codec.encode_emcy(codec.Emergency(self.node, code, register)))

    # --- dispatch --------------------------------------------------------------------------------
    def handle(self, frame: codec.Frame, now: float) -> None:
        """React to one frame seen on the bus."""
        if frame.cob_id == codec.NMT_COB_ID:
            command, target = codec.decode_nmt(frame)
            if target in (0, self.node):
                self._nmt(command, now)
            return
        if frame.cob_id == codec.HEARTBEAT_BASE + self.controller_node:
            self.controller_seen_s = self.wire_now()  # consumer timeout: wire time
            return
        if self.nmt == codec.NmtState.STOPPED:
            return
        if frame.cob_id == codec.SDO_RX_BASE + self.node:
            self._sdo(frame, now)
            return
        if self.nmt != codec.NmtState.OPERATIONAL:
            return
        if frame.cob_id == codec.SYNC_COB_ID:
            self._on_sync(now)
            return
        for n in range(4):
            cob = self.values[(0x1400 + n, 1)]
            if not cob & od.PDO_INVALID and frame.cob_id == cob & 0x7FF:
                self._rpdo(n, frame.data, now)
                return

    def _nmt(self, command: codec.NmtCommand, now: float) -> None:
        if command == codec.NmtCommand.START:
            self.nmt = codec.NmtState.OPERATIONAL
        elif command == codec.NmtCommand.STOP:
            self.nmt = codec.NmtState.STOPPED
        elif command == codec.NmtCommand.ENTER_PRE_OPERATIONAL:
            self.nmt = codec.NmtState.PRE_OPERATIONAL
        else:
            keep = dict(self.values)
            self.values = _defaults(self.node)
            if command == codec.NmtCommand.RESET_COMMUNICATION:
                # Only the communication area (0x1000-0x1FFF) returns to its defaults.
                for key, value in keep.items():
                    if key[0] >= 0x2000:
                        self.values[key] = value
            else:
                self._power_cycle(now)
            self.controller_seen_s = None
            self.boot(now)

    def _power_cycle(self, now: float) -> None:
        self.update(now)
        self.zero_mm = self.physical_mm - self.transmission_error_mm
        self.actual = self.last_actual = 0.0
        self.motion = _Motion(now, 0.0)
        self.state = S.SWITCH_ON_DISABLED
        self.homing_attained = False
        self.target = None
        self.fault_code = 0

    # --- SDO server ------------------------------------------------------------------------------
    def _sdo(self, frame: codec.Frame, now: float) -> None:
        try:
            req = codec.decode_sdo_request(frame)
        except codec.FrameError:
            idx, sub = int.from_bytes(frame.data[1:3], "little"), frame.data[3]
            self.send(codec.encode_sdo_abort(codec.SDO_TX_BASE, self.node, idx, sub, 0x05040001))
            return
        if req.kind == codec.SdoKind.ABORT:
            return
        try:
            if req.kind == codec.SdoKind.UPLOAD:
                data = self.read_object(req.index, req.subindex, now)
                self.send(
                    codec.encode_sdo_upload_response(self.node, req.index, req.subindex, data)
                )
            else:
                self.write_object(req.index, req.subindex, req.data, now)
                self.send(codec.encode_sdo_download_response(self.node, req.index, req.subindex))
        except SdoAbort as e:
            self.send(
                codec.encode_sdo_abort(
                    codec.SDO_TX_BASE, self.node, req.index, req.subindex, e.code
                )
            )

    def _entry(self, index: int, sub: int) -> od.Entry:
        entry = ENTRIES.get((index, sub))
        if entry is None:
            known = any(i == index for i, _ in ENTRIES)
            raise SdoAbort(0x06090011 if known else 0x06020000)
        return entry

    def read_object(self, index: int, sub: int, now: float) -> bytes:
        """The packed value of an entry (live values computed now)."""
        entry = self._entry(index, sub)
        return codec.pack_value(self.value_of(index, sub, now), entry.size, entry.signed)

    def value_of(self, index: int, sub: int, now: float) -> int:
        """The integer value of an entry."""
        key = (index, sub)
        if key in LIVE:
            self.update(now)
            if key == (0x6041, 0):
                return self.statusword()
            if key == (0x6061, 0):
                return self.values[(0x6060, 0)]
            if key == (0x6064, 0):
                return round(self.actual)
            if key == (0x606C, 0):
                return round(self.velocity)
            if key == (0x60FD, 0):
                return codec.DI_NEGATIVE_LIMIT | codec.DI_HOME_SWITCH if self.switch_active() else 0
            return ERROR_REGISTER_FAULT if self.fault_code else 0
        return self.values[key]

    def write_object(self, index: int, sub: int, data: bytes, now: float) -> None:
        """Write an entry with its side effects; SdoAbort when refused."""
        entry = self._entry(index, sub)
        if (index, sub) in READ_ONLY:
            raise SdoAbort(0x06010002)
        if len(data) != entry.size:
            raise SdoAbort(0x06070010)
        value = codec.unpack_value(data, entry.signed)
        self._check_pdo_write(index, sub, value)
        if (index, sub) == (0x6040, 0):
            self.update(now)
            self._controlword(value, now)
            return
        self._store(index, sub, value)
        if (index, sub) == (0x1016, 1):
            self.controller_seen_s = None  # monitoring starts with the next heartbeat

    def _store(self, index: int, sub: int, value: int) -> None:
        if (index, sub) == (0x6060, 0) and value != self.values[(0x6060, 0)]:
            # Entering homing mode shows "homing not started" (12 = 0, 10 = 1), never the
            # result of an earlier homing, so a master cannot mistake an old result for a new one.
            self.homing_attained = self.homing_error = False
        self.values[(index, sub)] = value

    def _check_pdo_write(self, index: int, sub: int, value: int) -> None:
        if 0x1600 <= index <= 0x1603 or 0x1A00 <= index <= 0x1A03:
            comm = (0x1400 if index < 0x1A00 else 0x1800) + (index & 0xFF)
            if not self.values[(comm, 1)] & od.PDO_INVALID:
                raise SdoAbort(0x06010000)  # mapping changes only while the PDO is invalid
            if sub == 0:
                bits = sum(self.values[(index, s)] & 0xFF for s in range(1, value + 1))
                if value > 8 or bits > 64:
                    raise SdoAbort(0x06040042)
            elif self.values[(index, 0)] != 0:
                raise SdoAbort(0x06010000)
            elif (value >> 16, (value >> 8) & 0xFF) not in ENTRIES:
                raise SdoAbort(0x06040041)

    # --- PDOs ------------------------------------------------------------------------------------
    def _mapped(self, mapping_index: int) -> list[od.Entry]:
        count = self.values[(mapping_index, 0)]
        out = []
        for s in range(1, count + 1):
            m = self.values[(mapping_index, s)]
            out.append(ENTRIES[(m >> 16, (m >> 8) & 0xFF)])
        return out

    def _rpdo(self, n: int, data: bytes, now: float) -> None:
        entries = self._mapped(0x1600 + n)
        offset = 0
        cw: int | None = None
        for e in entries:
            raw = bytes(data[offset : offset + e.size])
            offset += e.size
            if len(raw) != e.size:
                return  # short RPDO: ignored (a real drive raises EMCY 0x8210)
            value = codec.unpack_value(raw, e.signed)
            if (e.index, e.sub) == (0x6040, 0):
                cw = value  # the controlword acts last, after the mode and targets it goes with
            elif (e.index, e.sub) not in READ_ONLY:
                self._store(e.index, e.sub, value)
        if cw is not None:
            self.update(now)
            self._controlword(cw, now)

    def _on_sync(self, now: float) -> None:
        self.sync_count += 1
        self.update(now)
        for n in range(4):
            cob = self.values[(0x1800 + n, 1)]
            kind = self.values[(0x1800 + n, 2)]
            if cob & od.PDO_INVALID or not 1 <= kind <= 240 or self.sync_count % kind:
                continue
            data = b"".join(
                codec.pack_value(self.value_of(e.index, e.sub, now), e.size, e.signed)
                for e in self._mapped(0x1A00 + n)
            )
            self.send(codec.Frame(cob & 0x7FF, data))

    # --- CiA 402 state machine -------------------------------------------------------------------
    def statusword(self) -> int:
        """The statusword for the present state and mode."""
        sw = STATE_BITS[self.state] | Sw.REMOTE
        if self.state not in (S.SWITCH_ON_DISABLED, S.NOT_READY_TO_SWITCH_ON, S.FAULT):
            sw |= Sw.VOLTAGE_ENABLED
        if self.state == S.OPERATION_ENABLED:
            mode = self.values[(0x6060, 0)]
            if mode == OpMode.HOMING:
                if self.homing_attained:
                    sw |= Sw.SET_POINT_ACK | Sw.TARGET_REACHED
                if self.homing_error:
                    sw |= Sw.FOLLOWING_ERROR
            elif mode == OpMode.PROFILE_POSITION:
                if self.ack:
                    sw |= Sw.SET_POINT_ACK
                if self._target_reached():
                    sw |= Sw.TARGET_REACHED
                if self.internal_limit:
                    sw |= Sw.INTERNAL_LIMIT
        if self.following_error_flag:
            sw |= Sw.FOLLOWING_ERROR
        return int(sw)

    def _halted(self) -> bool:
        return bool(self.controlword & Cw.HALT)

    def _target_reached(self) -> bool:
        if self.velocity != 0 or not self.motion.done(self.last_update_s):
            return False
        if self._halted():
            return True  # CiA 402: with halt, "target reached" means velocity 0
        return self.target is None or abs(self.actual - self.target) <= POSITION_WINDOW_COUNTS

    def _controlword(self, cw: int, now: float) -> None:
        old = self.controlword
        self.controlword = cw
        low = cw & 0x8F
        st = self.state
        if st == S.FAULT:
            if cw & Cw.FAULT_RESET and not old & Cw.FAULT_RESET:
                self.state = S.SWITCH_ON_DISABLED
                self.fault_code = 0
                self.following_error_flag = False
                self._emcy(0)
            return
        if st == S.FAULT_REACTION_ACTIVE:
            return
        if cw & 0x82 == 0x00:  # disable voltage
            if st in (S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE):
                self._stop_now(now)
            self.state = S.SWITCH_ON_DISABLED
            return
        if cw & 0x86 == 0x02:  # quick stop
            if st == S.OPERATION_ENABLED:
                self.state = S.QUICK_STOP_ACTIVE
                self._ramp_down(now, self.values[(0x6085, 0)])
                self.stop_requested_s = now
            elif st in (S.READY_TO_SWITCH_ON, S.SWITCHED_ON):
                self.state = S.SWITCH_ON_DISABLED
            return
        if cw & 0x87 == 0x06:  # shutdown
            if st in (S.SWITCH_ON_DISABLED, S.SWITCHED_ON, S.OPERATION_ENABLED):
                if st == S.OPERATION_ENABLED:
                    self._stop_now(now)
                self.state = S.READY_TO_SWITCH_ON
            return
        if low == 0x07:  # switch on / disable operation
            if st == S.READY_TO_SWITCH_ON:
                self.state = S.SWITCHED_ON
            elif st == S.OPERATION_ENABLED:
                self._stop_now(now)
                self.state = S.SWITCHED_ON
            return
        if low == 0x0F:  # enable operation
            if st == S.SWITCHED_ON:
                self.state = S.OPERATION_ENABLED
                self.motion = _Motion(now, self.actual)
                self.target = self.actual
            elif st == S.QUICK_STOP_ACTIVE:
                pass  # option 2 leaves quick stop only through switch-on disabled
            elif st == S.OPERATION_ENABLED:
                self._operate(old, cw, now)

    def _operate(self, old: int, cw: int, now: float) -> None:
        mode = self.values[(0x6060, 0)]
        rising = bool(cw & Cw.NEW_SET_POINT and not old & Cw.NEW_SET_POINT)
        if not cw & Cw.NEW_SET_POINT:
            self.ack = False  # the acknowledge follows bit 4 down, whatever the mode
        if mode == OpMode.HOMING:
            if cw & Cw.HALT and not old & Cw.HALT and self.homing:
                # CiA 402 homing mode, bit 8: halt stops the axle with the homing acceleration;
                # the homing is abandoned (not attained) and needs a new start.
                self.homing = False
                self.stop_requested_s = now
                self._ramp_down(now, float(max(1, self.values[(0x609A, 0)])))
            elif rising and not self.homing and not cw & Cw.HALT:
                self._start_homing(now)
            return
        if mode != OpMode.PROFILE_POSITION:
            return
        halt_on, halt_off = cw & Cw.HALT and not old & Cw.HALT, old & Cw.HALT and not cw & Cw.HALT
        if rising:
            if self.fault_on_next_set_point is not None:
                code, self.fault_on_next_set_point = self.fault_on_next_set_point, None
                self.fault(code, now)
                return
            target = float(self.values[(0x607A, 0)])
            if cw & Cw.ABSOLUTE_RELATIVE:
                target += self.target if self.target is not None else self.actual
            low, high = self.values[(0x607D, 1)], self.values[(0x607D, 2)]
            self.internal_limit = not low <= target <= high
            target = min(max(target, low), high)
            self.ack = True
            speed = float(self.values[(0x6081, 0)])
            if cw & Cw.CHANGE_IMMEDIATELY or self.motion.done(now):
                self.target = target
                if not cw & Cw.HALT:
                    self._plan_to(target, speed, now)
            else:
                self.pending = (target, speed)
        if halt_on:
            self.stop_requested_s = now
            self._ramp_down(now, self._halt_decel())
        elif halt_off and self.target is not None:
            self._plan_to(self.target, float(self.values[(0x6081, 0)]), now)

    def _halt_decel(self) -> float:
        option = self.values[(0x605D, 0)]
        return float(self.values[(0x6085, 0)] if option == 2 else self.values[(0x6084, 0)])

    # --- motion ----------------------------------------------------------------------------------
    def _plan_to(self, target: float, speed: float, now: float) -> None:
        pos, vel = self.motion.position(now), self.motion.velocity(now)
        accel = float(max(1, self.values[(0x6083, 0)]))
        speed = max(1.0, speed)
        segments: list[Segment] = []
        if vel != 0.0:
            ramp = _Ramp(pos, vel, float(max(1, self.values[(0x6084, 0)])))
            segments.append(ramp)
            pos = ramp.end
        segments.append(_Profile(Trapezoid.plan(pos, target, speed, accel)))
        self.motion = _Motion(now, pos, segments)

    def _ramp_down(self, now: float, decel: float) -> None:
        pos, vel = self.motion.position(now), self.motion.velocity(now)
        self.motion = _Motion(now, pos, [_Ramp(pos, vel, max(1.0, decel))] if vel else [])
        self.stop_done_s = self.motion.end_time

    def _stop_now(self, now: float) -> None:
        self.motion = _Motion(now, self.actual)

    def fault(self, code: int, now: float) -> None:
        """Enter fault reaction (quick-stop ramp), then fault; send the EMCY."""
        if self.state in (S.FAULT, S.FAULT_REACTION_ACTIVE):
            return
        self.fault_code = code
        self.following_error_flag = code == EMCY_FOLLOWING_ERROR
        self.homing = False
        if self.state in (S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE):
            self._ramp_down(now, float(self.values[(0x6085, 0)]))
            self.state = S.FAULT_REACTION_ACTIVE
        else:
            self.state = S.FAULT
        self._emcy(code)

    def _start_homing(self, now: float) -> None:
        method = self.values[(0x6098, 0)]
        self.homing_attained = self.homing_error = False
        if method == HOMING_CURRENT_POSITION:
            self._homed_here(now)
            return
        if method not in (HOMING_NEGATIVE_SWITCH, HOMING_POSITIVE_SWITCH):
            self.homing_error = True
            return
        self.homing = True
        self.trigger_mm = self.p.switch_mm + self.rng.gauss(0.0, self.p.switch_sd_mm)
        speed = float(max(1, self.values[(0x6099, 1)]))
        accel = float(max(1, self.values[(0x609A, 0)]))
        here = self.motion.position(now)
        segments: list[Segment] = []
        if self.switch_active() and not self.external_switch:
            clear = here + SWITCH_CLEAR_MM * self.p.counts_per_mm
            segments.append(_Profile(Trapezoid.plan(here, clear, speed, accel)))
            here = clear
        trigger = self._counts_at(self.trigger_mm - self.transmission_error_mm)
        segments.append(_Profile(Trapezoid.plan(here, trigger, speed, accel)))
        self.motion = _Motion(now, self.motion.position(now), segments)
        self.homing_phase = len(segments)
        self.switch_was_active = self.switch_active()

    def _homed_here(self, now: float) -> None:
        offset = self.values[(0x607C, 0)]
        here_mm = self.physical_mm - self.transmission_error_mm
        self.actual = self.last_actual = float(offset)
        self.zero_mm = here_mm - self.p.sign * offset / self.p.counts_per_mm
        self.motion = _Motion(now, float(offset))
        self.target = float(offset)
        self.homing = False
        self.homing_attained = True

    # --- time ------------------------------------------------------------------------------------
    def update(self, now: float) -> None:
        """Advance the physics to ``now`` and raise whatever faults that produces."""
        dt = now - self.last_update_s
        if dt < 0:
            return
        self.last_update_s = now
        moving_states = (S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE, S.FAULT_REACTION_ACTIVE)
        demand = self.motion.position(now) if self.state in moving_states else self.actual
        before = self.actual
        if not self.blocked:
            step = self.p.max_speed_mm_s * self.p.counts_per_mm * dt
            self.actual += min(max(demand - self.actual, -step), step)
        if self.actual == demand and self.state in moving_states:
            self.velocity = self.motion.velocity(now)  # tracking: the profile's own velocity
        elif dt > 0:
            self.velocity = (self.actual - before) / dt
        self.last_actual = self.actual
        if self.state in moving_states:
            self._check_following(demand, now)
        self._check_switch(now)
        if self.state == S.QUICK_STOP_ACTIVE and self.motion.done(now) and self.velocity == 0:
            self.state = S.SWITCH_ON_DISABLED
        if self.state == S.FAULT_REACTION_ACTIVE and self.motion.done(now):
            self.state = S.FAULT
        if self.state == S.OPERATION_ENABLED and self.motion.done(now):
            self._motion_finished(now)

    def _check_following(self, demand: float, now: float) -> None:
        window = self.values[(0x6065, 0)]
        if self.state == S.OPERATION_ENABLED and window and abs(demand - self.actual) > window:
            self.fault(EMCY_MOTOR_BLOCKED if self.blocked else EMCY_FOLLOWING_ERROR, now)

    def _check_switch(self, now: float) -> None:
        active = self.switch_active()
        rising = active and not self.switch_was_active
        self.switch_was_active = active
        if self.homing:
            if rising or (active and self.motion.done(now)):
                self._homed_here(now)
            return
        if rising and self.state == S.OPERATION_ENABLED:
            self.fault(EMCY_END_STOP, now)
            if self.on_end_stop is not None:
                self.on_end_stop(self)

    def _motion_finished(self, now: float) -> None:
        if self.homing:
            # The search ended without the switch: homing error (sensor missing or blocked).
            self.homing = False
            self.homing_error = True
            return
        if self.pending is not None:
            target, speed = self.pending
            self.pending = None
            self.target = target
            self._plan_to(target, speed, now)
            return
        if self.motion.segments and not self._halted():
            # A move ended: the transmission settles somewhere new (backlash, belt compliance).
            self.transmission_error_mm = self.rng.gauss(0.0, self.p.transmission_sd_mm)
            self.motion = _Motion(now, self.motion.position(now))
