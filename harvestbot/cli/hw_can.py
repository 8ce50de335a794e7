"""``harvestbot hw can-scan | arm ... | station ...``: commissioning commands for the CAN side.

Each runs against the real bus from the config, or with ``--sim`` against the emulated drives on
a virtual bus (started fresh for the command, the carriages at their power-up positions, so a
``--sim`` move homes first). ``--sim-speed`` runs the simulated clock faster than real time.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import csv
import sys
from collections.abc import AsyncIterator, Callable, Coroutine
from typing import Any

import can

from harvestbot.cli._common import (
    add_config_option,
    add_json_option,
    config_from_args,
    output_path,
    print_json,
    say_written,
)
from harvestbot.config.models import RobotConfig
from harvestbot.core.clock import Clock, ScaledClock, SystemClock
from harvestbot.core.errors import ConfigurationError, DeviceError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId, Axis
from harvestbot.drivers.can import codec
from harvestbot.drivers.can.network import CanNetwork
from harvestbot.drivers.can.robot import CanRobot, open_bus

#: can-scan waits this long (real time) for each node's answer to "read 0x1000": a drive answers
#: in about a millisecond; the margin keeps a loaded machine from losing nodes. Nodes are probed
#: in parallel, so the scan of a full bus still takes about this long.
SCAN_SDO_TIMEOUT_S = 0.25
#: can-scan listens this long for heartbeats.
SCAN_LISTEN_S = 0.3
#: Default speed-up of the simulated clock for --sim.
SIM_SPEED = 2.0


def register(group: Any) -> None:
    """Add ``can-scan``, ``arm`` and ``station`` to the ``hw`` group."""
    scan = group.add_parser("can-scan", help="list the CANopen nodes that answer on the bus")
    _common(scan)
    scan.set_defaults(handler=_handler(_scan))

    arm = group.add_parser("arm", help="home, move, status, reset or repeat-test one arm")
    sub = arm.add_subparsers(dest="arm_command", required=True, metavar="ACTION")
    for name, helptext in (
        ("home", "home the arm (z, y, x)"),
        ("status", "print the arm's status"),
        ("reset", "fault reset and re-enable (homing needed again)"),
    ):
        p = sub.add_parser(name, help=helptext)
        _common(p)
        _arm_option(p)
        p.set_defaults(handler=_handler(_arm_action))
    move = sub.add_parser("move", help="move to X Y Z (mm, arm frame)")
    _common(move)
    _arm_option(move)
    move.add_argument("xyz", nargs=3, type=float, metavar=("X", "Y", "Z"))
    move.add_argument("--speed", type=float, default=200.0, help="mm/s (default 200)")
    move.add_argument("--home", action="store_true", help="home first (always with --sim)")
    move.set_defaults(handler=_handler(_arm_action))
    repeat = sub.add_parser("repeat", help="repeated approaches to one point (ISO 9283 log)")
    _common(repeat)
    _arm_option(repeat)
    repeat.add_argument(
        "--point",
        nargs=3,
        type=float,
        default=(150.0, 100.0, 100.0),
        metavar=("X", "Y", "Z"),
        help="the commanded point (mm)",
    )
    repeat.add_argument(
        "--away-mm",
        type=float,
        default=50.0,
        help="each trial starts this far away on every axis (default 50)",
    )
    repeat.add_argument("--trials", type=int, default=50, help="trials per set (default 50)")
    repeat.add_argument("--speed", type=float, default=200.0, help="mm/s (paper: 200)")
    repeat.add_argument(
        "--homing",
        choices=("both", "yes", "no"),
        default="both",
        help="home before every trial, never, or one set of each (default)",
    )
    repeat.add_argument("--out", required=True, metavar="LOG.csv", help="log to write")
    repeat.add_argument("--seed", type=int, default=0, help="emulator seed (with --sim)")
    repeat.set_defaults(handler=_handler(_repeat))

    station = group.add_parser("station", help="home the punnet station and move it up or down")
    sub = station.add_subparsers(dest="station_command", required=True, metavar="ACTION")
    for name in ("up", "down"):
        p = sub.add_parser(name, help=f"home, then move the station {name}")
        _common(p)
        p.set_defaults(handler=_handler(_station))


def _common(p: argparse.ArgumentParser) -> None:
    add_config_option(p)
    add_json_option(p)
    p.add_argument("--sim", action="store_true", help="run against the emulated drives")
    p.add_argument(
        "--sim-speed",
        type=float,
        default=SIM_SPEED,
        help=f"simulated clock speed-up with --sim (default {SIM_SPEED:g})",
    )


def _arm_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--arm", type=int, choices=(1, 2), default=1, help="which arm (default 1)")


def _handler(
    fn: Callable[[argparse.Namespace], Coroutine[Any, Any, Any]],
) -> Callable[..., int]:
    def run(args: argparse.Namespace) -> int:
        result = asyncio.run(fn(args))
        if args.json:
            print_json(result)
        else:
            _print(result)
        return 0

    return run


def _print(result: Any, indent: str = "") -> None:
    if isinstance(result, dict):
        for key, value in result.items():
            if isinstance(value, list) and all(not isinstance(v, dict | list) for v in value):
                print(f"{indent}{key}: {', '.join(str(v) for v in value) or '-'}")
            elif isinstance(value, dict | list):
                print(f"{indent}{key}:")
                _print(value, indent + "  ")
            else:
                print(f"{indent}{key}: {value}")
    elif isinstance(result, list):
        for item in result:
            _print(item, indent)
            print()
    else:
        print(f"{indent}{result}")


@contextlib.asynccontextmanager
async def _robot(args: argparse.Namespace, seed: int = 0) -> AsyncIterator[tuple[CanRobot, Any]]:
    """The robot from the config, or (``--sim``) the driver on the emulated drives."""
    config = config_from_args(args)
    if not args.sim:
        async with CanRobot.open(config, SystemClock()) as robot:
            yield robot, None
        return
    from harvestbot.sim.can_emulator.rig import emulated_can_robot, quick_config

    sim_config = quick_config(config.can.channel + "-sim", base=config)
    clock = ScaledClock(args.sim_speed)
    async with emulated_can_robot(sim_config, clock, seed=seed) as rig:
        yield rig.robot, rig.hw


def _arm_id(args: argparse.Namespace, config: RobotConfig) -> ArmId:
    arm_id = ArmId(args.arm)
    if arm_id not in {a.id for a in config.arms}:
        raise ConfigurationError(f"no arm {args.arm} in the config", key="arms")
    return arm_id


def _status(robot: CanRobot, arm_id: ArmId) -> dict[str, Any]:
    s = robot.arms[arm_id].status()
    return {
        "arm": s.arm.label,
        "position_mm": [round(v, 3) for v in s.position.as_tuple()],
        "speed_mm_s": round(s.speed_mm_s, 2),
        "target_reached": s.target_reached,
        "homed": s.homed,
        "health": s.health.value,
        "fault_reason": s.fault_reason,
    }


async def _arm_action(args: argparse.Namespace) -> dict[str, Any]:
    async with _robot(args) as (robot, _hw):
        arm_id = _arm_id(args, robot.config)
        arm = robot.arms[arm_id]
        action = args.arm_command
        if action == "move":
            arm.check_target(Vec3(*args.xyz))  # refuse before homing, not after
        if action == "home" or (action == "move" and (args.home or args.sim)):
            await arm.home()
        if action == "move":
            await arm.move_to(Vec3(*args.xyz), args.speed)
        elif action == "reset":
            await arm.reset()
        await robot.network.clock.sleep(2 * robot.config.can.sync_period_s)  # a fresh status
        return {"action": action, **_status(robot, arm_id)}


async def _station(args: argparse.Namespace) -> dict[str, Any]:
    async with _robot(args) as (robot, _hw):
        await robot.station.home()
        await (robot.station.up() if args.station_command == "up" else robot.station.down())
        return {
            "action": args.station_command,
            "position_mm": round(robot.station.position_mm, 3),
            "health": robot.station.health.value,
        }


async def _scan(args: argparse.Namespace) -> dict[str, Any]:
    config = config_from_args(args)
    names = {a.config.node_id: (a.device, a.axis_name) for a in _configured_axes(config)}
    if args.sim:
        from harvestbot.sim.can_emulator.hardware import EmulatedCanHardware
        from harvestbot.sim.can_emulator.rig import quick_config

        config = quick_config(config.can.channel + "-scan", base=config)
        async with EmulatedCanHardware.start(config, ScaledClock(args.sim_speed)):
            return await _scan_bus(
                config,
                can.Bus(interface="virtual", channel=config.can.channel),
                names,
                SystemClock(),
            )
    return await _scan_bus(config, open_bus(config.can), names, SystemClock())


def _configured_axes(config: RobotConfig) -> list[Any]:
    out = []
    for arm in config.arms:
        for axis in Axis:
            out.append(_Named(getattr(arm, axis.value), arm.id.label, axis.value))
    out.append(_Named(config.punnet_station.axis, "station", None))
    return out


class _Named:
    def __init__(self, config: Any, device: str, axis_name: str | None) -> None:
        self.config, self.device, self.axis_name = config, device, axis_name


async def _scan_bus(
    config: RobotConfig, bus: can.BusABC, names: dict[int, tuple[str, Any]], clock: Clock
) -> dict[str, Any]:
    scan_config = config.can.model_copy(
        update={"sdo_timeout_s": SCAN_SDO_TIMEOUT_S, "sdo_retries": 1}
    )
    network = CanNetwork(bus, clock, scan_config)
    await network.start()
    try:
        for node in range(1, 128):
            if node != config.can.controller_node_id:
                device, axis = names.get(node, (f"node{node}", None))
                network.add_node(node, device, axis)

        async def probe(node: int) -> dict[str, Any] | None:
            try:
                device_type = await network.sdo_read(node, 0x1000, 0)
                vendor = await network.sdo_read(node, 0x1018, 1)
            except DeviceError:
                return None
            link = network.nodes[node]
            return {
                "node": node,
                "name": link.device + (f".{link.axis}" if link.axis else ""),
                "device_type": f"0x{codec.unpack_value(device_type, False):08X}",
                "vendor_id": f"0x{codec.unpack_value(vendor, False):08X}",
            }

        found = [r for r in await asyncio.gather(*(probe(n) for n in network.nodes)) if r]
        await asyncio.sleep(SCAN_LISTEN_S)
        for entry in found:
            state = network.nodes[entry["node"]].state
            entry["nmt_state"] = state.name if state is not None else "no heartbeat"
        missing = [
            f"{d}{'.' + a if a else ''} (node {n})"
            for n, (d, a) in sorted(names.items())
            if n not in {e["node"] for e in found}
        ]
        return {"channel": config.can.channel, "nodes": found, "missing": missing}
    finally:
        await network.close()
        bus.shutdown()


async def _repeat(args: argparse.Namespace) -> dict[str, Any]:
    if args.trials < 2:
        raise ConfigurationError("--trials must be at least 2", key="--trials")
    sets = {"both": (True, False), "yes": (True,), "no": (False,)}[args.homing]
    path = output_path(args.out, "repeatability log")
    point = Vec3(*args.point)
    rows: list[tuple[int, str, float, float, float]] = []
    async with _robot(args, seed=args.seed) as (robot, hw):
        arm_id = _arm_id(args, robot.config)
        arm = robot.arms[arm_id]
        arm.check_target(point)
        away = Vec3(
            *(
                max(v - args.away_mm, getattr(arm.config, a).min_mm)
                for a, v in zip("xyz", point.as_tuple(), strict=True)
            )
        )
        arm.check_target(away)
        if hw is None:
            print(
                "hw arm repeat: readings are the drives' encoder positions; a dial indicator "
                "is needed to see the transmission",
                file=sys.stderr,
            )
        trial = 0
        await arm.home()
        for homing in sets:
            for _ in range(args.trials):
                trial += 1
                if homing:
                    await arm.home()
                await arm.move_to(away, args.speed)
                await arm.move_to(point, args.speed)
                await robot.network.clock.sleep(0.1)  # settle, then read the "dial indicator"
                p = hw.gripper_position(arm_id) if hw is not None else arm.status().position
                rows.append((trial, "yes" if homing else "no", p.x, p.y, p.z))
    _write_log(path, rows)
    say_written(path, f"repeatability log ({len(rows)} trials)")
    return {"log": str(path), "trials": len(rows), "point_mm": list(point.as_tuple())}


def _write_log(path: Any, rows: list[tuple[int, str, float, float, float]]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["trial", "homing", "x", "y", "z"])
        for row in rows:
            w.writerow([row[0], row[1], *(f"{v:.5f}" for v in row[2:])])
