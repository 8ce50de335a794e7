"""``harvestbot hw camera {record,check}``: record RGB-D frames from any camera into a replay
folder (docs/protocols/camera.md), and check a replay folder frame by frame.

The camera is ``--sim`` (the simulated camera on a scene), ``--replay DIR``, ``--realsense``, or
by default what ``[camera] driver`` in the config says.
"""

from __future__ import annotations

import argparse
import asyncio
from pathlib import Path
from typing import Any

import numpy as np

from harvestbot.cli._common import add_config_option, add_json_option, config_from_args, print_json
from harvestbot.config import RobotConfig
from harvestbot.config.models import CameraConfig, CameraDriver
from harvestbot.core.clock import Clock, SystemClock
from harvestbot.core.errors import ConfigurationError
from harvestbot.devices import Camera
from harvestbot.drivers.camera import ReplayCamera, ReplayFolder, record

#: The scene the simulated camera looks at when --scene is not given.
DEFAULT_SCENE = Path(__file__).resolve().parents[2] / "fixtures" / "scenes" / "type_D_seed1.yaml"


def register(group: Any) -> None:
    """Add ``camera`` to the ``hw`` group."""
    p = group.add_parser("camera", help="record RGB-D frames to a replay folder; check one")
    sub = p.add_subparsers(dest="camera_action", required=True, metavar="ACTION")
    rec = sub.add_parser("record", help="capture N frames from a camera into folder OUT")
    rec.add_argument("--frames", type=int, required=True, metavar="N", help="frames to record")
    rec.add_argument("out", metavar="OUT", help="new (or empty) folder to write")
    source = rec.add_mutually_exclusive_group()
    source.add_argument("--sim", action="store_true", help="the simulated camera")
    source.add_argument("--replay", metavar="DIR", help="re-record a replay folder")
    source.add_argument("--realsense", action="store_true", help="a RealSense D400")
    rec.add_argument("--scene", metavar="FILE", help="scene for --sim (default: type D seed 1)")
    rec.add_argument("--seed", type=int, default=1, help="sensor-noise seed for --sim")
    rec.add_argument("--record", metavar="RUN.mcap", help="also record the frames to MCAP")
    add_config_option(rec)
    add_json_option(rec)
    rec.set_defaults(handler=_record)
    check = sub.add_parser("check", help="read every frame of a replay folder and summarise")
    check.add_argument("folder", metavar="DIR")
    add_json_option(check)
    check.set_defaults(handler=_check)


async def make_sim_camera(
    config: RobotConfig,
    *,
    scene: str | Path | None,
    seed: int,
    clock: Clock | None = None,
    camera: CameraConfig | None = None,
) -> Camera:
    """The simulated camera (``harvestbot.sim.sim_camera``) looking at a still ``scene`` (a scene
    YAML; default type D seed 1) with the base at the row's start."""
    from harvestbot.sim.scene import load_scene
    from harvestbot.sim.sim_camera import RenderInputs, SimCamera

    inputs = RenderInputs(load_scene(scene or DEFAULT_SCENE))
    return SimCamera(
        lambda: inputs,
        camera or config.camera,
        clock or SystemClock(),
        seed,
        light=config.vision.light,
    )


async def _open(args: argparse.Namespace, config: RobotConfig) -> Camera:
    driver = config.camera.driver
    if args.sim:
        driver = CameraDriver.SIM
    elif args.replay:
        driver = CameraDriver.REPLAY
    elif args.realsense:
        driver = CameraDriver.REALSENSE
    if driver is CameraDriver.SIM:
        return await make_sim_camera(config, scene=args.scene, seed=args.seed)
    if driver is CameraDriver.REPLAY:
        folder = args.replay or config.camera.replay_dir
        if not folder:
            raise ConfigurationError("no replay folder: give --replay DIR", key="camera.replay_dir")
        return ReplayCamera(folder)
    from harvestbot.drivers.camera.realsense import open_realsense

    return await open_realsense(config.camera)


async def _record_async(args: argparse.Namespace) -> dict[str, Any]:
    if args.frames < 1:
        raise ConfigurationError(f"--frames must be at least 1, got {args.frames}")
    config = config_from_args(args)
    camera = await _open(args, config)
    recording = None
    try:
        if args.record:  # the same frames into MCAP (docs/recording.md)
            from harvestbot.recording.tap import RecordingCamera, run_recording

            async with run_recording(args.record, SystemClock(), config) as tap:
                replay = await record(RecordingCamera(camera, tap), args.frames, args.out)
            recording = tap.stats.as_dict() if tap.stats else None
        else:
            replay = await record(camera, args.frames, args.out)
    finally:
        await camera.close()
    i = replay.intrinsics
    out = {"out": args.out, "frames": len(replay), "width": i.width, "height": i.height}
    return out if recording is None else {**out, "recording": recording}


def _record(args: argparse.Namespace) -> None:
    out = asyncio.run(_record_async(args))
    if args.json:
        print_json(out)
    else:
        print(f"recorded {out['frames']} frames ({out['width']}x{out['height']}) to {out['out']}")
        if "recording" in out:
            r = out["recording"]
            print(f"recorded {r['total_messages']} messages ({r['bytes']} bytes) to {r['path']}")


def _check(args: argparse.Namespace) -> None:
    replay = ReplayFolder(args.folder)
    frames = []
    for i, f in enumerate(replay.frames):
        _, depth = replay.read(i)
        valid = depth[depth > 0]
        frames.append(
            {
                "index": f.index,
                "timestamp_s": f.timestamp_s,
                "depth_valid_fraction": float(valid.size / depth.size),
                "depth_median_mm": float(np.median(valid)) if valid.size else None,
            }
        )
    intr = replay.intrinsics
    out = {
        "folder": args.folder,
        "frames": len(frames),
        "intrinsics": {k: getattr(intr, k) for k in ("width", "height", "fx", "fy", "cx", "cy")},
        "per_frame": frames,
    }
    if args.json:
        print_json(out)
        return
    print(
        f"{args.folder}: {len(frames)} frames, {intr.width}x{intr.height}, "
        f"fx {intr.fx:g} fy {intr.fy:g} cx {intr.cx:g} cy {intr.cy:g}"
    )
    for fr in frames:
        med = fr["depth_median_mm"]
        print(
            f"  frame {fr['index']}: depth on {fr['depth_valid_fraction']:.0%} of pixels"
            + ("" if med is None else f", median {med:.0f} mm")
        )
