"""``harvestbot train berries --photos DIR``: fit the berry classifier of photographs
(``vision/berry_classifier.py``) on annotated photos.

Candidates are what the photo pipeline finds without the classifier (light from the image, no
depth) in three kinds of image, so that one set of weights serves them all: the split's photos
(a candidate is a berry when its box matches an annotated box at IoU >= 0.5, greedy one-to-one,
as ``bench perception --photos`` scores), single-berry crops cut from the same photos (40-80
px, the close view), and ``--rendered`` frames of the simulator without their depth (a candidate
is a berry as the rendered-frame accuracy judges it). The logistic regression is fitted on
``--split`` (default ``train``) only; the decision threshold is the one with the best F1 on
``--tune-split`` (default: the training split itself; with other rendered scenes) for the
mean of the three kinds' F1, counting berries that no candidate matched as missed. Writes the
weights as JSON (default: the committed ``harvestbot/vision/data/berry_classifier.json``).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from harvestbot.cli._common import (
    add_config_option,
    add_json_option,
    config_from_args,
    output_path,
    print_json,
    say_written,
)
from harvestbot.cli.detect_cmd import photo_frame, read_image
from harvestbot.cli.photo_sets import load_photos
from harvestbot.config.models import RobotConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import RIPE_THRESHOLD
from harvestbot.sim.render import render_frame
from harvestbot.sim.render_eval import detection_labels, perception_scene
from harvestbot.vision.berry_classifier import (
    DEFAULT_WEIGHTS,
    FEATURES,
    BerryClassifier,
    fit_logistic,
)
from harvestbot.vision.pipeline import Perception, PerceptionResult
from harvestbot.vision.scoring import match

MATCH_IOU = 0.5
#: Rendered training scenes start here (the accuracy bench uses 2000-2009, the speed bench
#: 1000-1019), the tuning scenes at the second; sunlight cycles through RENDER_LIGHTS.
FIT_SEED0 = 5000
TUNE_SEED0 = 6000
RENDER_LIGHTS = (0.0, 100.0, 200.0, 300.0, 400.0)
#: Single-berry crops: margin round the berry's box, longer sides cycled through.
CROP_MARGIN = 0.12
CROP_MATCH_IOU = 0.3
#: The kinds of image the classifier must judge alike (the threshold serves their mean F1).
KINDS = ("photos", "crops", "rendered")
CROP_SIDES = (40, 48, 56, 64, 72, 80)
DEFAULT_OUT = Path(__file__).resolve().parent.parent / "vision" / "data" / DEFAULT_WEIGHTS


def register(sub: Any) -> None:
    """Add the ``train`` command group."""
    p = sub.add_parser("train", help="fit learned components on annotated data")
    group = p.add_subparsers(dest="train_name", required=True, metavar="NAME")
    b = group.add_parser("berries", help="the berry classifier of photographs (no depth)")
    b.add_argument("--photos", required=True, metavar="DIR", help="annotated photos (YOLO/COCO)")
    b.add_argument("--format", choices=["yolo", "coco"], default="yolo")
    b.add_argument("--split", default="train", help="split to fit on (default train)")
    b.add_argument("--tune-split", default=None, help="split to choose the threshold on")
    b.add_argument("--l2", type=float, default=1e-2, help="L2 regularisation (default 0.01)")
    b.add_argument(
        "--rendered",
        type=int,
        default=40,
        help="rendered frames (no depth) added to the fit (half as many to the tuning)",
    )
    b.add_argument("--out", default=str(DEFAULT_OUT), metavar="FILE", help="weights JSON")
    add_config_option(b)
    add_json_option(b)
    b.set_defaults(handler=_run)


@dataclass
class Samples:
    """Candidates' features and labels, and how many berries were there to find."""

    rows: list[tuple[float, ...]] = field(default_factory=list)
    labels: list[bool] = field(default_factory=list)
    #: The kind of image of each row (one of KINDS), and the berries to find per kind.
    kinds: list[str] = field(default_factory=list)
    truths: dict[str, int] = field(default_factory=lambda: dict.fromkeys(KINDS, 0))

    def add(
        self,
        kind: str,
        result: PerceptionResult,
        labels: list[bool | None],
        truths: int,
        source: str,
    ) -> None:
        """One image's candidates (None labels: neither right nor wrong, left out)."""
        for features, label in zip(result.features, labels, strict=True):
            if features is None:
                raise ConfigurationError("the photo pipeline gave no features", source=source)
            if label is not None:
                self.rows.append(features)
                self.labels.append(label)
                self.kinds.append(kind)
        self.truths[kind] += truths

    def arrays(self) -> tuple[np.ndarray[Any, Any], np.ndarray[Any, Any], np.ndarray[Any, Any]]:
        """Features, labels and kinds as arrays."""
        if not self.rows:
            raise ConfigurationError("no candidates found", key="--photos")
        return np.array(self.rows, float), np.array(self.labels, bool), np.array(self.kinds)


def _box_labels(
    result: PerceptionResult, truths: list[Any], min_iou: float = MATCH_IOU
) -> list[bool | None]:
    boxes = [tuple(float(v) for v in d.bbox_px) for d in result.detections]
    matched = {d for d, _ in match(boxes, truths, min_iou).pairs}  # type: ignore[arg-type]
    return [k in matched for k in range(len(boxes))]


def candidates(
    config: RobotConfig, directory: str, fmt: Any, split: str, *, rendered: int, seed0: int
) -> Samples:
    """The candidates of a split's photos, of single-berry crops cut from them, and of
    ``rendered`` frames (without depth, scenes from ``seed0`` on): all that the classifier must
    judge alike."""
    perception = Perception(config.vision, config.camera, config.planning, classifier=None)
    samples = Samples()
    for k, photo in enumerate(load_photos(directory, fmt, split)):
        image = read_image(str(photo.path))
        result = perception.process(photo_frame(image, config), None)
        labels = _box_labels(result, photo.boxes)
        samples.add("photos", result, labels, len(photo.boxes), str(photo.path))
        for i, box in enumerate(photo.boxes):
            if any(_overlaps(box, o) for j, o in enumerate(photo.boxes) if j != i):
                continue
            crop, inside = single_berry_crop(image, box, CROP_SIDES[(k + i) % len(CROP_SIDES)])
            result = perception.process(photo_frame(crop, config), None)
            # The berry, not the annotator's margin round it, is what a crop asks for.
            labels = _box_labels(result, [inside], CROP_MATCH_IOU)
            samples.add("crops", result, labels, 1, f"{photo.path} crop {i}")
    for k in range(rendered):
        light = RENDER_LIGHTS[k % len(RENDER_LIGHTS)]
        frame = render_frame(perception_scene(seed0 + k, light), config.camera, seed=k)
        image = frame.frame.color_bgr
        result = perception.process(photo_frame(image, config), None)
        labels = detection_labels(frame, result.detections)
        positives = len(frame.truth.ripe_visible(0.5, RIPE_THRESHOLD))
        samples.add("rendered", result, labels, positives, f"rendered {seed0 + k}")
    return samples


def _overlaps(a: Any, b: Any) -> bool:
    return bool(min(a[2], b[2]) > max(a[0], b[0]) and min(a[3], b[3]) > max(a[1], b[1]))


def single_berry_crop(image: Any, box: Any, side: int) -> tuple[Any, tuple[float, ...]]:
    """The berry of ``box`` cut with ``CROP_MARGIN`` round it, its longer side resized to
    ``side`` px (a close view that the berry fills), and the berry's box in the crop."""
    h, w = image.shape[:2]
    x0, y0, x1, y1 = box
    mx, my = CROP_MARGIN * (x1 - x0), CROP_MARGIN * (y1 - y0)
    cx0, cy0 = max(0, round(x0 - mx)), max(0, round(y0 - my))
    cx1, cy1 = min(w, round(x1 + mx)), min(h, round(y1 + my))
    crop = image[cy0:cy1, cx0:cx1]
    f = side / max(crop.shape[:2])
    size = (max(1, round(crop.shape[1] * f)), max(1, round(crop.shape[0] * f)))
    small = cv2.resize(crop, size, interpolation=cv2.INTER_AREA)
    inside = ((x0 - cx0) * f, (y0 - cy0) * f, (x1 - cx0) * f, (y1 - cy0) * f)
    return small, inside


def best_threshold(
    probability: np.ndarray[Any, Any],
    labels: np.ndarray[Any, Any],
    kinds: np.ndarray[Any, Any],
    truths: dict[str, int],
) -> tuple[float, dict[str, float]]:
    """The threshold with the best mean F1 over the kinds of image present (candidates below
    it dropped; berries no candidate matched count as missed), and the F1 of each kind there."""
    present = [k for k in KINDS if truths.get(k)]
    best: tuple[float, dict[str, float]] = (0.5, {})
    best_mean = -1.0
    for t in np.linspace(0.05, 0.95, 91).tolist():
        keep = probability >= t
        f1s = {}
        for kind in present:
            of = kinds == kind
            tp = int(np.count_nonzero(keep & labels & of))
            fp = int(np.count_nonzero(keep & ~labels & of))
            f1s[kind] = round(2 * tp / max(1, 2 * tp + fp + (truths[kind] - tp)), 4)
        mean = min(f1s.values(), default=0.0)
        if mean > best_mean:
            best, best_mean = (t, f1s), mean
    return best


def _run(args: argparse.Namespace) -> None:
    config = config_from_args(args)
    fit = candidates(
        config, args.photos, args.format, args.split, rendered=args.rendered, seed0=FIT_SEED0
    )
    x, y, _ = fit.arrays()
    truths = sum(fit.truths.values())
    model = fit_logistic(x, y, l2=args.l2)
    if args.tune_split:
        tune = candidates(
            config, args.photos, args.format, args.tune_split,
            rendered=args.rendered // 2, seed0=TUNE_SEED0,
        )  # fmt: skip
    else:
        tune = fit
    xt, yt, kt = tune.arrays()
    threshold, f1 = best_threshold(model.probability(xt), yt, kt, tune.truths)
    model = BerryClassifier(model.mean, model.scale, model.weights, model.bias, threshold)
    target = output_path(args.out, "weights")
    target.write_text(json.dumps(model.as_dict(), indent=1) + "\n")
    say_written(target, "berry-classifier weights")
    summary = {
        "weights": str(target),
        "fit_split": args.split,
        "candidates": len(y),
        "berries_among_candidates": int(y.sum()),
        "berries_to_find": truths,
        "rendered_frames": args.rendered,
        "tune_split": args.tune_split or args.split,
        "threshold": round(threshold, 3),
        "tune_f1_estimate": f1,
        "weights_by_feature": dict(zip(FEATURES, model.as_dict()["weights"], strict=True)),
    }
    if args.json:
        print_json(summary)
        return
    print(
        f"berry classifier fitted on {args.split} (photos, their single-berry crops, "
        f"{args.rendered} rendered frames): {len(y)} candidates, {int(y.sum())} berries "
        f"({truths} to find); threshold {threshold:.2f} (F1 on "
        f"{args.tune_split or args.split}: "
        + ", ".join(f"{k} {v:.3f}" for k, v in f1.items())
        + ")"
    )
