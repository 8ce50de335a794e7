"""``harvestbot bench perception``: speed of the perception pipeline on rendered 640x480 frames
(6-12 ripe berries among unripe ones and leaves), one OpenCV thread, per stage, against one bare
``cvtColor`` + ``inRange`` pass over the same frames; ``--accuracy`` adds recall, precision, 3D
error and the split rate against the renderer's ground truth across sunlight 0-400, for the
improved and the paper pipeline and for fixed thresholds (the Figure 4 effect). ``--photos DIR``
scores annotated photographs instead (``cli/photo_bench.py``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Any

import cv2
import numpy as np

from harvestbot.cli._common import config_from_args
from harvestbot.cli.photo_bench import photo_text, score_photos, write_report
from harvestbot.config.models import RobotConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.sim.render import RenderedFrame, render_frame
from harvestbot.sim.render_eval import evaluate, perception_scene
from harvestbot.vision.pipeline import Perception

HELP = "perception speed per stage vs a bare cvtColor+inRange pass (and --accuracy)"

#: Clusters per test frame: nine side by side give about 12 ripe berries in view.
BENCH_CLUSTERS = 9
SUNLIGHT_LEVELS = (0.0, 100.0, 200.0, 300.0, 400.0)
#: Accuracy scenes start at this seed: none of them was looked at while developing the detector.
ACCURACY_SEED0 = 2000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the perception benchmark."""
    parser.add_argument("--frames", type=int, default=20, help="rendered frames (default 20)")
    parser.add_argument("--repeats", type=int, default=15, help="passes over the frames")
    parser.add_argument(
        "--segmentation", choices=["paper", "improved"], default=None, help="override config"
    )
    parser.add_argument(
        "--accuracy", action="store_true", help="also measure accuracy against ground truth"
    )
    parser.add_argument(
        "--accuracy-frames", type=int, default=10, help="frames per sunlight level (default 10)"
    )
    parser.add_argument("--config", metavar="FILE", default=None, help="robot configuration TOML")
    parser.add_argument(
        "--photos",
        metavar="DIR",
        default=None,
        help="score annotated photographs in DIR instead of rendered frames",
    )
    parser.add_argument(
        "--format", choices=["yolo", "coco"], default="yolo", help="annotation layout of --photos"
    )
    parser.add_argument("--split", default=None, help="sub-folder of --photos (e.g. test)")
    parser.add_argument(
        "--report", metavar="OUT.html", default=None, help="with --photos: write an HTML report"
    )


def _frames(config: RobotConfig, count: int) -> list[tuple[RenderedFrame, float]]:
    frames = []
    for k in range(count):
        light = SUNLIGHT_LEVELS[k % len(SUNLIGHT_LEVELS)]
        scene = perception_scene(1000 + k, light, clusters=BENCH_CLUSTERS)
        frames.append((render_frame(scene, config.camera, seed=k, frame_id=k), light))
    return frames


def _stats(values: list[float]) -> dict[str, float]:
    return {
        "median": round(statistics.median(values), 3),
        "p90": round(float(np.percentile(values, 90)), 3),
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Measure; returns JSON-ready figures."""
    config = config_from_args(args)
    if args.photos is not None:
        figures, scores = score_photos(
            config, args.photos, args.format, args.split, args.segmentation
        )
        if args.report:
            figures["report"] = str(write_report(args.report, figures, scores))
        return figures
    if args.report:
        raise ConfigurationError("--report needs --photos", key="--report")
    cv2.setNumThreads(1)
    perception = Perception(
        config.vision, config.camera, config.planning, segmentation=args.segmentation
    )
    t0 = time.perf_counter()
    frames = _frames(config, max(1, args.frames))
    render_ms = (time.perf_counter() - t0) * 1000 / len(frames)
    ripe = [len(r.truth.ripe_visible(0.5)) for r, _ in frames]
    stage_ms: dict[str, list[float]] = {}
    total_ms: list[float] = []
    bare_ms: list[float] = []
    # Thread CPU time as well: on a shared machine wall time includes waiting for a core.
    total_cpu_ms: list[float] = []
    bare_cpu_ms: list[float] = []
    detections = 0
    window = perception.window(200.0).ranges()[0]
    for r, light in frames:  # warm-up: first calls allocate
        perception.process(r.frame, light)
    for _ in range(max(1, args.repeats)):
        for r, light in frames:
            t, c = time.perf_counter(), time.thread_time()
            hsv = cv2.cvtColor(r.frame.color_bgr, cv2.COLOR_BGR2HSV)
            cv2.inRange(hsv, window[0], window[1])
            bare_ms.append((time.perf_counter() - t) * 1000)
            bare_cpu_ms.append((time.thread_time() - c) * 1000)
            t, c = time.perf_counter(), time.thread_time()
            result = perception.process(r.frame, light)
            total_ms.append((time.perf_counter() - t) * 1000)
            total_cpu_ms.append((time.thread_time() - c) * 1000)
            detections += len(result.detections)
            for stage, ms in result.timings_ms.items():
                if stage != "total":
                    stage_ms.setdefault(stage, []).append(ms)
    total = statistics.median(total_ms)
    bare = statistics.median(bare_ms)
    out: dict[str, Any] = {
        "image": [config.camera.width, config.camera.height],
        "frames": len(frames),
        "repeats": args.repeats,
        "opencv_threads": cv2.getNumThreads(),
        "segmentation": perception.segmentation,
        "ripe_visible_per_frame": {
            "min": min(ripe),
            "median": statistics.median(ripe),
            "max": max(ripe),
        },
        "detections_per_frame": round(detections / (len(frames) * max(1, args.repeats)), 2),
        "render_ms_per_frame": round(render_ms, 2),
        "stages_ms": {k: _stats(v) for k, v in stage_ms.items()},
        "total": _stats(total_ms),
        "bare_pass": _stats(bare_ms),
        "total_ms": round(total, 3),
        "bare_pass_ms": round(bare, 3),
        "ratio": round(total / bare, 2) if bare > 0 else None,
        "total_cpu": _stats(total_cpu_ms),
        "bare_pass_cpu": _stats(bare_cpu_ms),
        "ratio_cpu": (
            round(statistics.median(total_cpu_ms) / statistics.median(bare_cpu_ms), 2)
            if statistics.median(bare_cpu_ms) > 0
            else None
        ),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }
    if args.accuracy:
        seeds = range(ACCURACY_SEED0, ACCURACY_SEED0 + args.accuracy_frames)
        out["accuracy"] = {
            "improved": evaluate(config, seeds, SUNLIGHT_LEVELS, segmentation="improved"),
            "paper": evaluate(config, seeds, SUNLIGHT_LEVELS, segmentation="paper"),
            "improved_fixed_thresholds": evaluate(
                config, seeds, SUNLIGHT_LEVELS, segmentation="improved", threshold_mode="fixed"
            ),
            "paper_fixed_thresholds": evaluate(
                config, seeds, SUNLIGHT_LEVELS, segmentation="paper", threshold_mode="fixed"
            ),
        }
    return out


def report(result: dict[str, Any]) -> str:
    """The figures as text."""
    if "f1" in result:
        return photo_text(result)
    w, h = result["image"]
    rv = result["ripe_visible_per_frame"]
    lines = [
        f"perception on {result['frames']} rendered {w}x{h} frames x {result['repeats']} "
        f"(ripe berries in view {rv['min']}-{rv['max']}, median {rv['median']}), "
        f"{result['opencv_threads']} OpenCV thread, segmentation {result['segmentation']}",
        f"  {'stage':<12}{'median ms':>10}{'p90 ms':>10}",
    ]
    for stage, s in result["stages_ms"].items():
        lines.append(f"  {stage:<12}{s['median']:>10.3f}{s['p90']:>10.3f}")
    lines.append(
        f"  {'total':<12}{result['total']['median']:>10.3f}{result['total']['p90']:>10.3f}"
    )
    lines.append(
        f"  {'bare pass':<12}{result['bare_pass']['median']:>10.3f}"
        f"{result['bare_pass']['p90']:>10.3f}   (cvtColor + inRange)"
    )
    lines.append(
        f"  ratio total/bare = {result['ratio']}  (render {result['render_ms_per_frame']} ms/frame)"
    )
    lines.append(
        f"  thread CPU time: total {result['total_cpu']['median']:.3f} ms, bare pass "
        f"{result['bare_pass_cpu']['median']:.3f} ms, ratio {result['ratio_cpu']}  "
        f"(load average {result['load_average_1min']})"
    )
    for name, acc in result.get("accuracy", {}).items():
        o = acc["overall"]
        lines.append(
            f"accuracy {name}: recall {o['recall']:.3f} precision {o['precision']:.3f} "
            f"F1 {o['f1']:.3f} "
            f"median 3D error {o['median_error_mm']} mm, pairs split {o['pairs_split']}/"
            f"{o['pairs']} over {acc['frames']} frames"
        )
        per = "  ".join(f"{k}:{v['recall']:.2f}" for k, v in acc["per_light"].items())
        lines.append(f"  recall per sunlight {per}")
    return "\n".join(lines)
