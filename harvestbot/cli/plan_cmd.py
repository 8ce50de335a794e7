"""``harvestbot plan SCENE.yaml``: perceive one image area (or take its ground truth) and plan the
harvest: the order per arm, each pick's waypoints and the predicted makespan.

Without ``--truth`` the scene is rendered (``harvestbot.sim.render.render_frame``) and perceived
(``harvestbot.vision.pipeline.Perception``), with the base at the scene's origin; with ``--truth``
the targets are the scene's ripe berries (``--marked-only``: ``Scene.targets()``) with blocks
counted from the scene's geometry (``harvestbot.sim.truth_blocks``). ``--png`` draws the top view
with blocks and push vectors above a timeline of both arms' x occupancy (x aligned with the top
view, time downwards).
"""

from __future__ import annotations

import argparse
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.cli._common import (
    add_config_option,
    add_json_option,
    config_from_args,
    png_path,
    print_json,
    write_png,
)
from harvestbot.config.models import RobotConfig
from harvestbot.core import figure
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import ArmId, BlockName, Target
from harvestbot.planning.blocks import Layer, block_boxes, size_from_diameter
from harvestbot.planning.order import OrderPlan, Unreachable, plan_order
from harvestbot.sim.draw import ripeness_bgr
from harvestbot.sim.scene import Scene, load_scene
from harvestbot.sim.truth_blocks import truth_targets

Image = npt.NDArray[np.uint8]
ARM_BGR = {ArmId.ARM1: (200, 90, 30), ArmId.ARM2: (30, 140, 230)}


def register(sub: Any) -> None:
    """Add the ``plan`` command."""
    p = sub.add_parser("plan", help="perceive a scene and plan its harvest (order, waypoints)")
    p.add_argument("scene", metavar="SCENE.yaml")
    p.add_argument("--arms", type=int, choices=(1, 2), default=None, help="default: planning.arms")
    p.add_argument(
        "--order", choices=("paper", "optimal"), default=None, help="default: planning.order"
    )
    p.add_argument("--rule", choices=("paper", "improved"), default=None, help="separation rule")
    p.add_argument("--truth", action="store_true", help="use the scene's ground truth")
    p.add_argument(
        "--marked-only",
        action="store_true",
        help="with --truth: only the scene's marked targets (default: every ripe berry)",
    )
    p.add_argument("--png", metavar="OUT", help="draw top view and timeline to this PNG")
    add_config_option(p)
    add_json_option(p)
    p.set_defaults(handler=_run)


def perceived_targets(scene: Scene, config: RobotConfig) -> tuple[list[Target], list[Unreachable]]:
    """Render the scene and run the perception pipeline; detections without depth are returned
    as unreachable."""
    try:
        from harvestbot.sim.render import render_frame
        from harvestbot.vision.pipeline import Perception
    except ImportError as e:  # another part of the project not installed in this checkout
        raise ConfigurationError(
            f"perception is not available ({e}); use --truth", key="plan"
        ) from None
    rendered = render_frame(scene, config.camera)
    perception = Perception(config.vision, config.camera, config.planning)
    result = perception.process(rendered.frame, scene.sunlight)
    targets: list[Target] = []
    bad: list[Unreachable] = []
    for i, d in enumerate(result.detections, start=1):
        tid = f"d{i}"
        if d.xyz_mm is None or d.diameter_mm is None or d.blocks is None:
            bad.append(Unreachable(tid, "detected without usable depth"))
            continue
        targets.append(Target(tid, d.xyz_mm, d.diameter_mm, d.blocks))
    return targets, bad


def plan_to_dict(plan: OrderPlan, targets: list[Target]) -> dict[str, Any]:
    """The plan as JSON-ready data."""
    pos = {t.target_id: t for t in targets}
    arms = []
    for a in plan.arms:
        picks = []
        for p in a.picks:
            sep = p.task.plan.separation
            t = pos[p.task.target_id]
            picks.append(
                {
                    "target": p.task.target_id,
                    "position_mm": [round(v, 1) for v in t.position.as_tuple()],
                    "start_s": round(p.start_s, 3),
                    "end_s": round(p.end_s, 3),
                    "duration_s": round(p.task.plan.duration_s, 3),
                    "bottom": sorted(b.value for b in sep.bottom_occupied),
                    "top": sorted(b.value for b in sep.top_occupied),
                    "G_push_mm": [round(sep.g_push.x, 1), round(sep.g_push.y, 1)],
                    "OM_mm": [round(sep.offset.x, 2), round(sep.offset.y, 2)],
                    "waypoints": [
                        {
                            "kind": w.kind.value,
                            "position_mm": [round(v, 1) for v in w.position.as_tuple()],
                            "speed_mm_s": w.speed_mm_s,
                        }
                        for w in p.task.plan.waypoints
                    ],
                }
            )
        arms.append(
            {
                "arm": int(a.arm),
                "direction": a.direction,
                "order": list(a.targets),
                "finish_s": round(a.finish_s, 3),
                "wait_s": round(a.wait_s, 3),
                "picks": picks,
            }
        )
    return {
        "method": plan.method,
        "makespan_s": round(plan.makespan_s, 3),
        "boundary_x_mm": plan.boundary_x_mm,
        "retreats": plan.retreats,
        "safety_violations": len(plan.violations()),
        "arms": arms,
        "unreachable": [{"target": u.target_id, "reason": u.reason} for u in plan.unreachable],
    }


def _run(args: argparse.Namespace) -> None:
    config = config_from_args(args)
    out = png_path(args.png, "plan drawing") if args.png else None
    scene = load_scene(args.scene)
    if args.truth:
        targets = truth_targets(
            scene, config.camera, config.planning.point_threshold, marked_only=args.marked_only
        )
        extra: list[Unreachable] = []
    else:
        targets, extra = perceived_targets(scene, config)
    arms = config.planning.arms if args.arms is None else args.arms
    order = config.planning.order if args.order is None else args.order
    method = "one_arm" if arms == 1 else order
    plan = plan_order(targets, arms, config, method, rule=args.rule)
    data = plan_to_dict(plan, targets)
    data["source"] = "truth" if args.truth else "perception"
    data["scene"] = scene.name
    data["unreachable"] += [{"target": u.target_id, "reason": u.reason} for u in extra]
    if out is not None:
        write_png(out, draw_plan(scene, targets, plan, config), "plan drawing")
    if args.json:
        print_json(data)
        return
    print(_text(data))


def _text(d: dict[str, Any]) -> str:
    lines = [
        f"{d['scene']}: {d['method']} order from {d['source']}, makespan {d['makespan_s']:.2f} s, "
        f"{d['retreats']} retreats, {d['safety_violations']} safety violations"
    ]
    for a in d["arms"]:
        lines.append(
            f"  arm{a['arm']} ({a['direction']}): {', '.join(a['order']) or 'nothing'}; "
            f"done at {a['finish_s']:.2f} s, waited {a['wait_s']:.2f} s"
        )
        for p in a["picks"]:
            x, y, z = p["position_mm"]
            lines.append(
                f"    {p['target']} at ({x:.0f}, {y:.0f}, {z:.0f}) mm: {p['start_s']:.2f}-"
                f"{p['end_s']:.2f} s, bottom {','.join(p['bottom']) or '-'}, top "
                f"{','.join(p['top']) or '-'}, push {p['G_push_mm']}"
            )
            for w in p["waypoints"]:
                wx, wy, wz = w["position_mm"]
                lines.append(
                    f"      {w['kind']:11s} ({wx:7.1f}, {wy:6.1f}, {wz:6.1f}) @ "
                    f"{w['speed_mm_s']:.0f} mm/s"
                )
    for u in d["unreachable"]:
        lines.append(f"  unreachable {u['target']}: {u['reason']}")
    return "\n".join(lines)


#: Drawing scale (pixels per mm) and the time axis (pixels per second) of the PNG.
_PX_PER_MM = 0.8
_PX_PER_S = 14.0
_PUSH: figure.BGR = (0, 0, 200)
_OFFSET: figure.BGR = (120, 0, 120)
_TABLE: figure.BGR = (215, 215, 215)


def _legend() -> list[figure.LegendEntry]:
    return [
        figure.LegendEntry("arm1: target ring, timeline", ARM_BGR[ArmId.ARM1], "ring"),
        figure.LegendEntry("arm2: target ring, timeline", ARM_BGR[ArmId.ARM2], "ring"),
        figure.LegendEntry("target no arm can reach", (0, 0, 255), "ring"),
        figure.LegendEntry("berry (colour = ripeness)", ripeness_bgr(1.0), "dot"),
        figure.LegendEntry("bottom block, occupied", (90, 170, 90), "outline"),
        figure.LegendEntry("bottom block, free", (200, 200, 200), "outline"),
        figure.LegendEntry("push vector (separation)", _PUSH, "arrow"),
        figure.LegendEntry("offset approach point", _OFFSET, "dot"),
        figure.LegendEntry("table edge (plants beyond)", _TABLE, "box"),
        figure.LegendEntry("timeline: pick / separate", (90, 90, 90), "box"),
        figure.LegendEntry("timeline: travel, waiting", (90, 90, 90), "outline"),
    ]


def draw_plan(scene: Scene, targets: list[Target], plan: OrderPlan, config: RobotConfig) -> Image:
    """Top view (x-y) with berries, target blocks and push vectors, above both arms' timeline
    (the x each arm occupies against time, time downwards); title, axes in mm and s, legend."""
    k = _PX_PER_MM
    x0, x1 = -50.0, config.rail.length_mm + 50.0
    y0, y1 = 150.0, scene.table.front_y_mm + scene.table.depth_mm
    t_end = max(plan.makespan_s, 1.0)
    img, (top, timeline) = figure.stacked_figure(
        round((x1 - x0) * k),
        (x0, x1),
        [
            figure.Panel(round((y1 - y0) * k), y0, y1),
            figure.Panel(max(90, round(t_end * _PX_PER_S)), 0.0, t_end, y_up=False),
        ],
        _legend(),
    )
    figure.draw_axes(img, top, "x (mm, arm frame)", "y (mm, towards the plants)")
    figure.draw_axes(
        img, timeline, "x (mm, arm frame)", "time (s, downwards): the x range each arm occupies"
    )
    px = top.px
    t = scene.table
    cv2.rectangle(img, px(t.x_start_mm, t.front_y_mm), px(t.x_end_mm, y1), _TABLE, -1)
    for b in scene.berries():
        c = px(b.center_mm[0], b.center_mm[1])
        cv2.circle(img, c, max(2, round(b.diameter_mm / 2 * k)), ripeness_bgr(b.ripeness), -1)
    assigned = {tid: a.arm for a in plan.arms for tid in a.targets}
    number = {tid: i + 1 for a in plan.arms for i, tid in enumerate(a.targets)}
    placer = figure.LabelPlacer(img)
    for tg in targets:
        boxes = block_boxes(tg.position, size_from_diameter(tg.diameter_mm))
        occupied = tg.blocks.bottom_occupied
        for name in BlockName:
            box = boxes[(Layer.BOTTOM, name)]
            colour = (90, 170, 90) if name in occupied else (200, 200, 200)
            cv2.rectangle(img, px(box.lo.x, box.lo.y), px(box.hi.x, box.hi.y), colour, 1)
        arm = assigned.get(tg.target_id)
        colour = ARM_BGR.get(arm, (0, 0, 0)) if arm is not None else (0, 0, 255)
        c = px(tg.position.x, tg.position.y)
        cv2.circle(img, c, max(3, round(tg.diameter_mm / 2 * k)), colour, 2)
        label = f"#{number[tg.target_id]}" if tg.target_id in number else "x"
        placer.place(label, (c[0] + 4, c[1]), figure.LABEL, colour)
    for a in plan.arms:
        for p in a.picks:
            sep = p.task.plan.separation
            if sep.p is not None:
                cv2.arrowedLine(
                    img,
                    px(sep.p.x, sep.p.y),
                    px(sep.origin.x, sep.origin.y),
                    _PUSH,
                    2,
                    tipLength=0.3,
                )
            if sep.offset.norm() > 0:
                cv2.circle(img, px(sep.m.x, sep.m.y), 3, _OFFSET, -1)
    for a in plan.arms:
        colour = ARM_BGR[a.arm]
        for span in a.spans:
            if span.t1_s <= span.t0_s:
                continue
            pa = timeline.px(span.x_lo_mm, span.t0_s)
            pb = timeline.px(span.x_hi_mm, span.t1_s)
            fill = -1 if span.what in ("pick", "separate") else 1
            cv2.rectangle(img, pa, (max(pb[0], pa[0] + 1), max(pb[1], pa[1] + 1)), colour, fill)
    arms = ", ".join(f"arm{a.arm.value} {len(a.targets)}" for a in plan.arms)
    figure.title(
        img,
        f"Harvest plan for {scene.name}: {plan.method}, makespan {plan.makespan_s:.1f} s",
        f"{len(targets)} target{'' if len(targets) == 1 else 's'} ({arms}); #k = k-th pick of "
        "that arm; top view above, each arm's occupancy of the rail below",
    )
    return img
