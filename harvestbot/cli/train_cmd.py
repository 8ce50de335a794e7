"""``harvestbot train berries --photos DIR``: fit the berry classifier of photographs
(``vision/berry_classifier.py``) on annotated photos.

Candidates are what the photo pipeline finds without the classifier (light from the image, no
depth); a candidate is a berry when its box matches an annotated box at IoU >= 0.5 (greedy
one-to-one, as ``bench perception --photos`` scores). The logistic regression is fitted on
``--split`` (default ``train``) only; the decision threshold is the one with the best F1 on
``--tune-split`` (default: the training split itself), counting annotated berries that no
candidate matched as missed. Writes the weights as JSON (default: the committed
``harvestbot/vision/data/berry_classifier.json``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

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
from harvestbot.vision.berry_classifier import (
    DEFAULT_WEIGHTS,
    FEATURES,
    BerryClassifier,
    fit_logistic,
)
from harvestbot.vision.pipeline import Perception
from harvestbot.vision.scoring import match

MATCH_IOU = 0.5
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
    b.add_argument("--out", default=str(DEFAULT_OUT), metavar="FILE", help="weights JSON")
    add_config_option(b)
    add_json_option(b)
    b.set_defaults(handler=_run)


def candidates(
    config: RobotConfig, directory: str, fmt: Any, split: str
) -> tuple[np.ndarray[Any, Any], np.ndarray[Any, Any], int]:
    """Features and labels of every candidate of a split, and the number of annotated berries."""
    perception = Perception(config.vision, config.camera, config.planning, classifier=None)
    rows: list[tuple[float, ...]] = []
    labels: list[bool] = []
    truths = 0
    for photo in load_photos(directory, fmt, split):
        image = read_image(str(photo.path))
        result = perception.process(photo_frame(image, config), None)
        boxes = [tuple(float(v) for v in d.bbox_px) for d in result.detections]
        matched = {d for d, _ in match(boxes, photo.boxes, MATCH_IOU).pairs}  # type: ignore[arg-type]
        truths += len(photo.boxes)
        for k, features in enumerate(result.features):
            if features is None:
                raise ConfigurationError(
                    "the photo pipeline gave no features", source=str(photo.path)
                )
            rows.append(features)
            labels.append(k in matched)
    if not rows:
        raise ConfigurationError("no candidates found", source=f"{directory}/{split}")
    return np.array(rows, float), np.array(labels, bool), truths


def best_threshold(
    probability: np.ndarray[Any, Any], labels: np.ndarray[Any, Any], truths: int
) -> tuple[float, float]:
    """The threshold with the best F1 (candidates below it dropped) and that F1."""
    best = (0.5, -1.0)
    for t in np.linspace(0.05, 0.95, 91).tolist():
        keep = probability >= t
        tp = int(np.count_nonzero(keep & labels))
        fp = int(np.count_nonzero(keep & ~labels))
        f1 = 2 * tp / max(1, 2 * tp + fp + (truths - tp))
        if f1 > best[1]:
            best = (t, f1)
    return best


def _run(args: argparse.Namespace) -> None:
    config = config_from_args(args)
    x, y, truths = candidates(config, args.photos, args.format, args.split)
    model = fit_logistic(x, y, l2=args.l2)
    if args.tune_split:
        xt, yt, truths_t = candidates(config, args.photos, args.format, args.tune_split)
    else:
        xt, yt, truths_t = x, y, truths
    threshold, f1 = best_threshold(model.probability(xt), yt, truths_t)
    model = BerryClassifier(model.mean, model.scale, model.weights, model.bias, threshold)
    target = output_path(args.out, "weights")
    target.write_text(json.dumps(model.as_dict(), indent=1) + "\n")
    say_written(target, "berry-classifier weights")
    summary = {
        "weights": str(target),
        "fit_split": args.split,
        "candidates": len(y),
        "berries_among_candidates": int(y.sum()),
        "annotated_berries": truths,
        "tune_split": args.tune_split or args.split,
        "threshold": round(threshold, 3),
        "tune_f1_estimate": round(f1, 4),
        "weights_by_feature": dict(zip(FEATURES, model.as_dict()["weights"], strict=True)),
    }
    if args.json:
        print_json(summary)
        return
    print(
        f"berry classifier fitted on {args.split}: {len(y)} candidates, {int(y.sum())} berries "
        f"({truths} annotated); threshold {threshold:.2f} (F1 {f1:.3f} on "
        f"{args.tune_split or args.split})"
    )
