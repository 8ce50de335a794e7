"""``harvestbot scene new|check|draw``: generate, validate and draw scene files."""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from typing import Any

from harvestbot.cli._common import (
    add_json_option,
    output_path,
    png_path,
    print_json,
    say_written,
    write_png,
)
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import GrowthType
from harvestbot.sim.draw import draw_scene
from harvestbot.sim.scene import Scene, dump_scene, load_scene, save_scene
from harvestbot.sim.scenegen import generate_row, generate_type_scene


def register(sub: Any) -> None:
    """Add the ``scene`` command group."""
    p = sub.add_parser("scene", help="generate, check and draw scene files")
    group = p.add_subparsers(dest="scene_command", required=True, metavar="ACTION")

    new = group.add_parser("new", help="generate a scene of a growth type, or a row segment")
    kind = new.add_mutually_exclusive_group(required=True)
    kind.add_argument("--type", choices=[g.value for g in GrowthType], help="growth type A-E")
    kind.add_argument("--row", type=float, metavar="LENGTH_MM", help="a row segment this long")
    new.add_argument("--seed", type=int, default=0)
    new.add_argument("--out", metavar="FILE", help="write here instead of stdout")
    new.set_defaults(handler=_new)

    check = group.add_parser("check", help="validate a scene file")
    check.add_argument("file", metavar="FILE")
    add_json_option(check)
    check.set_defaults(handler=_check)

    draw = group.add_parser("draw", help="draw front and top views to a PNG")
    draw.add_argument("file", metavar="FILE")
    draw.add_argument("--png", required=True, metavar="OUT")
    draw.add_argument("--scale", type=float, default=0.6, help="pixels per mm (default 0.6)")
    draw.set_defaults(handler=_draw)


def _new(args: argparse.Namespace) -> None:
    if args.row is not None:
        if not 300 <= args.row <= 200_000:
            raise ConfigurationError("must be between 300 and 200000 mm", key="--row")
        scene = generate_row(args.row, args.seed)
    else:
        scene = generate_type_scene(args.type, args.seed)
    if args.out:
        out = output_path(args.out, "scene")
        save_scene(scene, out)
        say_written(out, f"scene ({summary_line(scene)})")
    else:
        sys.stdout.write(dump_scene(scene))


def summary(scene: Scene) -> dict[str, Any]:
    """Counts that describe a scene."""
    berries = scene.berries()
    stages = Counter("ripe" if b.ripe else "unripe" for b in berries)
    return {
        "name": scene.name,
        "growth_type": scene.growth_type.value if scene.growth_type else None,
        "sunlight": scene.sunlight,
        "plants": len(scene.plants),
        "berries": len(berries),
        "ripe": stages["ripe"],
        "unripe": stages["unripe"],
        "targets": [b.id for b in scene.targets()],
        "too_big_for_45mm": sum(1 for b in berries if b.ripe and b.diameter_mm > 45),
        "tangled": sum(1 for b in berries if b.tangled_with),
        "leaves": len(scene.leaves()),
        "length_mm": scene.table.x_end_mm - scene.table.x_start_mm,
    }


def summary_line(scene: Scene) -> str:
    """One-line description of a scene."""
    s = summary(scene)
    gt = f"type {s['growth_type']}" if s["growth_type"] else "row"
    return (
        f"{s['name']} ({gt}): {s['plants']} plants, {s['berries']} berries "
        f"({s['ripe']} ripe), {s['leaves']} leaves, sunlight {s['sunlight']:.0f}"
    )


def _check(args: argparse.Namespace) -> None:
    scene = load_scene(args.file)
    if args.json:
        print_json({"file": args.file, "valid": True, **summary(scene)})
    else:
        print(f"{args.file}: valid scene {summary_line(scene)}")


def _draw(args: argparse.Namespace) -> None:
    if not 0.05 <= args.scale <= 5:
        raise ConfigurationError("must be between 0.05 and 5 pixels per mm", key="--scale")
    out = png_path(args.png, "scene drawing")
    scene = load_scene(args.file)
    write_png(out, draw_scene(scene, args.scale), "scene drawing")
