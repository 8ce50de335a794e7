"""Scoring the detector on annotated photographs (``bench perception --photos DIR``): precision,
recall and F1 at IoU 0.5 and 0.3, time per image in ms per megapixel, and an HTML report with a
contact sheet of the worst images (found, missed and false boxes drawn)."""

from __future__ import annotations

import base64
import html
import os
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from harvestbot.cli._common import output_path, say_written
from harvestbot.cli.detect_cmd import photo_frame, photo_perception, read_image
from harvestbot.cli.photo_sets import PhotoFormat, load_photos
from harvestbot.config.models import RobotConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.vision.scoring import Box, Matching, Tally, match

IOU_LEVELS = (0.5, 0.3)
#: A fixed red window for the bare pass the pipeline's time is compared with.
BARE_LO, BARE_HI = np.array([0, 100, 60], np.uint8), np.array([10, 255, 255], np.uint8)
#: Images shown on the report's contact sheet, worst first.
WORST_SHOWN = 12
#: Contact-sheet tile width in pixels.
TILE_PX = 400
#: BGR colours of the contact sheet (and the legend's CSS colours).
FOUND, MISSED, FALSE = (60, 200, 60), (40, 40, 230), (0, 140, 255)


@dataclass(frozen=True, slots=True)
class ImageScore:
    """One image's detections and its matching at IoU 0.5."""

    path: Path
    detections: list[Box]
    truths: list[Box]
    matching: Matching
    ms: float
    megapixels: float

    @property
    def errors(self) -> int:
        """Missed plus false boxes."""
        return len(self.matching.missed) + len(self.matching.false_positives)


def score_photos(
    config: RobotConfig,
    directory: str,
    fmt: PhotoFormat,
    split: str | None,
    segmentation: Any = None,
) -> tuple[dict[str, Any], list[ImageScore]]:
    """Run the detector (``--light auto``, no depth) over a set: figures, per-image scores."""
    photos = load_photos(directory, fmt, split)
    perception = photo_perception(config, segmentation)
    cv2.setNumThreads(1)
    tallies = {level: Tally() for level in IOU_LEVELS}
    scores: list[ImageScore] = []
    cpu_ms: list[float] = []  # thread CPU time per megapixel (wall time includes waiting)
    bare_ms: list[float] = []  # the bare colour conversion and threshold of the same image
    for photo in photos:
        image = read_image(str(photo.path))
        frame = photo_frame(image, config)
        t = time.perf_counter()
        cv2.inRange(cv2.cvtColor(image, cv2.COLOR_BGR2HSV), BARE_LO, BARE_HI)
        bare_ms.append((time.perf_counter() - t) * 1000)
        t, c = time.perf_counter(), time.thread_time()
        result = perception.process(frame, None)
        ms = (time.perf_counter() - t) * 1000
        cpu_ms.append((time.thread_time() - c) * 1000 / (image.shape[0] * image.shape[1] / 1e6))
        dets: list[Box] = [tuple(float(v) for v in d.bbox_px) for d in result.detections]  # type: ignore[misc]
        for level, tally in tallies.items():
            m = match(dets, photo.boxes, level)
            tally.add(m)
            if level == IOU_LEVELS[0]:
                scores.append(
                    ImageScore(
                        photo.path, dets, photo.boxes, m, ms, image.shape[0] * image.shape[1] / 1e6
                    )
                )
    per_mp = [s.ms / s.megapixels for s in scores]
    # Per image: berries annotated vs berries found (the single-berry crop case: ripe vs unripe).
    with_berries = [s for s in scores if s.truths]
    without = [s for s in scores if not s.truths]
    right = sum(1 for s in with_berries if s.detections) + sum(
        1 for s in without if not s.detections
    )
    main = tallies[IOU_LEVELS[0]].as_dict()
    figures: dict[str, Any] = {
        "photos": str(directory),
        "split": split,
        "format": fmt,
        "images": len(scores),
        "truth_boxes": sum(len(s.truths) for s in scores),
        "segmentation": perception.segmentation,
        "f1": main["f1"],
        "precision": main["precision"],
        "recall": main["recall"],
        "iou": {f"{level:.1f}": t.as_dict() for level, t in tallies.items()},
        "image_level": {
            "accuracy": round(right / len(scores), 4),
            "images_with_berries": len(with_berries),
            "found_in_them": sum(1 for s in with_berries if s.detections),
            "images_without": len(without),
            "clear_in_them": sum(1 for s in without if not s.detections),
        },
        "ms_per_megapixel": {
            "median": round(statistics.median(per_mp), 2),
            "p90": round(float(np.percentile(per_mp, 90)), 2),
        },
        "cpu_ms_per_megapixel_median": round(statistics.median(cpu_ms), 2),
        # Load-independent: time over the bare cvtColor + inRange pass on the same image.
        "ratio_to_bare_pass": round(
            statistics.median(s.ms / max(b, 1e-6) for s, b in zip(scores, bare_ms, strict=True)),
            2,
        ),
        "ms_per_image_median": round(statistics.median(s.ms for s in scores), 2),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }
    return figures, scores


def photo_text(figures: dict[str, Any]) -> str:
    """The photo figures as text."""
    lines = [
        f"perception on {figures['images']} photos of {figures['photos']}"
        f"{' (' + figures['split'] + ')' if figures['split'] else ''}, "
        f"{figures['truth_boxes']} annotated berries, segmentation {figures['segmentation']}"
    ]
    for level, t in figures["iou"].items():
        lines.append(
            f"  IoU >= {level}: precision {t['precision']:.3f} recall {t['recall']:.3f} "
            f"F1 {t['f1']:.3f}  (found {t['true_positives']}, false {t['false_positives']}, "
            f"missed {t['missed']})"
        )
    il = figures["image_level"]
    lines.append(
        f"  per image (berry annotated = berry found): {il['accuracy']:.3f}  "
        f"(found in {il['found_in_them']}/{il['images_with_berries']} with berries, nothing in "
        f"{il['clear_in_them']}/{il['images_without']} without)"
    )
    mp = figures["ms_per_megapixel"]
    lines.append(
        f"  time {mp['median']} ms per megapixel median (p90 {mp['p90']}), "
        f"{figures['ms_per_image_median']} ms per image, thread CPU "
        f"{figures['cpu_ms_per_megapixel_median']} ms per megapixel, "
        f"{figures['ratio_to_bare_pass']}x the bare cvtColor+inRange pass  "
        f"(load average {figures['load_average_1min']})"
    )
    return "\n".join(lines)


def _tile(score: ImageScore) -> np.ndarray[Any, Any]:
    """The image with found (green), missed (red) and false (orange) boxes, TILE_PX wide."""
    image = read_image(str(score.path))
    f = TILE_PX / image.shape[1]
    tile = cv2.resize(
        image, (TILE_PX, max(1, round(image.shape[0] * f))), interpolation=cv2.INTER_AREA
    )
    m = score.matching

    def box(b: Box, colour: tuple[int, int, int], width: int) -> None:
        p0 = (round(b[0] * f), round(b[1] * f))
        p1 = (round(b[2] * f) - 1, round(b[3] * f) - 1)
        cv2.rectangle(tile, p0, p1, colour, width)

    for d, _ in m.pairs:
        box(score.detections[d], FOUND, 2)
    for t in m.missed:
        box(score.truths[t], MISSED, 2)
    for d in m.false_positives:
        box(score.detections[d], FALSE, 1)
    return tile


def _css(bgr: tuple[int, int, int]) -> str:
    return f"rgb({bgr[2]},{bgr[1]},{bgr[0]})"


def write_report(path: str, figures: dict[str, Any], scores: list[ImageScore]) -> Path:
    """An HTML page: the figures, a legend and the worst images with their boxes (embedded)."""
    target = output_path(path, "report")
    worst = sorted(scores, key=lambda s: (-s.errors, str(s.path)))[:WORST_SHOWN]
    cells = []
    for s in worst:
        ok, png = cv2.imencode(".png", _tile(s))
        if not ok:
            raise ConfigurationError("cannot encode a contact-sheet tile", source=str(s.path))
        data = base64.b64encode(png.tobytes()).decode("ascii")
        cells.append(
            f'<figure><img src="data:image/png;base64,{data}" width="{TILE_PX}">'
            f"<figcaption>{html.escape(s.path.name)}<br>found {len(s.matching.pairs)}, "
            f"missed {len(s.matching.missed)}, false {len(s.matching.false_positives)}"
            "</figcaption></figure>"
        )
    rows = "".join(
        f"<tr><td>IoU &ge; {lv}</td><td>{t['precision']:.3f}</td><td>{t['recall']:.3f}</td>"
        f"<td>{t['f1']:.3f}</td><td>{t['true_positives']}</td><td>{t['false_positives']}</td>"
        f"<td>{t['missed']}</td></tr>"
        for lv, t in figures["iou"].items()
    )
    legend = "".join(
        f'<span style="border:3px solid {_css(c)};padding:0 6px;margin-right:12px">{name}</span>'
        for name, c in (
            ("found (matched at IoU 0.5)", FOUND),
            ("missed (annotated, not found)", MISSED),
            ("false (found, not annotated)", FALSE),
        )
    )
    mp = figures["ms_per_megapixel"]
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>harvestbot perception on photos</title>
<style>body{{font-family:sans-serif;margin:1.5em}}table{{border-collapse:collapse}}
td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}
figure{{display:inline-block;margin:6px;vertical-align:top}}figcaption{{font-size:12px}}</style>
</head><body>
<h1>Perception on {html.escape(str(figures["photos"]))} {html.escape(figures["split"] or "")}</h1>
<p>{figures["images"]} images, {figures["truth_boxes"]} annotated berries, segmentation
{figures["segmentation"]}, light estimated from each image, no depth. Time {mp["median"]} ms per
megapixel (median; p90 {mp["p90"]}), load average {figures["load_average_1min"]}.</p>
<table><tr><th></th><th>precision</th><th>recall</th><th>F1</th><th>found</th><th>false</th>
<th>missed</th></tr>{rows}</table>
<h2>The {len(worst)} worst images (most missed + false boxes)</h2>
<p>{legend}</p>
{"".join(cells)}
</body></html>
"""
    target.write_text(page)
    say_written(target, "report")
    return target
