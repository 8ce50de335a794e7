"""``harvestbot separation``: the push and offset of section 8 for given block occupancies.

For documentation and checking: ``--bottom LF,LR,R --top LF --start X,Y`` with S in mm relative
to the target (x to the right, y towards the plants; z optional, default the height of O).
"""

from __future__ import annotations

import argparse
from typing import Any

from harvestbot.cli._common import add_config_option, add_json_option, config_from_args, print_json
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId
from harvestbot.planning.blocks import size_from_diameter
from harvestbot.planning.rail import Workspace
from harvestbot.planning.separation import (
    SeparationPlan,
    blocks_from_names,
    parse_block_names,
    plan_separation,
)


def register(sub: Any) -> None:
    """Add the ``separation`` command."""
    p = sub.add_parser(
        "separation", help="obstacle-separation push and offset for given block occupancies"
    )
    p.add_argument(
        "--bottom", default="", metavar="NAMES", help="occupied bottom blocks, e.g. LF,R"
    )
    p.add_argument("--top", default="", metavar="NAMES", help="occupied top blocks, e.g. RF")
    p.add_argument(
        "--under",
        action="store_true",
        help="an obstacle hangs directly under the target (the improved rule pushes it aside)",
    )
    p.add_argument(
        "--start",
        default="0,-150",
        metavar="X,Y[,Z]",
        help="gripper start S in mm relative to the target (default 0,-150)",
    )
    p.add_argument(
        "--target",
        default="450,300,340",
        metavar="X,Y,Z",
        help="target centre in the arm frame, mm (default 450,300,340)",
    )
    p.add_argument("--diameter", type=float, default=34.0, help="target diameter, mm (default 34)")
    p.add_argument("--arm", type=int, choices=(1, 2), default=1, help="arm whose limits apply")
    p.add_argument("--rule", choices=("paper", "improved"), default=None)
    add_config_option(p)
    add_json_option(p)
    p.set_defaults(handler=_run)


def parse_numbers(text: str, key: str, counts: tuple[int, ...]) -> tuple[float, ...]:
    """``"1,2"`` -> (1.0, 2.0); ConfigurationError naming the option when malformed."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ConfigurationError(
            f"expected numbers separated by commas, got {text!r}", key=key
        ) from None
    if len(values) not in counts:
        want = " or ".join(str(c) for c in counts)
        raise ConfigurationError(f"expected {want} numbers, got {len(values)}", key=key)
    if not all(abs(v) < 1e6 for v in values):
        raise ConfigurationError(f"numbers out of range in {text!r}", key=key)
    return values


def _rel(p: Vec3, t: Vec3) -> list[float]:
    return [round(p.x - t.x, 2), round(p.y - t.y, 2), round(p.z - t.z, 2)]


def plan_to_dict(sp: SeparationPlan, target: Vec3) -> dict[str, Any]:
    """A separation plan as JSON-ready data (points absolute and relative to the target)."""
    return {
        "rule": sp.rule,
        "bottom_occupied": sorted(b.value for b in sp.bottom_occupied),
        "top_occupied": sorted(b.value for b in sp.top_occupied),
        "push_under": sp.push_under,
        "A": [round(v, 4) for v in sp.a],
        "j": sp.j,
        "C_as_printed": [round(v, 4) for v in sp.c_printed],
        "K": [round(v, 4) for v in sp.k],
        "G_push_mm": [round(sp.g_push.x, 2), round(sp.g_push.y, 2)],
        "entrance": sp.entrance,
        "target_mm": list(target.as_tuple()),
        "S_rel_mm": _rel(sp.start, target),
        "P_rel_mm": None if sp.p is None else _rel(sp.p, target),
        "O_rel_mm": _rel(sp.origin, target),
        "OM_mm": [round(sp.offset.x, 2), round(sp.offset.y, 2)],
        "M_rel_mm": _rel(sp.m, target),
        "path": [
            {
                "kind": w.kind.value,
                "position_mm": [round(v, 2) for v in w.position.as_tuple()],
                "rel_mm": _rel(w.position, target),
                "speed_mm_s": w.speed_mm_s,
            }
            for w in sp.waypoints
        ],
    }


def _run(args: argparse.Namespace) -> None:
    config = config_from_args(args)
    bottom = parse_block_names(args.bottom, "--bottom")
    top = parse_block_names(args.top, "--top")
    tx, ty, tz = parse_numbers(args.target, "--target", (3,))
    target = Vec3(tx, ty, tz)
    if not 5.0 <= args.diameter <= 90.0:
        raise ConfigurationError("must be 5-90 mm", key="--diameter")
    size = size_from_diameter(args.diameter)
    start_rel = parse_numbers(args.start, "--start", (2, 3))
    clearance = min(config.planning.approach_clearance_mm, 3 * size[2])
    dz = start_rel[2] if len(start_rel) == 3 else -(size[2] / 2 + clearance)
    start = Vec3(tx + start_rel[0], ty + start_rel[1], tz + dz)
    ws = Workspace.from_config(config.arm(ArmId(args.arm)))
    ws.require(target, "target")
    ws.require(start, "start S")
    blocks = blocks_from_names(bottom, top, config.planning.point_threshold, under=args.under)
    sp = plan_separation(
        blocks, target, size, start, config.planning, config.motion, rule=args.rule
    )
    for i, w in enumerate(sp.waypoints):
        ws.require(w.position, f"{w.kind.value} waypoint {i}")
    data = plan_to_dict(sp, target)
    if args.json:
        print_json(data)
        return
    print(_text(data))


def _fmt(v: list[float] | None) -> str:
    return "-" if v is None else "(" + ", ".join(f"{x:+.1f}" for x in v) + ")"


def _text(d: dict[str, Any]) -> str:
    lines = [
        f"rule {d['rule']}: bottom {','.join(d['bottom_occupied']) or 'none'}, "
        f"top {','.join(d['top_occupied']) or 'none'}",
        f"  A = {_fmt(d['A'])}, j = {d['j']}, C as printed = {_fmt(d['C_as_printed'])}, "
        f"K = {_fmt(d['K'])}",
        f"  G_push = {_fmt(d['G_push_mm'])} mm ({d['entrance']})",
        f"  P = {_fmt(d['P_rel_mm'])}  O = {_fmt(d['O_rel_mm'])}  OM = {_fmt(d['OM_mm'])}  "
        f"M = {_fmt(d['M_rel_mm'])} mm (relative to the target)",
        "  path: S " + _fmt(d["S_rel_mm"]),
    ]
    for w in d["path"]:
        lines.append(f"    -> {w['kind']:8s} {_fmt(w['rel_mm'])} at {w['speed_mm_s']:.0f} mm/s")
    lines.append("    -> swallow lift")
    return "\n".join(lines)
