"""``harvestbot hw gripper {ping,sensors,cut,clamps,fingers}``: commission a gripper over its
serial port, or with ``--sim`` the firmware emulator on a pty (the real driver either way).

The port is ``--port`` or the arm's ``gripper_port`` from the config; a ``sim://`` port (the
simulated robot's default) also means the emulator.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
from collections.abc import AsyncIterator
from typing import Any

from harvestbot.cli._common import add_config_option, add_json_option, config_from_args, print_json
from harvestbot.config import RobotConfig
from harvestbot.core.types import ArmId, IrReading
from harvestbot.drivers.gripper import GripperTimeouts, SerialGripper
from harvestbot.drivers.gripper.measure import measure_round_trip, measure_stream

#: The emulator's bootloader delay under --sim (a real Uno: 0.5-2 s; short keeps commands snappy).
SIM_BOOT_S = 0.05


def _common(p: argparse.ArgumentParser) -> None:
    add_config_option(p)
    add_json_option(p)
    p.add_argument("--arm", type=int, choices=(1, 2), default=1, help="whose gripper (default 1)")
    p.add_argument("--port", metavar="URL", help="serial port or socket:// URL (default: config)")
    p.add_argument("--sim", action="store_true", help="talk to the firmware emulator on a pty")


def register(group: Any) -> None:
    """Add ``gripper`` to the ``hw`` group."""
    p = group.add_parser("gripper", help="the gripper over serial: ping, sensors, cut, clamps")
    sub = p.add_subparsers(dest="gripper_action", required=True, metavar="ACTION")
    ping = sub.add_parser("ping", help="firmware version, status and request round-trip latency")
    ping.add_argument("--count", type=int, default=50, help="READ_IR requests to time (50)")
    sensors = sub.add_parser("sensors", help="sunlight, the three IR sensors, the punnet sensors")
    sensors.add_argument(
        "--stream", type=float, metavar="S", help="also stream IR for S seconds and report the rate"
    )
    sensors.add_argument("--rate", type=float, default=None, help="stream rate in Hz (config)")
    cut = sub.add_parser("cut", help="actuate the cutter and report the IR verification")
    del cut
    clamps = sub.add_parser("clamps", help="open or close the four punnet clamps")
    clamps.add_argument("state", choices=("open", "close"))
    fingers = sub.add_parser("fingers", help="open or close the fingers")
    fingers.add_argument("state", choices=("open", "close"))
    for action in (ping, sensors, sub.choices["cut"], clamps, fingers):
        _common(action)
        action.set_defaults(handler=_handler)


@contextlib.asynccontextmanager
async def open_gripper(
    config: RobotConfig, arm: int, port: str | None, sim: bool
) -> AsyncIterator[SerialGripper]:
    """The driver on ``port`` (or the arm's configured port); the emulator when ``sim`` or the
    port is ``sim://``."""
    url = port or config.arm(ArmId(arm)).gripper_port
    device = f"gripper{arm}"
    if sim or url.startswith("sim://"):
        from harvestbot.sim.gripper_fw import emulated_serial_gripper
        from harvestbot.sim.gripper_world import StaticGripperWorld

        # The emulated UART runs at the configured baud, so the figures include transmission time.
        async with emulated_serial_gripper(
            StaticGripperWorld(),
            gripper=config.gripper,
            motion=config.motion,
            device=device,
            boot_s=SIM_BOOT_S,
            baud=config.gripper.baud,
        ) as emulated:
            yield emulated
        return
    timeouts = GripperTimeouts.from_config(config.gripper, config.motion)
    gripper = SerialGripper(url, device=device, config=config.gripper, timeouts=timeouts)
    try:
        await gripper.open()
        yield gripper
    finally:
        await gripper.close()


def _ir(r: IrReading) -> dict[str, Any]:
    return {
        "distances_mm": list(r.distances_mm),
        "centroid_mm": None if r.centroid_mm is None else list(r.centroid_mm),
        "diameter_mm": r.diameter_mm,
    }


async def _run(args: argparse.Namespace) -> dict[str, Any]:
    config = config_from_args(args)
    async with open_gripper(config, args.arm, args.port, args.sim) as g:
        out: dict[str, Any] = {"device": g.device, "port": g.url}
        action = args.gripper_action
        if action == "ping":
            info = await g.version()
            status = await g.status()
            out["firmware"] = {"protocol": info.protocol, "id": info.firmware}
            out["status"] = dataclasses.asdict(status)
            out["latency"] = await measure_round_trip(g, max(1, args.count))
        elif action == "sensors":
            out["sunlight"] = await g.sunlight()
            out["ir"] = _ir(await g.read_ir())
            p = await g.punnet()
            out["punnet"] = {
                "attached": p.attached,
                "fill_distances_mm": list(p.fill_distances_mm),
                "fill_fraction": p.fill_fraction,
            }
            if args.stream:
                rate = args.rate or config.gripper.ir_stream_hz
                out["stream"] = await measure_stream(g, rate, args.stream)
        elif action == "cut":
            out["verified"] = await g.cut()
        elif action == "clamps":
            await g.set_clamps(args.state == "open")
            out["clamps"] = args.state
            out["punnet_attached"] = (await g.punnet()).attached
        elif action == "fingers":
            await g.set_fingers(args.state == "open")
            out["fingers"] = args.state
        out["link"] = g.stats.as_dict()
        return out


def _handler(args: argparse.Namespace) -> None:
    out = asyncio.run(_run(args))
    if args.json:
        print_json(out)
        return
    print(_text(out))


def _mm(value: float) -> str:
    return f"{value + 0.0:.1f}".replace("-0.0", "0.0")


def _text(out: dict[str, Any]) -> str:
    lines = [f"{out['device']} on {out['port']}"]
    if "firmware" in out:
        fw, lat = out["firmware"], out["latency"]
        lines.append(f"  firmware {fw['id']!r}, protocol {fw['protocol']}")
        lines.append(f"  status {out['status']}")
        lines.append(
            f"  round trip over {lat['requests']} {lat['request']} requests: "
            f"median {lat['rtt_median_ms']:.2f} ms, p99 {lat['rtt_p99_ms']:.2f} ms, "
            f"max {lat['rtt_max_ms']:.2f} ms"
        )
    if "ir" in out:
        ir = out["ir"]
        d = ", ".join("-" if x is None else f"{x:.1f}" for x in ir["distances_mm"])
        lines.append(f"  sunlight {out['sunlight']:.0f}")
        sec = (
            "no section"
            if ir["diameter_mm"] is None
            else f"section centre ({_mm(ir['centroid_mm'][0])}, {_mm(ir['centroid_mm'][1])}) mm, "
            f"diameter {ir['diameter_mm']:.1f} mm"
        )
        lines.append(f"  IR distances [{d}] mm; {sec}")
        p = out["punnet"]
        lines.append(
            f"  punnet attached {p['attached']}, fill distances {p['fill_distances_mm']} mm, "
            f"fill {p['fill_fraction']:.0%}"
        )
    if "stream" in out:
        s = out["stream"]
        lines.append(
            f"  IR stream: {s['achieved_hz']:.1f} Hz achieved (requested {s['requested_hz']:g}) "
            f"over {s['seconds']:.2f} s, {s['samples']} samples, max gap {s['max_gap_ms']:.1f} ms, "
            f"lost {s['lost']}, dropped {s['dropped']}, corrupt frames {s['corrupt_frames']}"
        )
    if "verified" in out:
        lines.append(f"  cut {'verified: berry dropped' if out['verified'] else 'NOT verified'}")
    if "clamps" in out:
        lines.append(f"  clamps {out['clamps']}; punnet attached {out['punnet_attached']}")
    if "fingers" in out:
        lines.append(f"  fingers {out['fingers']}")
    link = out["link"]
    lines.append(
        f"  link: {link['frames_tx']} frames sent, {link['frames_rx']} received, "
        f"{link['corrupt_frames']} corrupt, {link['retries']} retries"
    )
    return "\n".join(lines)
