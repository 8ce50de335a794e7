"""The real CAN driver talking to the emulated drives: ``async with emulated_can_robot(config,
clock) as rig`` gives ``rig.hw`` (the emulator) and ``rig.robot`` (``CanRobot``). Used by the
``--sim`` commissioning commands, the bench and the contract tests."""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Any

from harvestbot.config.models import RobotConfig
from harvestbot.core.clock import Clock, VirtualClock
from harvestbot.drivers.can.robot import CanRobot
from harvestbot.sim.can_emulator.hardware import EmulatedCanHardware, WorldHooks
from harvestbot.sim.can_emulator.loop_bus import LoopVirtualBus


@dataclass
class EmulatedCanRig:
    """The emulator and the driver on one virtual channel."""

    hw: EmulatedCanHardware
    robot: CanRobot


@contextlib.asynccontextmanager
async def emulated_can_robot(
    config: RobotConfig,
    clock: Clock,
    hooks: WorldHooks | None = None,
    *,
    seed: int = 0,
    initial_mm: dict[str, float] | None = None,
    loop_bus: bool | None = None,
) -> AsyncIterator[EmulatedCanRig]:
    """Start the drive emulators, then bring the driver up against them. ``loop_bus``: both
    sides read the virtual bus on the event loop, as python-can reads a SocketCAN bus (default:
    when ``clock`` is virtual; see ``EmulatedCanHardware``)."""
    on_loop = isinstance(clock, VirtualClock) if loop_bus is None else loop_bus
    bus = LoopVirtualBus(channel=config.can.channel) if on_loop else None
    try:
        async with (
            EmulatedCanHardware.start(
                config, clock, hooks, seed=seed, initial_mm=initial_mm, loop_bus=on_loop
            ) as hw,
            CanRobot.open(config, clock, bus=bus) as robot,
        ):
            yield EmulatedCanRig(hw, robot)
    finally:
        if bus is not None:
            bus.shutdown()


#: Wire timeouts for runs on the virtual bus (the config defaults suit a real bus).
QUICK_SDO_TIMEOUT_S = 0.15
QUICK_HEARTBEAT_PERIOD_S = 0.05
QUICK_HEARTBEAT_TIMEOUT_S = 1.0
#: Homing speed of every axis in quick runs (the default 50 mm/s is a cautious real value).
QUICK_HOMING_SPEED_MM_S = 100.0


def quick_config(channel: str, base: RobotConfig | None = None, **can: Any) -> RobotConfig:
    """``base`` (default: the default robot) on ``channel`` with short wire timeouts and faster
    homing: for tests, the bench and ``--sim`` commands on the virtual bus."""
    data = (base or RobotConfig()).model_dump(mode="python")
    data["can"].update(
        interface="virtual",
        channel=channel,
        sdo_timeout_s=QUICK_SDO_TIMEOUT_S,
        heartbeat_period_s=QUICK_HEARTBEAT_PERIOD_S,
        heartbeat_timeout_s=QUICK_HEARTBEAT_TIMEOUT_S,
    )
    data["can"].update(can)
    for arm in data["arms"]:
        for axis in ("x", "y", "z"):
            arm[axis]["homing_speed_mm_s"] = QUICK_HOMING_SPEED_MM_S
    data["punnet_station"]["axis"]["homing_speed_mm_s"] = QUICK_HOMING_SPEED_MM_S
    return RobotConfig.model_validate(data)


def near_home(config: RobotConfig, distance_mm: float = 20.0) -> dict[str, float]:
    """Power-up positions ``distance_mm`` inside each axis' home end (short homing in tests)."""
    out: dict[str, float] = {}
    axes = [(f"{a.id.label}.{n}", getattr(a, n)) for a in config.arms for n in ("x", "y", "z")]
    axes.append(("station", config.punnet_station.axis))
    for name, cfg in axes:
        sign = 1 if cfg.home_mm <= (cfg.min_mm + cfg.max_mm) / 2 else -1
        out[name] = cfg.home_mm + sign * distance_mm
    return out
