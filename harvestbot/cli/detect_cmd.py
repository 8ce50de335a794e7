"""``harvestbot detect IMAGE``: find ripe strawberries in a photograph or a recorded frame.

Any PNG/JPEG of any size. With ``--depth`` (a 16-bit PNG in millimetres aligned to the image) each
detection also gets its centre and diameter in the arm frame and its obstacle blocks. The camera's
intrinsics come from the config, scaled to the image size. ``--light auto`` (the default) estimates
the sunlight level from the image itself, since a photograph has no IR reading.
"""

from __future__ import annotations

import argparse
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
)
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import Detection, RgbdFrame
from harvestbot.vision.pipeline import Perception, PerceptionResult

#: Largest sunlight reading accepted on the command line (config allows up to 5000).
MAX_LIGHT = 5000.0


def register(sub: Any) -> None:
    """Add the ``detect`` command."""
    p = sub.add_parser("detect", help="detect ripe strawberries in an image (PNG/JPEG)")
    p.add_argument("image", metavar="IMAGE", help="colour image, any size")
    p.add_argument("--depth", metavar="DEPTH.png", help="aligned 16-bit depth image in mm")
    p.add_argument(
        "--light", default="auto", metavar="N|auto", help="sunlight reading, or auto (default)"
    )
    p.add_argument("--overlay", metavar="OUT.png", help="write the image with boxes drawn")
    p.add_argument(
        "--segmentation", choices=["paper", "improved"], default=None, help="override config"
    )
    add_config_option(p)
    add_json_option(p)
    p.set_defaults(handler=_run)


def _read_image(path: str) -> np.ndarray[Any, Any]:
    p = Path(path)
    if not p.is_file():
        raise ConfigurationError("image not found", source=path)
    image = cv2.imread(str(p), cv2.IMREAD_COLOR)
    if image is None or image.size == 0:
        raise ConfigurationError("cannot read the image (expected PNG or JPEG)", source=path)
    return image


def _read_depth(path: str, shape: tuple[int, int]) -> np.ndarray[Any, Any]:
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


def _run(args: argparse.Namespace) -> None:
    config = config_from_args(args)
    sunlight = _light(args.light)
    image = _read_image(args.image)
    h, w = image.shape[:2]
    depth = _read_depth(args.depth, (h, w)) if args.depth else np.zeros((h, w), dtype=np.uint16)
    intrinsics = config.camera.intrinsics().scaled(w, h)
    frame = RgbdFrame(
        color_bgr=image, depth_mm=depth, intrinsics=intrinsics, timestamp_s=0.0, frame_id=0
    )
    perception = Perception(
        config.vision, config.camera, config.planning, segmentation=args.segmentation
    )
    result = perception.process(frame, sunlight)
    if args.overlay:
        target = output_path(args.overlay, "overlay")
        if not cv2.imwrite(str(target), draw_overlay(image, result)):
            raise ConfigurationError("cannot write the overlay image", source=args.overlay)
    if args.json:
        print_json(
            {
                "image": args.image,
                "width": w,
                "height": h,
                "light": round(result.light, 1),
                "light_source": result.light_source,
                "window": result.window.as_dict(),
                "segmentation": perception.segmentation,
                "detections": [detection_dict(d) for d in result.detections],
                "rejected": [
                    {"bbox": list(r.bbox_px), "reason": r.reason} for r in result.rejected
                ],
                "timings_ms": {k: round(v, 3) for k, v in result.timings_ms.items()},
            }
        )
        return
    print(
        f"{args.image}: {w}x{h}, light {result.light:.0f} ({result.light_source}), "
        f"{len(result.detections)} ripe berr{'y' if len(result.detections) == 1 else 'ies'}"
    )
    for i, d in enumerate(result.detections, start=1):
        where = ""
        if d.xyz_mm is not None:
            x, y, z = d.xyz_mm.as_tuple()
            where = f"  at ({x:.0f}, {y:.0f}, {z:.0f}) mm, {d.diameter_mm:.0f} mm"
        print(
            f"  {i:>2}. box {list(d.bbox_px)} ripeness {d.ripeness:.2f} score {d.score:.2f}{where}"
        )
