"""Annotated photo sets for scoring the detector: YOLO folders and COCO JSON.

YOLO: ``DIR[/SPLIT]/images/*.jpg|png`` with ``DIR[/SPLIT]/labels/<stem>.txt`` (``class cx cy w h``
normalised; an image without a label file has no berries). COCO: one ``*.json`` with ``images``
(``id``, ``file_name``, ``width``, ``height``) and ``annotations`` (``image_id``, ``bbox`` as
``[x, y, w, h]`` in pixels), images next to it (or in ``images/``). Boxes come back as
``(x0, y0, x1, y1)`` in pixels. Every class counts as a berry (the sets score one class).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import cv2

from harvestbot.core.errors import ConfigurationError
from harvestbot.vision.scoring import Box

PhotoFormat = Literal["yolo", "coco"]
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".webp")


@dataclass(frozen=True, slots=True)
class AnnotatedPhoto:
    """One image file and its truth boxes (pixels)."""

    path: Path
    boxes: list[Box]


def photo_root(directory: str, split: str | None) -> Path:
    """The folder holding the set (``DIR/SPLIT`` when a split is named)."""
    root = Path(directory)
    if not root.is_dir():
        raise ConfigurationError("photo folder not found", source=directory)
    if split:
        root = root / split
        if not root.is_dir():
            found = sorted(p.name for p in Path(directory).iterdir() if p.is_dir())
            raise ConfigurationError(
                f"no split {split!r} (folders here: {', '.join(found) or 'none'})",
                source=directory,
            )
    return root


def load_photos(directory: str, fmt: PhotoFormat, split: str | None) -> list[AnnotatedPhoto]:
    """The annotated photos of a set, sorted by file name."""
    root = photo_root(directory, split)
    photos = _load_yolo(root) if fmt == "yolo" else _load_coco(root)
    if not photos:
        raise ConfigurationError(f"no annotated images found ({fmt} layout)", source=str(root))
    return photos


def _load_yolo(root: Path) -> list[AnnotatedPhoto]:
    images = root / "images"
    if not images.is_dir():
        raise ConfigurationError("expected an images/ folder (YOLO layout)", source=str(root))
    labels = root / "labels"
    out = []
    for path in sorted(images.iterdir()):
        if path.suffix.lower() not in IMAGE_SUFFIXES:
            continue
        label = labels / f"{path.stem}.txt"
        rows = _yolo_rows(label) if label.is_file() else []
        if rows:
            image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            if image is None:
                raise ConfigurationError("cannot read the image", source=str(path))
            h, w = image.shape[:2]
            boxes = [
                ((cx - bw / 2) * w, (cy - bh / 2) * h, (cx + bw / 2) * w, (cy + bh / 2) * h)
                for cx, cy, bw, bh in rows
            ]
        else:
            boxes = []
        out.append(AnnotatedPhoto(path, boxes))
    return out


def _yolo_rows(label: Path) -> list[tuple[float, float, float, float]]:
    rows = []
    for n, line in enumerate(label.read_text().splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        try:
            values = [float(v) for v in parts[1:5]]
        except ValueError:
            values = []
        if len(values) != 4 or not all(0.0 <= v <= 1.0 for v in values):
            raise ConfigurationError(
                "expected 'class cx cy w h' with normalised numbers in 0..1",
                source=f"{label}:{n}",
            )
        rows.append((values[0], values[1], values[2], values[3]))
    return rows


def _load_coco(root: Path) -> list[AnnotatedPhoto]:
    files = sorted(root.glob("*.json"))
    if not files:
        raise ConfigurationError("expected a COCO *.json file", source=str(root))
    data = _read_json(files[0])
    try:
        images = {int(im["id"]): str(im["file_name"]) for im in data["images"]}
        boxes: dict[int, list[Box]] = {i: [] for i in images}
        for ann in data.get("annotations", []):
            x, y, w, h = (float(v) for v in ann["bbox"])
            boxes.setdefault(int(ann["image_id"]), []).append((x, y, x + w, y + h))
    except (KeyError, TypeError, ValueError) as e:
        raise ConfigurationError(
            f"expected COCO 'images' (id, file_name) and 'annotations' (image_id, bbox): {e}",
            source=str(files[0]),
        ) from None
    out = []
    for image_id, name in sorted(images.items(), key=lambda kv: kv[1]):
        path = root / name
        if not path.is_file() and (root / "images" / name).is_file():
            path = root / "images" / name
        if not path.is_file():
            raise ConfigurationError(f"image {name!r} listed but not found", source=str(files[0]))
        out.append(AnnotatedPhoto(path, boxes.get(image_id, [])))
    return out


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ConfigurationError(f"cannot read COCO JSON: {e}", source=str(path)) from None
