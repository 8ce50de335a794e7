"""``harvestbot detect PATH...``: find ripe strawberries in photographs or recorded frames.

Files, folders (their images, sorted) and globs; any PNG/JPEG of any size. With ``--depth`` (one
image only: a 16-bit PNG in millimetres aligned to it) each detection also gets its centre and
diameter in the arm frame and its obstacle blocks. The camera's intrinsics come from the config,
scaled to the image size. ``--light auto`` (the default) estimates the sunlight level from the
image itself, since a photograph has no IR reading. ``--json`` prints one JSON object per image
(JSON Lines); ``--overlay`` writes the images with their boxes drawn. The pipeline is built once
for all the images.
"""

from __future__ import annotations

import argparse
import glob
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from harvestbot.cli._common import (
    add_config_option,
    add_json_option,
    config_from_args,
    png_path,
    write_png,
)
from harvestbot.config.models import RobotConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import Detection, RgbdFrame
from harvestbot.vision.pipeline import Perception, PerceptionResult

#: File name endings taken from folders and globs.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".webp", ".tif", ".tiff")
#: More images than this get a progress line on stderr.
PROGRESS_FROM = 3

#: Largest sunlight reading accepted on the command line (config allows up to 5000).
MAX_LIGHT = 5000.0


def register(sub: Any) -> None:
    """Add the ``detect`` command."""
    p = sub.add_parser("detect", help="detect ripe strawberries in images (PNG/JPEG)")
    p.add_argument(
        "paths", nargs="+", metavar="PATH", help="colour images, folders of them, or globs"
    )
    p.add_argument(
        "--depth", metavar="DEPTH.png", help="aligned 16-bit depth image in mm (one image only)"
    )
    p.add_argument(
        "--light", default="auto", metavar="N|auto", help="sunlight reading, or auto (default)"
    )
    p.add_argument(
        "--overlay",
        metavar="OUT",
        help="write the images with boxes drawn: a folder (NAME.overlay.png in it), or a .png "
        "file for one image",
    )
    p.add_argument(
        "--min-ripeness",
        type=float,
        default=None,
        metavar="R",
        help="report berries whose red fraction is at least R (0-1; default: the config's "
        "min_red_fraction)",
    )
    p.add_argument(
        "--segmentation", choices=["paper", "improved"], default=None, help="override config"
    )
    add_config_option(p)
    add_json_option(p)
    p.set_defaults(handler=_run)


def image_paths(patterns: list[str]) -> list[Path]:
    """The image files named by files, folders (their images, sorted; or those of their
    ``images/`` sub-folder) and globs, in order, each once; a name that matches nothing is an
    error naming it."""
    out: list[Path] = []
    for pattern in patterns:
        p = Path(pattern)
        if p.is_dir():
            found = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
            if not found and (p / "images").is_dir():  # an annotated set's folder (YOLO)
                found = sorted(
                    f for f in (p / "images").iterdir() if f.suffix.lower() in IMAGE_SUFFIXES
                )
            if not found:
                raise ConfigurationError("folder holds no PNG/JPEG images", source=pattern)
        elif p.is_file():
            found = [p]
        elif glob.has_magic(pattern):
            found = sorted(
                Path(f)
                for f in glob.glob(pattern, recursive=True)
                if Path(f).suffix.lower() in IMAGE_SUFFIXES
            )
            if not found:
                raise ConfigurationError("no image matches the pattern", source=pattern)
        else:
            raise ConfigurationError("image not found", source=pattern)
        out.extend(found)
    return list(dict.fromkeys(out))


def read_image(path: str) -> np.ndarray[Any, Any]:
    """A colour image file as BGR; ConfigurationError naming the file when it is not one."""
    p = Path(path)
    if not p.is_file():
        raise ConfigurationError("image not found", source=path)
    image = cv2.imread(str(p), cv2.IMREAD_COLOR)
    if image is None or image.size == 0:
        raise ConfigurationError("cannot read the image (expected PNG or JPEG)", source=path)
    return image


def _read_depth(path: str, shape: tuple[int, ...]) -> np.ndarray[Any, Any]:
    p = Path(path)
    if not p.is_file():
        raise ConfigurationError("depth image not found", source=path)
    depth = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if depth is None:
        raise ConfigurationError("cannot read the depth image", source=path)
    if depth.ndim != 2 or depth.dtype != np.uint16:
        raise ConfigurationError(
            f"expected a single-channel 16-bit depth PNG in mm, got {depth.dtype} "
            f"with shape {depth.shape}",
            source=path,
        )
    if depth.shape != shape:
        raise ConfigurationError(
            f"depth is {depth.shape[1]}x{depth.shape[0]} but the image is {shape[1]}x{shape[0]}",
            source=path,
        )
    return depth


def _light(value: str) -> float | None:
    if value.strip().lower() == "auto":
        return None
    try:
        x = float(value)
    except ValueError:
        raise ConfigurationError("expected a number or 'auto'", key="--light") from None
    if not 0 <= x <= MAX_LIGHT:
        raise ConfigurationError(f"must be between 0 and {MAX_LIGHT:g}", key="--light")
    return x


def detection_dict(d: Detection) -> dict[str, Any]:
    """One detection as JSON-ready data (boxes in pixels, 3D in the arm frame)."""
    out: dict[str, Any] = {
        "bbox": list(d.bbox_px),
        "score": round(d.score, 3),
        "ripeness": round(d.ripeness, 3),
        "center_px": [round(d.centroid_px[0], 1), round(d.centroid_px[1], 1)],
        "diameter_px": round(d.diameter_px, 1),
        "depth_ok": d.depth_ok,
    }
    if d.xyz_mm is not None:
        out["xyz_mm"] = [round(v, 1) for v in d.xyz_mm.as_tuple()]
        out["diameter_mm"] = round(d.diameter_mm or 0.0, 1)
    if d.blocks is not None:
        out["blocks"] = {
            "top": d.blocks.top.as_dict(),
            "bottom": d.blocks.bottom.as_dict(),
            "threshold": d.blocks.threshold,
            "top_occupied": sorted(b.value for b in d.blocks.top_occupied),
            "bottom_occupied": sorted(b.value for b in d.blocks.bottom_occupied),
            "under": d.blocks.under,
            "under_occupied": d.blocks.under_occupied,
        }
    return out


def draw_overlay(image: np.ndarray[Any, Any], result: PerceptionResult) -> np.ndarray[Any, Any]:
    """The image with detections (blue) and rejected blobs (thin grey) drawn on it."""
    out = image.copy()
    thick = max(1, round(image.shape[1] / 640))
    for r in result.rejected:
        x0, y0, x1, y1 = r.bbox_px
        cv2.rectangle(out, (x0, y0), (x1 - 1, y1 - 1), (160, 160, 160), 1)
    for d in result.detections:
        x0, y0, x1, y1 = d.bbox_px
        cv2.rectangle(out, (x0, y0), (x1 - 1, y1 - 1), (255, 80, 0), thick)
        label = f"{d.ripeness:.2f}"
        if d.xyz_mm is not None:
            label += f" {d.diameter_mm:.0f}mm"
        cv2.putText(
            out, label, (x0, max(10, y0 - 3)), cv2.FONT_HERSHEY_SIMPLEX, 0.35 * thick,
            (255, 80, 0), thick,
        )  # fmt: skip
    return out


def photo_frame(image: np.ndarray[Any, Any], config: RobotConfig, depth: Any = None) -> RgbdFrame:
    """An image (and optional depth) as a frame, the config's intrinsics scaled to its size."""
    h, w = image.shape[:2]
    if depth is None:
        depth = np.zeros((h, w), dtype=np.uint16)
    return RgbdFrame(
        color_bgr=image,
        depth_mm=depth,
        intrinsics=config.camera.intrinsics().scaled(w, h),
        timestamp_s=0.0,
        frame_id=0,
    )


def photo_perception(
    config: RobotConfig, segmentation: Any = None, min_ripeness: float | None = None
) -> Perception:
    """The pipeline for photographs (built once, used for every image)."""
    if min_ripeness is not None and not 0.0 <= min_ripeness <= 1.0:
        raise ConfigurationError("must be between 0 and 1", key="--min-ripeness")
    return Perception(
        config.vision,
        config.camera,
        config.planning,
        segmentation=segmentation,
        min_ripeness=min_ripeness,
    )


def _overlay_target(overlay: str, image: Path, count: int) -> Path:
    """Where the overlay of ``image`` goes: into the folder ``overlay`` (created if its parent
    exists), or the .png file itself when one image is given."""
    p = Path(overlay)
    if count == 1 and p.suffix.lower() == ".png" and not p.is_dir():
        return png_path(overlay, "overlay")
    if p.exists() and not p.is_dir():
        raise ConfigurationError(
            "expected a folder for the overlays (or a .png name for one image)", source=overlay
        )
    if not p.exists() and p.parent.is_dir():
        p.mkdir()
    return png_path(str(p / f"{image.stem}.overlay.png"), "overlay")


def image_record(
    path: Path, image: Any, result: PerceptionResult, perception: Perception
) -> dict[str, Any]:
    """One image's results as JSON-ready data (one line of ``--json`` output)."""
    h, w = image.shape[:2]
    return {
        "image": str(path),
        "width": w,
        "height": h,
        "light": round(result.light, 1),
        "light_source": result.light_source,
        "window": result.window.as_dict(),
        "segmentation": perception.segmentation,
        "detections": [detection_dict(d) for d in result.detections],
        "rejected": [{"bbox": list(r.bbox_px), "reason": r.reason} for r in result.rejected],
        "timings_ms": {k: round(v, 3) for k, v in result.timings_ms.items()},
    }


def _text(path: Path, image: Any, result: PerceptionResult) -> Iterator[str]:
    h, w = image.shape[:2]
    n = len(result.detections)
    yield (
        f"{path}: {w}x{h}, light {result.light:.0f} ({result.light_source}), "
        f"{n} ripe berr{'y' if n == 1 else 'ies'}"
    )
    for i, d in enumerate(result.detections, start=1):
        where = ""
        if d.xyz_mm is not None:
            x, y, z = d.xyz_mm.as_tuple()
            where = f"  at ({x:.0f}, {y:.0f}, {z:.0f}) mm, {d.diameter_mm:.0f} mm"
        yield (
            f"  {i:>2}. box {list(d.bbox_px)} ripeness {d.ripeness:.2f} score {d.score:.2f}{where}"
        )


def _run(args: argparse.Namespace) -> None:
    config = config_from_args(args)
    sunlight = _light(args.light)
    paths = image_paths(args.paths)
    if args.depth and len(paths) != 1:
        raise ConfigurationError(
            f"a depth image goes with exactly one colour image, got {len(paths)}", key="--depth"
        )
    perception = photo_perception(config, args.segmentation, args.min_ripeness)
    progress = len(paths) > PROGRESS_FROM
    for k, path in enumerate(paths, start=1):
        image = read_image(str(path))
        depth = _read_depth(args.depth, image.shape[:2]) if args.depth else None
        result = perception.process(photo_frame(image, config, depth), sunlight)
        written = None
        if args.overlay:
            written = _overlay_target(args.overlay, path, len(paths))
            write_png(written, draw_overlay(image, result), "overlay")
        if args.json:
            record = image_record(path, image, result, perception)
            if written is not None:
                record["overlay"] = str(written)
            sys.stdout.write(json.dumps(record) + "\n")
        else:
            for line in _text(path, image, result):
                print(line)
        if progress:
            print(f"detect: {k}/{len(paths)} {path.name}", file=sys.stderr, flush=True)
