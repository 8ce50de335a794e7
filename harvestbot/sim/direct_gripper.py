"""A simulated gripper without the wire, for the fast evaluation path.

It behaves like ``SerialGripper`` talking to the firmware emulator (``sim.gripper_fw``) — the same
world callbacks, the same errors (emitters off, mouth closed), the same cut verification by what
the IR sensors see afterwards, the same section estimate — but calls the ``GripperWorld``
directly and waits on the injected Clock, so it runs under a VirtualClock faster than real time.
The Gripper contract suite (tests/contract/test_gripper_contract.py) holds the two equal.
"""

from __future__ import annotations

from collections.abc import AsyncGenerator

from harvestbot.config import GripperConfig, MotionConfig
from harvestbot.core.clock import Clock, SystemClock
from harvestbot.core.errors import DeviceError
from harvestbot.core.ir_section import (
    Distances3,
    MouthGeometry,
    estimate_section,
    fill_fraction,
)
from harvestbot.core.types import IrReading, PunnetReading
from harvestbot.sim.gripper_fw import MAX_STREAM_HZ, SUNLIGHT_MAX_RAW, FirmwareTiming
from harvestbot.sim.gripper_world import GripperWorld

#: Wire resolution the serial gripper reports at; kept so both implementations agree exactly.
DISTANCE_LSB_MM = 0.1


def _quantise(d: float | None) -> float | None:
    return None if d is None else round(d / DISTANCE_LSB_MM) * DISTANCE_LSB_MM


class DirectGripper:
    """``harvestbot.devices.Gripper`` on a ``GripperWorld``, actions timed on ``clock``."""

    def __init__(
        self,
        world: GripperWorld,
        *,
        device: str = "gripper",
        config: GripperConfig | None = None,
        timing: FirmwareTiming | None = None,
        clock: Clock | None = None,
    ) -> None:
        cfg = config or GripperConfig()
        self.world = world
        self.device = device
        self.timing = timing or FirmwareTiming.from_config(cfg, MotionConfig(), boot_s=0.0)
        self.clock: Clock = clock or SystemClock()
        self.geometry = MouthGeometry(cfg.mouth_diameter_mm, cfg.ir_angles_deg, cfg.ir_range_mm)
        self._fill = (cfg.fill_empty_mm, cfg.fill_full_mm)
        self.emitters_on = True
        self.fingers_open = True
        self.clamps_open = False
        self._streaming = False
        self._closed = False
        # Power-on: the servos go to their start positions, as the firmware does at boot.
        world.on_fingers(True)
        world.on_clamps(False)

    def _check_open(self) -> None:
        if self._closed:
            raise DeviceError(self.device, "driver is closed")

    def _reading(self, distances: Distances3) -> IrReading:
        q: Distances3 = (_quantise(distances[0]), _quantise(distances[1]), _quantise(distances[2]))
        est = estimate_section(q, self.geometry)
        return IrReading(
            distances_mm=q,
            centroid_mm=None if est is None else est.centroid_mm,
            diameter_mm=None if est is None else est.diameter_mm,
            timestamp_s=self.clock.now(),
        )

    async def set_emitters(self, on: bool) -> None:
        """Switch the IR emitters on or off (off also ends a running stream)."""
        self._check_open()
        self.emitters_on = on
        if not on:
            self._streaming = False

    async def sunlight(self) -> float:
        """Ambient IR; DeviceError while the fingers close the mouth."""
        self._check_open()
        if not self.fingers_open:
            raise DeviceError(
                self.device,
                "READ_SUNLIGHT: the sunlight reading needs the mouth open; open the fingers first",
            )
        return float(max(0, min(SUNLIGHT_MAX_RAW, round(self.world.sunlight()))))

    def _need_emitters(self, what: str) -> None:
        if not self.emitters_on:
            raise DeviceError(self.device, f"{what}: IR emitters are off; switch them on first")

    async def read_ir(self) -> IrReading:
        """One reading of the three IR sensors."""
        self._check_open()
        self._need_emitters("READ_IR")
        return self._reading(self.world.ir_distances_mm())

    async def stream_ir(self, rate_hz: float) -> AsyncGenerator[IrReading, None]:
        """Readings every ``1 / rate_hz`` s of clock time until closed (or the emitters go off)."""
        if not 0 < rate_hz <= MAX_STREAM_HZ:
            raise ValueError(f"IR stream rate must be in (0, {MAX_STREAM_HZ}] Hz, got {rate_hz}")
        self._check_open()
        if self._streaming:
            raise DeviceError(self.device, "an IR stream is already running")
        self._need_emitters("STREAM_IR")
        period = 1.0 / max(1, round(rate_hz))
        self._streaming = True
        try:
            next_t = self.clock.now()
            while True:
                if self._closed:
                    raise DeviceError(self.device, "driver closed during the IR stream")
                if not self._streaming:
                    raise DeviceError(self.device, "STREAM_IR: IR emitters switched off")
                yield self._reading(self.world.ir_distances_mm())
                next_t += period
                await self.clock.sleep(max(0.0, next_t - self.clock.now()))
        finally:
            self._streaming = False

    async def set_fingers(self, open_: bool) -> None:
        """Open or close the fingers (takes the servo's travel time)."""
        self._check_open()
        await self.clock.sleep(self.timing.fingers_s)
        self.fingers_open = open_
        self.world.on_fingers(open_)

    async def cut(self) -> bool:
        """Close the cutter; True when the IR sensors see nothing in the mouth afterwards."""
        self._check_open()
        self._need_emitters("CUT")
        await self.clock.sleep(self.timing.cut_s)
        self.world.on_cut()
        return all(d is None for d in self.world.ir_distances_mm())

    async def set_clamps(self, open_: bool) -> None:
        """Open or close the punnet clamps."""
        self._check_open()
        await self.clock.sleep(self.timing.clamps_s)
        self.clamps_open = open_
        self.world.on_clamps(open_)

    async def punnet(self) -> PunnetReading:
        """The punnet-attached sensor and the berry-amount sensors."""
        self._check_open()
        a, b = self.world.fill_distances_mm()
        qa, qb = _quantise(a), _quantise(b)
        fill = (0.0 if qa is None else qa, 0.0 if qb is None else qb)
        return PunnetReading(
            attached=self.world.punnet_attached(),
            fill_distances_mm=fill,
            fill_fraction=fill_fraction(fill, *self._fill),
        )

    async def close(self) -> None:
        """Nothing to release; further calls raise DeviceError."""
        self._closed = True
