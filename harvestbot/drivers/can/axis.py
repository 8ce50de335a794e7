"""One CiA 402 axis seen from the controller: its configuration over SDO, the power state machine
(shutdown, switch on, enable operation, quick stop, fault, fault reset), homing, and the
profile-position set-point handshake, all driven by RPDOs and observed through the 40 Hz TPDOs.

Handshakes wait for a statusword from a SYNC sent *after* the command (``_fresh``): frames are
ordered on the bus and the drive handles our RPDO before that SYNC, so the status cannot be stale.

Units: millimetres in the arm frame outside, encoder counts on the wire. A drive counts from its
home end-stop: ``counts = sign * (mm - home_mm) * counts_per_mm`` with ``sign`` +1 when the axis
homes to its minimum (arm 1 x, y, z) and -1 when it homes to its maximum (arm 2 x), so every drive
homes towards its negative limit switch (method 17) and works in non-negative counts.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from harvestbot.config.models import AxisConfig, CanConfig, MotionConfig
from harvestbot.core.errors import DeviceError, DeviceTimeout
from harvestbot.drivers.can import codec, od
from harvestbot.drivers.can.codec import Cia402State, Cw, OpMode, Sw
from harvestbot.drivers.can.network import CanNetwork

#: Drives change power state within milliseconds; 20 SYNC periods leaves room for a busy bus.
STATE_CHANGE_TIMEOUT_S = 0.5
#: The set-point acknowledge comes with the next TPDO; 20 SYNC periods as above.
SET_POINT_ACK_TIMEOUT_S = 0.5
#: Homing extra time on top of the stroke at homing speed (acceleration, the slow zero search).
HOMING_MARGIN_S = 3.0
#: An axis counts as at its target within this distance (the drive's position window is finer).
POSITION_WINDOW_MM = 0.5
#: The quick-stop ramp (also used by halt) in mm/s^2: 600 mm/s stops in 20 ms (pause <= 50 ms).
QUICK_STOP_DECELERATION_MM_S2 = 30_000.0
#: A wait never times out before this much wire time (real time on the robot; simulated time when
#: the whole wire is simulated on a VirtualClock): handshakes cross the wire, whose latency
#: does not shrink when the simulated clock runs faster than real time, and a loaded controller
#: PC (perception, the console) can stall the loop for a second without the drive being at fault.
WIRE_LATENCY_FLOOR_S = 2.0
#: Software limits on the drive sit this far outside the configured workspace.
SOFT_LIMIT_MARGIN_MM = 5.0

#: EMCY codes that mean "blocked" (what ``unblock`` clears): end-stop trip and stall.
BLOCKAGE_CODES = frozenset({0xFF10, 0x7121})


class Cia402Axis:
    """The controller side of one drive. Frame handlers run in the network's reader task."""

    def __init__(
        self,
        network: CanNetwork,
        device: str,
        axis_name: str | None,
        config: AxisConfig,
        motion: MotionConfig,
        can_config: CanConfig,
    ) -> None:
        self.network = network
        self.clock = network.clock
        self.device = device
        self.axis_name = axis_name
        self.config = config
        self.motion = motion
        self.can_config = can_config
        self.node_id = config.node_id
        self.sign = 1 if config.home_mm <= (config.min_mm + config.max_mm) / 2 else -1
        self.counts_per_mm = config.counts_per_mm
        # Live state from the TPDOs.
        self.statusword = 0
        self.mode_display = 0
        self.position_counts = 0
        self.velocity_counts_s = 0
        self.digital_inputs = 0
        self.status_cycle = -1
        self.complete_cycle = -1
        self.status_wall_s = 0.0
        #: Clock time of the SYNC the latest complete status answers (when the drive sampled it).
        self.sampled_s: float | None = None
        # What we know beyond the statusword.
        self.fault_code: int | None = None
        self.fault_reason: str | None = None
        self.stopped_reason: str | None = None  # quick stop: needs reset, not a drive fault
        self.offline = False
        self.needs_configure = False
        self.homed = False
        self.halted = False
        self.target_counts: int | None = None
        self.last_direction = 0
        self._cw = 0
        self._mode = int(OpMode.PROFILE_POSITION)
        self._waiters: set[asyncio.Future[None]] = set()
        self.listeners: list[Callable[[Cia402Axis], None]] = []
        #: Called (in the reader task) the moment a fault, a lost heartbeat or a restart is seen.
        self.fault_listeners: list[Callable[[Cia402Axis], None]] = []
        self.link = network.add_node(self.node_id, device, axis_name)
        network.on_frame(codec.TPDO1_BASE + self.node_id, self._on_tpdo1)
        network.on_frame(codec.TPDO2_BASE + self.node_id, self._on_tpdo2)
        network.on_emcy(self.node_id, self._on_emcy)
        network.on_heartbeat_lost(self._on_lost)
        network.on_bootup(self._on_bootup)
        network.on_tick(self._wake)

    # --- units -----------------------------------------------------------------------------------
    def mm_to_counts(self, mm: float) -> int:
        """Arm-frame mm to drive counts."""
        return round(self.sign * (mm - self.config.home_mm) * self.counts_per_mm)

    def counts_to_mm(self, counts: float) -> float:
        """Drive counts to arm-frame mm."""
        return self.config.home_mm + self.sign * counts / self.counts_per_mm

    @property
    def position_mm(self) -> float:
        """Latest reported position in the arm frame."""
        return self.counts_to_mm(self.position_counts)

    @property
    def velocity_mm_s(self) -> float:
        """Latest reported signed velocity in the arm frame."""
        return self.sign * self.velocity_counts_s / self.counts_per_mm

    @property
    def state(self) -> Cia402State | None:
        """CiA 402 state from the latest statusword (None before the first one)."""
        if self.status_cycle < 0:
            return None
        try:
            return codec.state_of(self.statusword)
        except codec.FrameError:
            return None

    @property
    def faulted(self) -> bool:
        """True while the drive is in fault, offline, or we lost it: only reset may be sent."""
        return self.fault_reason is not None

    @property
    def blocked(self) -> bool:
        """True when the fault is an end-stop trip or a stall (``unblock`` may clear it)."""
        return self.fault_code in BLOCKAGE_CODES

    def at_target(self) -> bool:
        """The drive reports target reached, not halted, and sits within the window of it."""
        if self.target_counts is None or self.halted:
            return False
        window = POSITION_WINDOW_MM * self.counts_per_mm
        return bool(self.statusword & Sw.TARGET_REACHED) and (
            abs(self.position_counts - self.target_counts) <= window
        )

    def error(self, reason: str) -> DeviceError:
        """A DeviceError naming this device and axis."""
        return DeviceError(self.device, reason, axis=self.axis_name)

    # --- frame handlers (reader task) ------------------------------------------------------------
    def _on_tpdo1(self, frame: codec.Frame, wall_s: float) -> None:
        self.statusword, self.mode_display, self.position_counts = codec.decode_tpdo1(frame)
        self.status_cycle = self.network.cycle
        state = self.state
        if state in (Cia402State.FAULT, Cia402State.FAULT_REACTION_ACTIVE) and not self.faulted:
            self.fault_reason = "drive fault (no EMCY received)"
            self._fault_seen()
        self._wake()

    def _on_tpdo2(self, frame: codec.Frame, wall_s: float) -> None:
        # TPDO2 is the last frame a drive sends per SYNC: the axis' status is complete.
        self.velocity_counts_s, self.digital_inputs = codec.decode_tpdo2(frame)
        self.complete_cycle = self.network.cycle
        self.status_wall_s = wall_s
        self.sampled_s = self.network.sync_s
        for listener in self.listeners:
            listener(self)

    def _on_emcy(self, emcy: codec.Emergency) -> None:
        if emcy.error_code == 0:
            return
        self.fault_code = emcy.error_code
        self.fault_reason = codec.emcy_text(emcy.error_code)
        self._fault_seen()
        self._wake()

    def _on_lost(self, node_id: int) -> None:
        if node_id == self.node_id:
            self.offline = True
            self.fault_reason = "no heartbeat (drive silent or disconnected)"
            self.fault_code = None
            self._fault_seen()
            self._wake()

    def _on_bootup(self, node_id: int) -> None:
        if node_id == self.node_id:
            self.fault_reason = "drive restarted (boot-up seen): reset needed"
            self.fault_code = None
            self.needs_configure = True
            self.homed = False
            self._fault_seen()
            self._wake()

    def _fault_seen(self) -> None:
        for listener in self.fault_listeners:
            listener(self)

    def age_s(self, now_s: float) -> float:
        """How old the latest complete status is at clock time ``now_s`` (inf before one)."""
        return float("inf") if self.sampled_s is None else max(0.0, now_s - self.sampled_s)

    def _wake(self) -> None:
        for fut in self._waiters:
            if not fut.done():
                fut.set_result(None)
        self._waiters.clear()

    # --- waiting ---------------------------------------------------------------------------------
    async def _wait(
        self,
        done: Callable[[], bool],
        timeout_s: float | Callable[[], float],
        what: str,
        *,
        allow_fault: bool = False,
    ) -> None:
        """Wait until ``done()``; DeviceError on a fault, DeviceTimeout after ``timeout_s`` of
        clock time (a callable gives a moving deadline, e.g. paused time not counted)."""
        start = self.clock.now()
        wire = self.network.wire_clock
        start_wire = wire.now()
        loop = asyncio.get_running_loop()
        while True:
            if not allow_fault and self.faulted:
                raise self.error(self.fault_reason or "fault")
            if not allow_fault and self.stopped_reason is not None:
                raise self.error(f"{self.stopped_reason}; reset needed")
            if done():
                return
            limit = timeout_s() if callable(timeout_s) else timeout_s
            late = self.clock.now() - start > limit
            if late and wire.now() - start_wire > WIRE_LATENCY_FLOOR_S:
                raise DeviceTimeout(
                    self.device, f"{what}: not done within {limit:.2f} s", axis=self.axis_name
                )
            fut: asyncio.Future[None] = loop.create_future()
            self._waiters.add(fut)
            try:
                await fut
            finally:
                self._waiters.discard(fut)

    def _fresh(self, after_cycle: int) -> Callable[[], bool]:
        return lambda: self.status_cycle > after_cycle

    # --- sending ---------------------------------------------------------------------------------
    def _send_cw(self, controlword: int, *, reset: bool = False) -> int:
        """Send controlword + mode (RPDO1); refuses anything but reset on a faulted axis.
        Returns the SYNC cycle at which it was queued."""
        if self.faulted and not reset:
            raise self.error(f"refused: axis is faulted ({self.fault_reason}); reset first")
        self._cw = controlword
        self.network.send(codec.encode_rpdo1(self.node_id, controlword, self._mode))
        return self.network.cycle

    def _motion_bits(self) -> int:
        return codec.CW_ENABLE_OPERATION | (Cw.HALT if self.halted else 0)

    def _check_can_move(self) -> None:
        if self.faulted:
            raise self.error(f"axis is faulted ({self.fault_reason}); reset first")
        if self.stopped_reason is not None:
            raise self.error(f"{self.stopped_reason}; reset first")
        if self.state != Cia402State.OPERATION_ENABLED:
            raise self.error(f"not enabled (state {self.state.name if self.state else 'unknown'})")

    # --- configuration ---------------------------------------------------------------------------
    async def configure(self) -> None:
        """Check the drive is CiA 402 and write our PDO mapping and parameters over SDO
        (the drive must be pre-operational)."""
        n = self.node_id
        device_type = codec.unpack_value(await self.network.sdo_read(n, 0x1000, 0), signed=False)
        if device_type & 0xFFFF != od.DEVICE_TYPE_402 & 0xFFFF:
            raise self.error(f"not a CiA 402 drive (device type 0x{device_type:08X})")
        cpm = self.counts_per_mm
        c = self.config
        stroke_counts = round((c.max_mm - c.min_mm) * cpm)
        margin = round(SOFT_LIMIT_MARGIN_MM * cpm)
        home_end = c.min_mm if self.sign > 0 else c.max_mm
        first = round(abs(home_end - c.home_mm) * cpm)  # counts of the nearest limit
        hb_ms = max(1, round(self.can_config.heartbeat_period_s * 1000))
        consume_ms = max(1, round(self.can_config.heartbeat_timeout_s * 1000))
        accel = round(self.motion.acceleration_mm_s2 * cpm)
        writes = [
            *od.pdo_mapping_writes(n),
            od.write_for(od.PRODUCER_HEARTBEAT, hb_ms),
            od.write_for(
                od.CONSUMER_HEARTBEAT_1,
                od.consumer_heartbeat_value(self.can_config.controller_node_id, consume_ms),
            ),
            od.write_for(od.QUICK_STOP_OPTION, od.QUICK_STOP_OPTION_RAMP_THEN_DISABLE),
            od.write_for(od.HALT_OPTION, od.HALT_OPTION_QUICK_STOP_RAMP),
            od.write_for(od.QUICK_STOP_DECELERATION, round(QUICK_STOP_DECELERATION_MM_S2 * cpm)),
            od.write_for(od.PROFILE_ACCELERATION, accel),
            od.write_for(od.PROFILE_DECELERATION, accel),
            od.write_for(od.FOLLOWING_ERROR_WINDOW, round(c.following_error_mm * cpm)),
            od.write_for(od.HOMING_METHOD, c.homing_method),
            od.write_for(od.HOMING_SPEED_SEARCH, round(c.homing_speed_mm_s * cpm)),
            od.write_for(od.HOMING_SPEED_ZERO, max(1, round(c.homing_speed_mm_s * cpm / 5))),
            od.write_for(od.HOMING_ACCELERATION, accel),
            od.write_for(od.HOME_OFFSET, -round(c.home_switch_offset_mm * cpm)),
            od.write_for(od.SOFTWARE_LIMIT_MIN, min(first, 0) - margin),
            od.write_for(od.SOFTWARE_LIMIT_MAX, first + stroke_counts + margin),
        ]
        for index, sub, data in writes:
            await self.network.sdo_write(n, index, sub, data)

    # --- power state machine ---------------------------------------------------------------------
    async def _step(self, controlword: int, want: Cia402State, *, reset: bool = False) -> None:
        sent = self._send_cw(controlword, reset=reset)
        fresh = self._fresh(sent)
        await self._wait(
            lambda: fresh() and self.state == want,
            STATE_CHANGE_TIMEOUT_S,
            f"state change to {want.name}",
            allow_fault=reset,
        )

    async def enable(self) -> None:
        """Shutdown -> switch on -> enable operation (from switch-on disabled)."""
        if self.state == Cia402State.OPERATION_ENABLED and not self.faulted:
            return
        self._mode = int(OpMode.PROFILE_POSITION)
        self.halted = False
        await self._step(codec.CW_SHUTDOWN, Cia402State.READY_TO_SWITCH_ON)
        await self._step(codec.CW_SWITCH_ON, Cia402State.SWITCHED_ON)
        await self._step(codec.CW_ENABLE_OPERATION, Cia402State.OPERATION_ENABLED)

    async def fault_reset(self) -> None:
        """Fault reset (rising edge of bit 7) until switch-on disabled; clears our fault record."""
        if self.offline and self.link.online:
            self.offline = False
        if self.offline:
            raise self.error("cannot reset: no heartbeat from the drive")
        self._send_cw(codec.CW_DISABLE_VOLTAGE, reset=True)
        await self._step(codec.CW_FAULT_RESET, Cia402State.SWITCH_ON_DISABLED, reset=True)
        self._send_cw(codec.CW_DISABLE_VOLTAGE, reset=True)
        self.fault_reason = None
        self.fault_code = None
        self.stopped_reason = None
        self.target_counts = None

    async def recover(self) -> None:
        """Whatever it takes to get back to operation enabled: reconfigure a drive that
        restarted, fault reset, re-enable. Homing is lost."""
        if self.needs_configure:
            self.network.nmt(codec.NmtCommand.ENTER_PRE_OPERATIONAL, self.node_id)
            await self.configure()
            self.network.nmt(codec.NmtCommand.START, self.node_id)
            self.needs_configure = False
        if (
            self.faulted
            or self.stopped_reason is not None
            or (self.state != Cia402State.OPERATION_ENABLED)
        ):
            await self.fault_reset()
            await self.enable()
        self.homed = False

    def quick_stop(self) -> None:
        """Quick stop (bit 2 low): the drive ramps down and goes switch-on disabled."""
        self.stopped_reason = "quick stop"
        self.target_counts = None
        self.network.send(codec.encode_rpdo1(self.node_id, codec.CW_QUICK_STOP, self._mode))
        self._wake()

    def disable(self) -> None:
        """Disable voltage (used on shutdown: the drive stops and de-energises)."""
        self.network.send(codec.encode_rpdo1(self.node_id, codec.CW_DISABLE_VOLTAGE, self._mode))

    def set_halt(self, halt: bool) -> None:
        """Set or clear the halt bit (pause / continue); a halted move resumes on clear."""
        self.halted = halt
        if self.faulted or self.state != Cia402State.OPERATION_ENABLED:
            return
        self._send_cw(self._motion_bits())
        self._wake()

    # --- homing ----------------------------------------------------------------------------------
    async def home(self) -> None:
        """Homing (mode 6, the configured method), then back to profile position."""
        self._check_can_move()
        self.homed = False
        c = self.config
        timeout = (c.max_mm - c.min_mm) / c.homing_speed_mm_s * 1.5 + HOMING_MARGIN_S
        self._mode = int(OpMode.HOMING)
        sent = self._send_cw(codec.CW_ENABLE_OPERATION)
        fresh = self._fresh(sent)
        await self._wait(
            lambda: fresh() and self.mode_display == OpMode.HOMING,
            STATE_CHANGE_TIMEOUT_S,
            "switch to homing mode",
        )
        sent = self._send_cw(codec.CW_ENABLE_OPERATION | Cw.NEW_SET_POINT)
        fresh = self._fresh(sent)
        done = int(Sw.SET_POINT_ACK | Sw.TARGET_REACHED)

        def finished() -> bool:
            if fresh() and self.statusword & Sw.FOLLOWING_ERROR:
                raise self.error("homing error reported by the drive")
            return fresh() and self.statusword & done == done

        await self._wait(finished, timeout, "homing")
        self._mode = int(OpMode.PROFILE_POSITION)
        sent = self._send_cw(codec.CW_ENABLE_OPERATION)
        fresh = self._fresh(sent)
        await self._wait(
            lambda: fresh() and self.mode_display == OpMode.PROFILE_POSITION,
            STATE_CHANGE_TIMEOUT_S,
            "switch to profile position",
        )
        self.target_counts = self.position_counts
        # Homing stops on the switch, just outside the workspace: step in to home_mm.
        await self.start_move(c.home_mm, c.homing_speed_mm_s)
        step_s = c.home_switch_offset_mm / c.homing_speed_mm_s * 3 + STATE_CHANGE_TIMEOUT_S
        await self.wait_arrived(lambda: step_s)
        self.homed = True

    # --- profile position ------------------------------------------------------------------------
    async def start_move(self, target_mm: float, speed_mm_s: float) -> None:
        """Send a set-point with change-immediately and complete the handshake (bit 4 up, wait
        for set-point acknowledge, bit 4 down). Returns once the drive has taken it."""
        self._check_can_move()
        counts = self.mm_to_counts(target_mm)
        velocity = max(1, round(abs(speed_mm_s) * self.counts_per_mm))
        if self.statusword & Sw.SET_POINT_ACK:
            # The drive must have seen bit 4 low since the last set-point (say it again).
            self._send_cw(self._motion_bits())
            await self._wait(
                lambda: not self.statusword & Sw.SET_POINT_ACK,
                SET_POINT_ACK_TIMEOUT_S,
                "set-point acknowledge to clear",
            )
        self.last_direction = (counts > self.position_counts) - (counts < self.position_counts)
        self.target_counts = counts
        self.network.send(codec.encode_rpdo2(self.node_id, counts, velocity))
        sent = self._send_cw(self._motion_bits() | Cw.NEW_SET_POINT | Cw.CHANGE_IMMEDIATELY)
        fresh = self._fresh(sent)
        await self._wait(
            lambda: fresh() and bool(self.statusword & Sw.SET_POINT_ACK),
            SET_POINT_ACK_TIMEOUT_S,
            "set-point acknowledge",
        )
        self._send_cw(self._motion_bits())

    async def wait_arrived(self, timeout_s: Callable[[], float]) -> None:
        """Wait until the axis is at its target (DeviceError on a fault on the way)."""
        await self._wait(self.at_target, timeout_s, "move to target")
