"""Single-berry crops from annotated photos: a test set for ripe vs unripe on a berry that fills
a small image (40-80 px), the case of a robot camera's close view.

Ripe crops: every annotated berry of the split whose box touches no other annotated box, cut with
``MARGIN`` of its size round it. Unripe crops: the boxes listed in
``fixtures/photos/unripe_boxes.json`` (unripe green-white berries of the test split, picked by
eye from colour candidates; none touches an annotated ripe berry). Each crop is resized so that
its longer side is between 40 and 80 px (cycled, so every size occurs) and written as a YOLO set:
``OUT/images/*.png`` and ``OUT/labels/*.txt`` (the ripe berry's box; empty for an unripe crop).

    python -m calibration.photo_crops PHOTOS_DIR OUT_DIR [--split test]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2

MARGIN = 0.12
SIZES = range(40, 81, 7)


def _overlaps(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    return min(a[2], b[2]) > max(a[0], b[0]) and min(a[3], b[3]) > max(a[1], b[1])


def _write(out: Path, name: str, image, box, berry: tuple[float, ...] | None, k: int) -> None:
    h, w = image.shape[:2]
    x0, y0, x1, y1 = box
    mx, my = MARGIN * (x1 - x0), MARGIN * (y1 - y0)
    cx0, cy0 = max(0, round(x0 - mx)), max(0, round(y0 - my))
    cx1, cy1 = min(w, round(x1 + mx)), min(h, round(y1 + my))
    crop = image[cy0:cy1, cx0:cx1]
    side = SIZES[k % len(SIZES)]
    f = side / max(crop.shape[:2])
    size = (max(1, round(crop.shape[1] * f)), max(1, round(crop.shape[0] * f)))
    small = cv2.resize(crop, size, interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(out / "images" / f"{name}.png"), small)
    label = ""
    if berry is not None:
        bw, bh = cx1 - cx0, cy1 - cy0
        bx0, by0 = (berry[0] - cx0) / bw, (berry[1] - cy0) / bh
        bx1, by1 = (berry[2] - cx0) / bw, (berry[3] - cy0) / bh
        bx0, by0, bx1, by1 = (min(1.0, max(0.0, v)) for v in (bx0, by0, bx1, by1))
        label = f"0 {(bx0 + bx1) / 2:.5f} {(by0 + by1) / 2:.5f} {bx1 - bx0:.5f} {by1 - by0:.5f}\n"
    (out / "labels" / f"{name}.txt").write_text(label)


def main() -> None:
    """Write the crop set."""
    from harvestbot.cli.photo_sets import load_photos

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("photos")
    parser.add_argument("out")
    parser.add_argument("--split", default="test")
    parser.add_argument(
        "--unripe", default=str(Path(__file__).parent.parent / "fixtures/photos/unripe_boxes.json")
    )
    args = parser.parse_args()
    out = Path(args.out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(parents=True, exist_ok=True)
    photos = load_photos(args.photos, "yolo", args.split)
    k = 0
    for photo in photos:
        image = cv2.imread(str(photo.path))
        for i, b in enumerate(photo.boxes):
            if any(_overlaps(b, o) for j, o in enumerate(photo.boxes) if j != i):
                continue
            _write(out, f"ripe_{photo.path.stem[:12]}_{i}", image, b, b, k)
            k += 1
    by_name = {p.path.name: p for p in photos}
    for i, item in enumerate(json.loads(Path(args.unripe).read_text())["unripe_boxes"]):
        image = cv2.imread(str(by_name[item["image"]].path))
        _write(out, f"unripe_{i:03d}", image, tuple(item["box"]), None, k)
        k += 1
    print(f"{k} crops written to {out}")


if __name__ == "__main__":
    main()
