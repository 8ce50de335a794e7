"""Every emulated drive of the robot on python-can's virtual bus, plus the bits of the world the
drives need: the collision frame on arm 2 that trips arm 1's x end-stop (section 6.1), external
stalls, and fault injection.

``async with EmulatedCanHardware.start(config, clock, hooks) as hw:`` starts one drive per axis
(arm x, y, z for each arm, the station) on ``config.can.channel``; the controller side then opens
its own bus on the same channel (``CanRobot.open``). The emulator has its own Bus instance and
reader (``drivers.can.reception.BusReader``), one reader task and one physics tick task.

Time: physics, heartbeat production and delayed frames run on ``clock``; the consumer of the
controller's heartbeat times out on ``wire_clock`` (real time unless given: a ScaledClock's
loop stalls are real). On a VirtualClock the emulator's bus is a ``LoopVirtualBus`` read on the
event loop (``loop_bus``, also on request) and its channel is a wire of the clock
(``loop_bus.channel_wire``): pass the same clock as ``wire_clock`` and give the controller a
``LoopVirtualBus`` too (``CanRobot.open(bus=...)``), and every frame is seen at the simulated
instant it was sent, whatever the machine's load.
"""

from __future__ import annotations

import asyncio
import contextlib
import random
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass

import can

from harvestbot.config.models import AxisConfig, RobotConfig
from harvestbot.core.clock import Clock, SystemClock, VirtualClock, Wire
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId, Axis
from harvestbot.drivers.can import codec
from harvestbot.drivers.can.reception import BusReader
from harvestbot.sim.can_emulator.drive import DriveEmulator, DriveParams
from harvestbot.sim.can_emulator.faults import FaultInjector
from harvestbot.sim.can_emulator.loop_bus import LoopVirtualBus, channel_wire

#: Physics tick of the emulator (clock seconds): end-stops, stalls and heartbeats are checked
#: at least this often (SYNCs and commands also advance it).
EMULATOR_TICK_S = 0.02

#: Transmission and end-stop repeatability (1 sd, mm) per axis kind, set so ISO 9283 RP is near
#: the paper's Figure 18 (RP ~ 2.6 sd for one axis): x rack and pinion, y belt, z ball screw.
NOISE_SD_MM = {
    "x": (0.042, 0.068),
    "y": (0.0042, 0.0116),
    "z": (0.0027, 0.0005),
    "station": (0.01, 0.02),
}


@dataclass
class WorldHooks:
    """What the simulated world tells the drives and hears from them (all optional).

    ``is_blocked(device, axis)``: True while something stops that axis (e.g. the gripper jammed on
    a berry too big for the mouth); ``on_end_stop(device, axis)``: an end-stop tripped outside
    homing. ``device`` is "arm1", "arm2" or "station"; ``axis`` "x", "y", "z" or None.
    """

    is_blocked: Callable[[str, str | None], bool] | None = None
    on_end_stop: Callable[[str, str | None], None] | None = None


def drive_params(
    config: RobotConfig, initial_mm: dict[str, float] | None = None
) -> dict[str, DriveParams]:
    """Physical parameters of every drive, keyed ``arm1.x`` ... ``station``."""
    out: dict[str, DriveParams] = {}
    initial = initial_mm or {}

    def make(name: str, kind: str, cfg: AxisConfig) -> DriveParams:
        sign = 1 if cfg.home_mm <= (cfg.min_mm + cfg.max_mm) / 2 else -1
        trans_sd, switch_sd = NOISE_SD_MM[kind]
        start = initial.get(name, (cfg.min_mm + cfg.max_mm) / 2)
        return DriveParams(
            node_id=cfg.node_id,
            name=name,
            counts_per_mm=cfg.counts_per_mm,
            sign=sign,
            switch_mm=cfg.home_mm - sign * cfg.home_switch_offset_mm,
            travel_min_mm=cfg.min_mm,
            travel_max_mm=cfg.max_mm,
            initial_mm=start,
            transmission_sd_mm=trans_sd,
            switch_sd_mm=switch_sd,
        )

    for arm in config.arms:
        for axis in ("x", "y", "z"):
            name = f"{arm.id.label}.{axis}"
            out[name] = make(name, axis, getattr(arm, axis))
    out["station"] = make("station", "station", config.punnet_station.axis)
    return out


class EmulatedCanHardware:
    """The drives of the arms and the punnet station, emulated on a virtual CAN bus."""

    def __init__(
        self,
        config: RobotConfig,
        clock: Clock,
        hooks: WorldHooks | None = None,
        *,
        seed: int = 0,
        initial_mm: dict[str, float] | None = None,
        wire_clock: Clock | None = None,
        loop_bus: bool | None = None,
    ) -> None:
        if config.can.interface != "virtual":
            raise ConfigurationError(
                "the drive emulator needs can.interface = 'virtual'", key="can.interface"
            )
        self.config = config
        self.clock = clock
        self.wire_clock: Clock = wire_clock or SystemClock()
        self.loop_bus = isinstance(clock, VirtualClock) if loop_bus is None else loop_bus
        self.hooks = hooks or WorldHooks()
        # Delayed frames wait on the simulated clock when it is virtual (real time moves it not).
        self.faults = FaultInjector(seed, clock if isinstance(clock, VirtualClock) else None)
        self.rng = random.Random(seed)
        self.bus: can.BusABC | None = None
        self.drives: dict[str, DriveEmulator] = {}
        self._by_node: dict[int, DriveEmulator] = {}
        for name, params in drive_params(config, initial_mm).items():
            drive = DriveEmulator(
                params,
                config.can.controller_node_id,
                self._sender(params.node_id),
                random.Random(self.rng.random()),
            )
            drive.on_end_stop = self._end_stop
            drive.wire_now = self.wire_clock.now
            self.drives[name] = drive
            self._by_node[params.node_id] = drive
        self._reader = can.AsyncBufferedReader()
        self._notifier: BusReader | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._wire: Wire | None = None
        self.frames_seen = 0
        #: When set, every frame a drive receives is appended here as (clock time, node, frame).
        self.record: list[tuple[float, int, codec.Frame]] | None = None

    # --- lifecycle -------------------------------------------------------------------------------
    @classmethod
    @contextlib.asynccontextmanager
    async def start(
        cls,
        config: RobotConfig,
        clock: Clock,
        hooks: WorldHooks | None = None,
        *,
        seed: int = 0,
        initial_mm: dict[str, float] | None = None,
        wire_clock: Clock | None = None,
        loop_bus: bool | None = None,
    ) -> AsyncIterator[EmulatedCanHardware]:
        """Power up every drive on the virtual channel; stop them on exit."""
        hw = cls(
            config,
            clock,
            hooks,
            seed=seed,
            initial_mm=initial_mm,
            wire_clock=wire_clock,
            loop_bus=loop_bus,
        )
        await hw._start()
        try:
            yield hw
        finally:
            await hw._stop()

    async def _start(self) -> None:
        channel = self.config.can.channel
        if self.loop_bus:
            self.bus = LoopVirtualBus(channel=channel)
        else:
            self.bus = can.Bus(interface="virtual", channel=channel)
        if isinstance(self.clock, VirtualClock):
            self._wire = channel_wire(self.clock, channel)
        loop = asyncio.get_running_loop()
        self._notifier = BusReader(self.bus, self._reader, loop)
        now = self.clock.now()
        for drive in self.drives.values():
            drive.boot(now)
        self._tasks = [
            asyncio.create_task(self._read_loop(), name="can-emulator-reader"),
            asyncio.create_task(self._tick_loop(), name="can-emulator-tick"),
        ]

    async def _stop(self) -> None:
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self.faults.cancel_delayed()
        if self._notifier is not None:
            self._notifier.stop()
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None
        if self._wire is not None and isinstance(self.clock, VirtualClock):
            self.clock.drop_wire(self._wire)
            self._wire = None

    # --- wire ------------------------------------------------------------------------------------
    def _sender(self, node_id: int) -> Callable[[codec.Frame], None]:
        def send(frame: codec.Frame) -> None:
            if self.bus is None:
                return
            delay = self.faults.outgoing(node_id, frame)
            if delay is None:
                return
            msg = can.Message(arbitration_id=frame.cob_id, data=frame.data, is_extended_id=False)
            if delay > 0:
                self.faults.later(delay, lambda: self._raw_send(msg))
            else:
                self._raw_send(msg)

        return send

    def _raw_send(self, msg: can.Message) -> None:
        if self.bus is None:
            return
        with contextlib.suppress(can.CanError):
            self.bus.send(msg)

    def send_error_frames(self, count: int) -> None:
        """Put ``count`` error frames on the bus (a noisy wire, a babbling node)."""
        for _ in range(count):
            self._raw_send(can.Message(is_error_frame=True, arbitration_id=0, data=b""))

    async def _read_loop(self) -> None:
        while True:
            msg = await self._reader.get_message()
            if msg.is_error_frame or msg.is_extended_id or msg.is_remote_frame:
                continue
            self.frames_seen += 1
            try:
                frame = codec.Frame(msg.arbitration_id, bytes(msg.data))
            except codec.FrameError:
                continue
            now = self.clock.now()
            for drive in self._recipients(frame):
                if self.faults.incoming(drive.node, frame):
                    if self.record is not None:
                        self.record.append((now, drive.node, frame))
                    drive.handle(frame, now)

    def _recipients(self, frame: codec.Frame) -> list[DriveEmulator]:
        node = frame.node_id
        function = frame.function
        if function in (codec.SDO_RX_BASE, codec.RPDO1_BASE, codec.RPDO2_BASE) and node:
            drive = self._by_node.get(node)
            return [drive] if drive is not None else []
        return list(self.drives.values())

    async def _tick_loop(self) -> None:
        while True:
            await self.clock.sleep(EMULATOR_TICK_S)
            self.tick(self.clock.now())

    def tick(self, now: float) -> None:
        """Advance every drive: world inputs, physics, heartbeats produced and consumed."""
        self._collision_frame()
        for name, drive in self.drives.items():
            device, _, axis = name.partition(".")
            blocked = self.faults.is_stalled(drive.node)
            if self.hooks.is_blocked is not None:
                blocked = blocked or self.hooks.is_blocked(device, axis or None)
            drive.blocked = blocked
            drive.update(now)
            self._heartbeats(drive, now)

    def _heartbeats(self, drive: DriveEmulator, now: float) -> None:
        period_ms = drive.values[(0x1017, 0)]
        if period_ms and now - drive.last_heartbeat_s >= period_ms / 1000:
            drive.last_heartbeat_s = now
            drive.send(codec.encode_heartbeat(drive.node, drive.nmt))
        consumer = drive.values[(0x1016, 1)]
        timeout_ms = consumer & 0xFFFF
        seen = drive.controller_seen_s
        late = seen is not None and self.wire_clock.now() - seen > timeout_ms / 1000
        if consumer and timeout_ms and late:
            drive.controller_seen_s = None  # one event per loss, as CiA 301 specifies
            drive.fault(0x8130, now)

    def _collision_frame(self) -> None:
        one, two = self.drives.get("arm1.x"), self.drives.get("arm2.x")
        if one is None or two is None:
            return
        gap = two.physical_mm - one.physical_mm
        one.external_switch = gap < self.config.rail.collision_frame_mm

    def _end_stop(self, drive: DriveEmulator) -> None:
        if self.hooks.on_end_stop is not None:
            device, _, axis = drive.p.name.partition(".")
            self.hooks.on_end_stop(device, axis or None)

    # --- what the world reads --------------------------------------------------------------------
    def drive(self, device: str | ArmId, axis: Axis | str | None = None) -> DriveEmulator:
        """The emulator of one axis (``drive(ArmId.ARM1, Axis.X)``, ``drive("station")``)."""
        label = device.label if isinstance(device, ArmId) else device
        name = label if axis is None else f"{label}.{Axis(axis).value}"
        try:
            return self.drives[name]
        except KeyError:
            raise ConfigurationError(f"no emulated drive {name!r}", key="arms") from None

    def axis_position_mm(self, arm: ArmId, axis: Axis | str) -> float:
        """Where an axis really is (arm frame, mm), brought up to the clock's now."""
        d = self.drive(arm, axis)
        d.update(self.clock.now())
        return d.physical_mm

    def gripper_position(self, arm: ArmId) -> Vec3:
        """The arm's tool point in the arm frame (mm)."""
        return Vec3(*(self.axis_position_mm(arm, a) for a in (Axis.X, Axis.Y, Axis.Z)))

    def station_position_mm(self) -> float:
        """The punnet station's height (mm)."""
        d = self.drive("station")
        d.update(self.clock.now())
        return d.physical_mm

    def set_stall(self, device: str | ArmId, axis: Axis | str | None, stalled: bool) -> None:
        """Block (or free) one axis from outside, e.g. the gripper jammed on a berry."""
        self.faults.stall(self.drive(device, axis).node, stalled)
