"""Build the whole CAN side from the config: ``async with CanRobot.open(config, clock) as robot``
gives ``robot.arms[ArmId]`` (``CanArm``) and ``robot.station`` (``CanPunnetStation``).

Bring-up: every drive to pre-operational (NMT), check and configure it over SDO (PDO mapping,
heartbeats, ramps, homing), NMT start, SYNC on, wait for each drive's first status, enable.
Shutdown (also on error or cancellation): quick stop every axis that still runs, stop SYNC and the
heartbeat, close the bus if we opened it.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator

import can

from harvestbot.config.models import CanConfig, RobotConfig
from harvestbot.core.clock import Clock
from harvestbot.core.errors import DeviceError
from harvestbot.core.types import ArmId
from harvestbot.drivers.can import codec
from harvestbot.drivers.can.arm import CanArm, all_or_none
from harvestbot.drivers.can.axis import STATE_CHANGE_TIMEOUT_S, Cia402Axis
from harvestbot.drivers.can.network import CanNetwork
from harvestbot.drivers.can.station import CanPunnetStation

#: After NMT start every drive's first TPDO must come within this many seconds of clock time.
FIRST_STATUS_TIMEOUT_S = 1.0


def open_bus(config: CanConfig) -> can.BusABC:
    """A python-can bus for the configured interface and channel."""
    try:
        if config.interface == "virtual":
            return can.Bus(interface="virtual", channel=config.channel)
        return can.Bus(interface=config.interface, channel=config.channel, bitrate=config.bitrate)
    except (can.CanError, OSError, ImportError, ValueError) as e:
        raise DeviceError(
            "can", f"cannot open {config.interface} channel {config.channel}: {e}"
        ) from e


class CanRobot:
    """The arms and the punnet station on one CAN bus."""

    def __init__(self, config: RobotConfig, network: CanNetwork) -> None:
        self.config = config
        self.network = network
        self.arms: dict[ArmId, CanArm] = {
            arm.id: CanArm(network, arm, config.motion, config.can) for arm in config.arms
        }
        self.station = CanPunnetStation(network, config.punnet_station, config.motion, config.can)

    @property
    def axes(self) -> list[Cia402Axis]:
        """Every axis (arms x, y, z, then the station)."""
        return [a for arm in self.arms.values() for a in arm.axes.values()] + [self.station.axis]

    @classmethod
    @contextlib.asynccontextmanager
    async def open(
        cls,
        config: RobotConfig,
        clock: Clock,
        *,
        bus: can.BusABC | None = None,
        wire_clock: Clock | None = None,
    ) -> AsyncIterator[CanRobot]:
        """Open the bus (unless given one), bring every drive up, yield, then shut down safely.
        Wire timeouts run on ``wire_clock`` (real time unless given: see ``CanNetwork``)."""
        own_bus = bus is None
        the_bus = open_bus(config.can) if bus is None else bus
        network = CanNetwork(the_bus, clock, config.can, wire_clock)
        robot = cls(config, network)
        await network.start()
        try:
            await robot._bring_up()
            yield robot
        finally:
            try:
                await robot._shutdown()
            finally:
                await network.close()
                if own_bus:
                    the_bus.shutdown()

    async def _bring_up(self) -> None:
        net = self.network
        net.nmt(codec.NmtCommand.ENTER_PRE_OPERATIONAL, 0)
        await all_or_none({f"configure-{a.node_id}": a.configure() for a in self.axes})
        net.nmt(codec.NmtCommand.START, 0)
        net.start_sync()
        for axis in self.axes:
            axis.link.expect_pdos = True
        await all_or_none({f"first-status-{a.node_id}": self._first_status(a) for a in self.axes})
        await all_or_none({f"enable-{a.node_id}": a.recover() for a in self.axes})

    async def _first_status(self, axis: Cia402Axis) -> None:
        await axis._wait(
            lambda: axis.status_cycle >= 0,
            FIRST_STATUS_TIMEOUT_S,
            "first status after NMT start",
            allow_fault=True,
        )
        # A drive that was faulted before we started is reset by recover(); no EMCY is needed.
        axis.fault_reason = None if not axis.offline else axis.fault_reason

    async def _shutdown(self) -> None:
        for axis in self.axes:
            if axis.state not in (None, codec.Cia402State.FAULT):
                with contextlib.suppress(DeviceError):
                    axis.quick_stop()
        await self.network.flush()
        # Let the drives see the quick stop before the heartbeat stops (a few ms of wire time).
        await asyncio.sleep(min(0.01, STATE_CHANGE_TIMEOUT_S))
