"""``harvestbot train berries --photos DIR``: fit the berry refiner of photographs
(``vision/refiner.py``: a tiny convolutional net that scores each colour candidate and gives the
whole berry's box) on annotated photos.

Candidates are what the photo pipeline finds without the refiner (light from the image, no
depth) in three kinds of image, so that one set of weights serves them all: the split's photos
(a candidate is a berry when its centre lies in an annotated box that holds at least half of
it; the target box is that annotation, so a fragment learns the whole berry's box), single-berry
crops cut from the same photos (40-80 px, the close view), and ``--rendered`` frames of the
simulator without their depth (a candidate is a berry as the rendered-frame accuracy judges it;
their boxes are not regressed). The net is fitted on ``--split`` (default ``train``) only, with
PyTorch (the ``train`` extra); the decision threshold is the one with the best lowest F1 of the
three kinds on ``--tune-split`` (default: the training split itself; with other rendered
scenes), scored as ``bench perception --photos`` scores (refined boxes, fragments merged, IoU 0.5;
crops at IoU 0.3). Writes the net as ONNX (default: the committed
``harvestbot/vision/data/berry_refiner.onnx``).
"""

from __future__ import annotations

import argparse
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
from harvestbot.vision.blob_features import FEATURES
from harvestbot.vision.pipeline import Perception, PerceptionResult
from harvestbot.vision.refiner import DEFAULT_WEIGHTS, THRESHOLD, Box, Refiner, suppress
from harvestbot.vision.scoring import iou_matrix, match

MATCH_IOU = 0.5
#: Rendered training scenes start here (the accuracy bench uses 2000-2009, the speed bench
#: 1000-1019), the tuning scenes at the second; sunlight cycles through RENDER_LIGHTS.
FIT_SEED0 = 5000
TUNE_SEED0 = 6000
RENDER_LIGHTS = (0.0, 100.0, 200.0, 300.0, 400.0)
#: Single-berry crops: margin round the berry's box, longer sides cycled through.
CROP_MARGIN = 0.12
CROP_MATCH_IOU = 0.3
#: A candidate belongs to an annotated berry when its centre lies in the berry's box and at
#: least this share of the candidate's box does.
OWN_SHARE = 0.5
#: Moved copies of each candidate's box in the training set; epochs; the seed.
JITTER = 8
EPOCHS = 30
SEED = 15
#: The kinds of image the refiner must judge alike (the threshold serves their lowest F1).
KINDS = ("photos", "crops", "rendered")
CROP_SIDES = (40, 48, 56, 64, 72, 80)
DEFAULT_OUT = Path(__file__).resolve().parent.parent / "vision" / "data" / DEFAULT_WEIGHTS


def register(sub: Any) -> None:
    """Add the ``train`` command group."""
    p = sub.add_parser("train", help="fit learned components on annotated data")
    group = p.add_subparsers(dest="train_name", required=True, metavar="NAME")
    b = group.add_parser("berries", help="the berry refiner of photographs (no depth)")
    b.add_argument("--photos", required=True, metavar="DIR", help="annotated photos (YOLO/COCO)")
    b.add_argument("--format", choices=["yolo", "coco"], default="yolo")
    b.add_argument("--split", default="train", help="split to fit on (default train)")
    b.add_argument("--tune-split", default=None, help="split to choose the threshold on")
    b.add_argument(
        "--rendered",
        type=int,
        default=40,
        help="rendered frames (no depth) added to the fit (half as many to the tuning)",
    )
    b.add_argument("--epochs", type=int, default=EPOCHS, help=f"passes (default {EPOCHS})")
    b.add_argument("--jitter", type=int, default=JITTER, help="moved copies of each candidate")
    b.add_argument("--seed", type=int, default=SEED, help="seed of the fit (default %(default)s)")
    b.add_argument("--out", default=str(DEFAULT_OUT), metavar="FILE", help="weights (ONNX)")
    add_config_option(b)
    add_json_option(b)
    b.set_defaults(handler=_run)


@dataclass(eq=False)
class ImageCandidates:
    """One image's candidates as the refiner sees them: the HSV image, the colour boxes and
    blob features, and what each candidate is (a ripe berry or not, None: neither) with the
    whole berry's box where known; ``truths``: the berries to find (boxes, or a count)."""

    kind: str
    hsv: Any
    boxes: list[Box]
    features: Any
    labels: list[bool | None]
    targets: list[Box | None]
    truths: list[Box] | int


@dataclass
class Candidates:
    """Every image's candidates."""

    images: list[ImageCandidates] = field(default_factory=list)

    def count(self) -> tuple[int, int, dict[str, int]]:
        """Candidates, berries among them, and berries to find per kind."""
        n = sum(len(i.boxes) for i in self.images)
        berries = sum(sum(1 for v in i.labels if v) for i in self.images)
        truths = dict.fromkeys(KINDS, 0)
        for i in self.images:
            truths[i.kind] += i.truths if isinstance(i.truths, int) else len(i.truths)
        return n, berries, truths


def assign(boxes: list[Box], truths: list[Box]) -> tuple[list[bool | None], list[Box | None]]:
    """Each candidate's annotated berry (its centre in the berry's box, ``OWN_SHARE`` of it
    inside; the best overlap among those): label and target box."""
    labels: list[bool | None] = [False] * len(boxes)
    targets: list[Box | None] = [None] * len(boxes)
    if not boxes or not truths:
        return labels, targets
    b, t = np.asarray(boxes, float), np.asarray(truths, float)
    iou = iou_matrix(boxes, truths)
    cx, cy = 0.5 * (b[:, 0] + b[:, 2])[:, None], 0.5 * (b[:, 1] + b[:, 3])[:, None]
    inside = (t[:, 0] <= cx) & (cx <= t[:, 2]) & (t[:, 1] <= cy) & (cy <= t[:, 3])
    iw = np.clip(np.minimum(b[:, 2:3], t[:, 2]) - np.maximum(b[:, 0:1], t[:, 0]), 0, None)
    ih = np.clip(np.minimum(b[:, 3:4], t[:, 3]) - np.maximum(b[:, 1:2], t[:, 1]), 0, None)
    area = np.maximum(1.0, (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1]))[:, None]
    owned = inside & (iw * ih >= OWN_SHARE * area)
    for k in np.nonzero(owned.any(axis=1))[0].tolist():
        j = int(np.argmax(np.where(owned[k], iou[k], -1.0)))
        labels[k], targets[k] = True, truths[j]
    return labels, targets


def _image(kind: str, image: Any, result: PerceptionResult, truths: list[Box]) -> ImageCandidates:
    boxes: list[Box] = [tuple(float(v) for v in d.bbox_px) for d in result.detections]  # type: ignore[misc]
    labels, targets = assign(boxes, truths)
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)  # the pipeline's hue-mirrored HSV
    return ImageCandidates(kind, hsv, boxes, _features(result), labels, targets, truths)


def _features(result: PerceptionResult) -> Any:
    rows = result.features
    if any(f is None for f in rows):
        raise ConfigurationError("the photo pipeline gave no features", key="train berries")
    return np.array(rows, float).reshape(len(rows), len(FEATURES))


def candidates(
    config: RobotConfig, directory: str, fmt: Any, split: str, *, rendered: int, seed0: int
) -> Candidates:
    """The candidates of a split's photos, of single-berry crops cut from them, and of
    ``rendered`` frames (without depth, scenes from ``seed0`` on): all that the refiner must
    judge alike."""
    perception = Perception(config.vision, config.camera, config.planning, refiner=None)
    out = Candidates()
    for k, photo in enumerate(load_photos(directory, fmt, split)):
        image = read_image(str(photo.path))
        result = perception.process(photo_frame(image, config), None)
        out.images.append(_image("photos", image, result, photo.boxes))
        for i, box in enumerate(photo.boxes):
            if any(_overlaps(box, o) for j, o in enumerate(photo.boxes) if j != i):
                continue
            crop, inside = single_berry_crop(image, box, CROP_SIDES[(k + i) % len(CROP_SIDES)])
            result = perception.process(photo_frame(crop, config), None)
            # The berry, not the annotator's margin round it, is what a crop asks for.
            out.images.append(_image("crops", crop, result, [inside]))
    for k in range(rendered):
        light = RENDER_LIGHTS[k % len(RENDER_LIGHTS)]
        frame = render_frame(perception_scene(seed0 + k, light), config.camera, seed=k)
        image = frame.frame.color_bgr
        result = perception.process(photo_frame(image, config), None)
        boxes: list[Box] = [tuple(float(v) for v in d.bbox_px) for d in result.detections]  # type: ignore[misc]
        positives = len(frame.truth.ripe_visible(0.5, RIPE_THRESHOLD))
        out.images.append(
            ImageCandidates(
                "rendered",
                cv2.cvtColor(image, cv2.COLOR_RGB2HSV),
                boxes,
                _features(result),
                detection_labels(frame, result.detections),
                [None] * len(boxes),
                positives,
            )
        )
    return out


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


def training_set(found: Candidates, *, jitter: int, seed: int) -> Any:
    """The candidates with a label (and ``jitter`` moved copies of each) as crops and targets."""
    from harvestbot.vision.refiner_training import TrainingSet, image_samples

    rng = np.random.default_rng(seed)
    parts = []
    for img in found.images:
        keep = [k for k, v in enumerate(img.labels) if v is not None]
        if not keep:
            continue
        parts.append(
            image_samples(
                img.hsv,
                [img.boxes[k] for k in keep],
                img.features[keep],
                [bool(img.labels[k]) for k in keep],
                [img.targets[k] for k in keep],
                jitter=jitter,
                upside_down=img.kind == "photos",
                rng=rng,
            )
        )
    if not parts:
        raise ConfigurationError("no candidates found", key="--photos")
    return TrainingSet.join(parts)


def judged(refiner: Refiner, img: ImageCandidates) -> tuple[Any, Any]:
    """Each candidate's probability and refined box (image pixels)."""
    if not img.boxes:
        return np.zeros(0), np.zeros((0, 4))
    return refiner.refine(img.hsv, img.boxes, img.features)


def kind_f1(found: Candidates, scored: list[tuple[Any, Any]], kind: str, threshold: float) -> float:
    """F1 of one kind of image at a threshold, as the pipeline would report it: candidates
    below the threshold dropped, fragments merged into the likeliest, refined boxes matched
    (IoU 0.5; crops 0.3, the berry not its margin); rendered frames judged per candidate."""
    tp = fp = truths = 0
    for img, (probability, boxes) in zip(found.images, scored, strict=True):
        if img.kind != kind:
            continue
        over = np.nonzero(probability >= threshold)[0]
        kept = over[suppress(boxes[over], probability[over])] if over.size else over
        if isinstance(img.truths, int):
            truths += img.truths
            hits = sum(1 for k in kept.tolist() if img.labels[k])
            tp += hits
            fp += sum(1 for k in kept.tolist() if img.labels[k] is False)
            continue
        truths += len(img.truths)
        iou = CROP_MATCH_IOU if kind == "crops" else MATCH_IOU
        pairs = match([tuple(b) for b in boxes[kept].tolist()], img.truths, iou).pairs
        tp += len(pairs)
        fp += len(kept) - len(pairs)
    return round(2 * tp / max(1, 2 * tp + fp + (truths - tp)), 4)


def best_threshold(found: Candidates, refiner: Refiner) -> tuple[float, dict[str, float]]:
    """The threshold with the best lowest F1 over the kinds of image present, and the F1 of
    each kind there."""
    scored = [judged(refiner, img) for img in found.images]
    present = [k for k, n in found.count()[2].items() if n]
    best: tuple[float, dict[str, float]] = (THRESHOLD, {})
    best_low = -1.0
    for t in np.linspace(0.1, 0.9, 33).tolist():
        f1s = {kind: kind_f1(found, scored, kind, t) for kind in present}
        low = min(f1s.values(), default=0.0)
        if low > best_low + 1e-9:
            best, best_low = (round(t, 3), f1s), low
    return best


def _run(args: argparse.Namespace) -> None:
    try:
        from harvestbot.vision import refiner_training
    except ImportError as e:
        raise ConfigurationError(
            f"training needs PyTorch and onnx (pip install -e '.[train]'): {e}", key="train"
        ) from None
    config = config_from_args(args)
    target = output_path(args.out, "weights")  # before the fit: a bad path fails at once
    fit = candidates(
        config, args.photos, args.format, args.split, rendered=args.rendered, seed0=FIT_SEED0
    )
    data = training_set(fit, jitter=args.jitter, seed=args.seed)
    net, loss = refiner_training.fit(data, epochs=args.epochs, seed=args.seed)
    if args.tune_split:
        tune = candidates(
            config, args.photos, args.format, args.tune_split,
            rendered=args.rendered // 2, seed0=TUNE_SEED0,
        )  # fmt: skip
    else:
        tune = fit
    draft = Refiner(refiner_training.onnx_bytes(net, THRESHOLD), "the fitted net")
    threshold, f1 = best_threshold(tune, draft)
    target.write_bytes(refiner_training.onnx_bytes(net, threshold))
    Refiner.from_file(target)  # what the pipeline will read
    say_written(target, "berry-refiner weights (ONNX)")
    n, berries, truths = fit.count()
    summary = {
        "weights": str(target),
        "fit_split": args.split,
        "candidates": n,
        "berries_among_candidates": berries,
        "berries_to_find": sum(truths.values()),
        "training_crops": len(data.labels),
        "rendered_frames": args.rendered,
        "epochs": args.epochs,
        "seed": args.seed,
        **loss,
        "tune_split": args.tune_split or args.split,
        "threshold": threshold,
        "tune_f1_estimate": f1,
    }
    if args.json:
        print_json(summary)
        return
    print(
        f"berry refiner fitted on {args.split} (photos, their single-berry crops, "
        f"{args.rendered} rendered frames): {n} candidates, {berries} berries "
        f"({sum(truths.values())} to find), {len(data.labels)} crops, {args.epochs} epochs; "
        f"threshold {threshold:.2f} (F1 on {args.tune_split or args.split}: "
        + ", ".join(f"{k} {v:.3f}" for k, v in f1.items())
        + ")"
    )
