"""``harvestbot console --fake``: serve the operator console on the FakeRobotLink.

For demos, for developing the console and for the browser tests, before the real controller is
plugged in behind the same ``RobotLink`` seam. ``--scene FILE`` shows a scene file's plants and
berries (the segment in reach of the rail at base offset 0) instead of the built-in one; the
Simulation folder's "Load scene" loads further files the same way.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
from typing import Any

from pydantic import ValidationError

from harvestbot.cli._common import add_config_option, config_from_args
from harvestbot.config.models import ConsoleConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.sim.scene import Scene, load_scene
from harvestbot.state import BerryView, BoxView, Command, CommandKind, PlantView, SceneView
from web.auth import load_token
from web.console import Console
from web.fake_link import FakeRobotLink
from web.fake_world import default_map

#: Berries within this x range of the row frame are in reach of the rail at base offset 0 (mm).
REACH_X_MM = (-100.0, 1300.0)


def register(sub: Any) -> None:
    """Add the ``console`` command."""
    p = sub.add_parser("console", help="serve the operator console (viser) in the browser")
    p.add_argument("--fake", action="store_true", help="on the fake robot link (no controller)")
    add_config_option(p)
    p.add_argument("--host", help="address to bind (default: console.host, 127.0.0.1)")
    p.add_argument("--port", type=int, help="port (default: console.port; 0 = any free port)")
    p.add_argument("--token-file", metavar="FILE", help="operator token file (chmod 600)")
    p.add_argument("--scene", metavar="FILE", help="scene file to show (default: built-in)")
    p.add_argument("--start", action="store_true", help="send start at once (demos)")
    p.add_argument("--seed", type=int, default=1, help="seed of the built-in scene")
    p.add_argument(
        "--duration", type=float, default=None, metavar="S", help="serve this long, then exit"
    )
    p.set_defaults(handler=_run)


def scene_view(scene: Scene, version: int = 1) -> SceneView:
    """The console's view of a scene file: table, plants and berries in reach of the rail."""
    lo, hi = REACH_X_MM
    t = scene.table
    table = BoxView(
        name="table",
        center_mm=((t.x_start_mm + t.x_end_mm) / 2, t.front_y_mm + t.depth_mm / 2,
                   t.top_z_mm - t.thickness_mm / 2),
        size_mm=(t.x_end_mm - t.x_start_mm, t.depth_mm, t.thickness_mm),
    )  # fmt: skip
    plants, berries = [], []
    for plant in scene.plants:
        if not lo <= plant.crown_mm[0] <= hi:
            continue
        plants.append(
            PlantView(
                plant_id=plant.id,
                crown_mm=plant.crown_mm,
                leaves_mm=tuple(leaf.center_mm for leaf in plant.leaves),
            )
        )
        for b in plant.berries:
            berries.append(
                BerryView(
                    berry_id=b.id,
                    position_mm=b.center_mm,
                    diameter_mm=b.diameter_mm,
                    ripeness=b.ripeness,
                    state="target" if b.target else "hanging",
                    anchor_mm=b.peduncle.anchor_mm,
                )
            )
    return SceneView(
        version=version, boxes=(table,), berries=tuple(berries), map=default_map(),
        plants=tuple(plants),
    )  # fmt: skip


def _load(path: str) -> SceneView:
    return scene_view(load_scene(path))


def _run(args: argparse.Namespace) -> int:
    if not args.fake:
        raise ConfigurationError(
            "only --fake is available until the controller provides a RobotLink; "
            "`harvestbot run --sim` will start the console on the real one",
            key="--fake",
        )
    config = config_from_args(args)
    overrides = {
        k: v
        for k, v in (("host", args.host), ("port", args.port), ("token_file", args.token_file))
        if v is not None
    }
    try:
        console_cfg = ConsoleConfig.model_validate({**config.console.model_dump(), **overrides})
    except ValidationError as e:
        first = e.errors()[0]
        key = "--" + "-".join(str(p) for p in first["loc"]).replace("_", "-")
        raise ConfigurationError(first["msg"], key=key) from None
    token = load_token(console_cfg)
    scene = _load(args.scene) if args.scene else None
    link = FakeRobotLink(scene, scene_loader=_load, seed=args.seed)
    console = Console(link, console_cfg, token=token)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    link.start()
    try:
        console.start()
        who = "operators need the token" if token else "every local browser may control"
        print(f"harvestbot console (fake link): {console.url}  ({who})", flush=True)
        if args.start:
            link.send(Command(CommandKind.START, source="cli"))
        with contextlib.suppress(KeyboardInterrupt):
            done.wait(args.duration)
    finally:
        console.stop()
        link.stop()
    print(f"console stopped: {console.stats()}", file=sys.stderr)
    return 0
