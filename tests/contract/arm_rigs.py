"""The two implementations of Arm and PunnetStation the contract suites run against:
``can`` (the real CAN driver talking to the emulated CiA 402 drives on a virtual bus) and
``direct`` (the direct simulation, no wire). Short named timeouts; a sped-up clock."""

from __future__ import annotations

import contextlib
import itertools
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from typing import Any

from harvestbot.config.models import RobotConfig
from harvestbot.core.clock import ScaledClock
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId
from harvestbot.sim.can_emulator.rig import emulated_can_robot, near_home, quick_config
from harvestbot.sim.direct_arm import DirectRobot

#: The contract tests run the clock this much faster than real time (the wire rig less, as
#: real CAN latency grows in clock time with the speed-up).
CLOCK_SPEED = {"can": 4.0, "direct": 10.0}
_channels = itertools.count()


def fast_config() -> RobotConfig:
    """The default robot on a fresh virtual channel, with faster homing and short timeouts."""
    return quick_config(f"contract-{next(_channels)}")


@dataclass
class Rig:
    """What a contract test gets: the devices, the clock, and a hand on the world."""

    kind: str
    clock: ScaledClock
    arms: dict[ArmId, Any]
    station: Any
    hw: Any = None
    robot: Any = None
    stalled: set[tuple[str, str | None]] = field(default_factory=set)

    def stall(self, device: str, axis: str | None, on: bool = True) -> None:
        """Block an axis from outside (both implementations ask the world through a hook)."""
        if on:
            self.stalled.add((device, axis))
        else:
            self.stalled.discard((device, axis))

    def is_blocked(self, device: str, axis: str | None) -> bool:
        return (device, axis) in self.stalled

    def true_position(self, arm: ArmId) -> Vec3:
        """Where the gripper really is (the emulator's physics, or the direct model)."""
        if self.hw is not None:
            return self.hw.gripper_position(arm)
        return self.arms[arm].mover.position()

    async def sleep(self, seconds: float) -> None:
        await self.clock.sleep(seconds)


@contextlib.asynccontextmanager
async def open_rig(kind: str) -> AsyncIterator[Rig]:
    """Start one implementation."""
    config = fast_config()
    clock = ScaledClock(CLOCK_SPEED[kind])
    rig = Rig(kind, clock, {}, None)
    if kind == "can":
        from harvestbot.sim.can_emulator import WorldHooks

        hooks = WorldHooks(is_blocked=rig.is_blocked)
        async with emulated_can_robot(config, clock, hooks, initial_mm=near_home(config)) as r:
            rig.hw, rig.robot = r.hw, r.robot
            rig.arms, rig.station = dict(r.robot.arms), r.robot.station
            yield rig
    else:
        async with DirectRobot.start(config, clock, rig.is_blocked) as robot:
            rig.robot = robot
            rig.arms, rig.station = dict(robot.arms), robot.station
            yield rig
