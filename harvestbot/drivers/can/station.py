"""The one-axis punnet station on the CAN bus (implements ``harvestbot.devices.PunnetStation``)."""

from __future__ import annotations

from harvestbot.config.models import CanConfig, MotionConfig, PunnetStationConfig
from harvestbot.core.errors import DeviceError
from harvestbot.core.types import DeviceHealth
from harvestbot.drivers.can.axis import Cia402Axis
from harvestbot.drivers.can.network import CanNetwork

#: The station lifts punnets gently: this speed (mm/s) for up and down.
STATION_SPEED_MM_S = 100.0
#: Extra time for a station move on top of the distance at speed (ramps, handshakes).
STATION_MOVE_MARGIN_S = 1.5

DEVICE = "station"


class CanPunnetStation:
    """The punnet station: one CiA 402 axis moved between ``down_mm`` and ``up_mm``."""

    def __init__(
        self,
        network: CanNetwork,
        config: PunnetStationConfig,
        motion: MotionConfig,
        can_config: CanConfig,
    ) -> None:
        self.config = config
        self.axis = Cia402Axis(network, DEVICE, None, config.axis, motion, can_config)

    @property
    def health(self) -> DeviceHealth:
        """Normal, faulted or offline."""
        if self.axis.offline:
            return DeviceHealth.OFFLINE
        if self.axis.faulted or self.axis.stopped_reason is not None:
            return DeviceHealth.FAULTED
        return DeviceHealth.NORMAL

    def fault_counters(self) -> dict[tuple[str, str], int]:
        """What the bus rode out (error-frame bursts, refused sends) and the station's late
        status frames, for the controller's incidents (``control.fault_watch``)."""
        net = self.axis.network
        return {
            ("can", "error_frame_bursts"): net.error_frame_bursts,
            ("can", "send_retries"): net.stats.tx_errors,
            (DEVICE, "late_status_frames"): self.axis.link.tpdo_late,
        }

    @property
    def position_mm(self) -> float:
        """The station's latest reported height."""
        return self.axis.position_mm

    async def home(self) -> None:
        """Home the station axis to its end-stop."""
        await self.axis.home()

    async def up(self) -> None:
        """Lift to the pick/release height."""
        await self._move(self.config.up_mm)

    async def down(self) -> None:
        """Return to the lower position."""
        await self._move(self.config.down_mm)

    async def quick_stop(self) -> None:
        """CiA 402 quick stop of the lift; reset() and home() are needed afterwards."""
        self.axis.quick_stop()

    async def reset(self) -> None:
        """Fault reset and re-enable; homing is needed again."""
        await self.axis.recover()

    async def _move(self, target_mm: float) -> None:
        if not self.axis.homed:
            raise DeviceError(DEVICE, "not homed: home() first")
        distance = abs(target_mm - self.axis.position_mm)
        limit = distance / STATION_SPEED_MM_S * 1.5 + STATION_MOVE_MARGIN_S
        try:
            await self.axis.start_move(target_mm, STATION_SPEED_MM_S)
            await self.axis.wait_arrived(lambda: limit)
        except BaseException:
            if not self.axis.faulted and self.axis.stopped_reason is None:
                self.axis.set_halt(True)
            raise
