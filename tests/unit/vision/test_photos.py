"""The detector on real photographs (fixtures/photos: CC BY 4.0, see its NOTICE.md): a known ripe
berry is found with its box, a crop of one berry is found, a speck is not, unripe berries are
not reported ripe."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from harvestbot.cli.detect_cmd import photo_frame
from harvestbot.cli.photo_sets import load_photos
from harvestbot.config import load_config
from harvestbot.vision.pipeline import Perception
from harvestbot.vision.scoring import iou_matrix

PHOTOS = Path(__file__).resolve().parents[3] / "fixtures" / "photos"
CONFIG = load_config(None)
PERCEPTION = Perception(CONFIG.vision, CONFIG.camera, CONFIG.planning)
FIELD = {p.path.name[:8]: p for p in load_photos(str(PHOTOS / "field"), "yolo", None)}
UNRIPE = json.loads((PHOTOS / "unripe_boxes.json").read_text())["unripe_boxes"]


def _detect(image):
    return PERCEPTION.process(photo_frame(image, CONFIG), None).detections


def _crop(image, box, side, margin=0.12):
    x0, y0, x1, y1 = box
    mx, my = margin * (x1 - x0), margin * (y1 - y0)
    cx0, cy0 = max(0, round(x0 - mx)), max(0, round(y0 - my))
    crop = image[cy0 : round(y1 + my), cx0 : round(x1 + mx)]
    f = side / max(crop.shape[:2])
    size = (round(crop.shape[1] * f), round(crop.shape[0] * f))
    return cv2.resize(crop, size, interpolation=cv2.INTER_AREA)


def test_known_ripe_berries_are_found_with_their_boxes():
    photo = FIELD["IMG_2851"]
    image = cv2.imread(str(photo.path))
    boxes = [d.bbox_px for d in _detect(image)]
    iou = iou_matrix(boxes, photo.boxes)
    # Every annotated berry of this photo has a detection at IoU >= 0.5.
    assert iou.shape[1] == 3 and (iou.max(axis=0) >= 0.5).all()


@pytest.mark.parametrize("side", [40, 60, 80])
def test_a_crop_of_one_ripe_berry_is_found(side):
    photo = FIELD["IMG_2851"]
    image = cv2.imread(str(photo.path))
    crop = _crop(image, photo.boxes[0], side)
    dets = _detect(crop)
    assert len(dets) == 1
    h, w = crop.shape[:2]
    x0, y0, x1, y1 = dets[0].bbox_px
    # The berry fills the crop: its box covers most of it.
    assert (x1 - x0) * (y1 - y0) >= 0.5 * w * h
    assert dets[0].ripeness >= 0.7


def test_a_red_speck_is_not_a_berry():
    photo = FIELD["IMG_2851"]
    image = cv2.imread(str(photo.path))
    before = len(_detect(image))
    # A ripe-red speck (the colour of a detected berry's flesh) on the mulch, far from fruit.
    x0, y0, x1, y1 = (round(v) for v in photo.boxes[0])
    red = np.median(image[y0:y1, x0:x1].reshape(-1, 3), axis=0).astype(np.uint8)
    speck = image.copy()
    speck[20:23, 600:603] = red
    dets = _detect(speck)
    assert len(dets) == before
    assert not any(d.bbox_px[0] <= 602 and d.bbox_px[2] >= 600 and d.bbox_px[1] <= 22
                   for d in dets)  # fmt: skip
    # A two-pixel speck in the corner of a crop of an unripe berry: still nothing ripe.
    item = next(u for u in UNRIPE if u["image"].startswith("IMG_2851"))
    crop = _crop(image, item["box"], 60)
    crop[0:2, 0:2] = red
    assert _detect(crop) == []


@pytest.mark.parametrize("name", ["IMG_2851", "IMG_2817", "IMG_3119"])
def test_unripe_berries_are_not_reported_ripe(name):
    photo = FIELD[name]
    image = cv2.imread(str(photo.path))
    unripe = [u["box"] for u in UNRIPE if u["image"] == photo.path.name]
    assert unripe
    boxes = [d.bbox_px for d in _detect(image)]
    if boxes:
        assert iou_matrix(boxes, unripe).max() < 0.1
    for box in unripe:
        assert _detect(_crop(image, box, 60)) == []


def test_turning_berry_reports_its_red_fraction_and_min_ripeness_filters():
    # A ripe berry's crop with its upper half bleached to pale fruit colour: a turning berry.
    photo = FIELD["IMG_2851"]
    image = cv2.imread(str(photo.path))
    crop = _crop(image, photo.boxes[0], 80)
    turning = crop.copy()
    hsv = cv2.cvtColor(turning, cv2.COLOR_BGR2HSV)
    top = hsv[: hsv.shape[0] // 2]
    top[..., 0] = 20  # yellow-orange
    top[..., 1] = np.minimum(top[..., 1], 60)
    top[..., 2] = np.maximum(top[..., 2], 200)
    turning = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    assert _detect(turning) == []  # not ripe at the default 0.7
    low = Perception(CONFIG.vision, CONFIG.camera, CONFIG.planning, min_ripeness=0.2)
    dets = low.process(photo_frame(turning, CONFIG), None).detections
    assert len(dets) == 1 and 0.2 <= dets[0].ripeness < 0.7


def test_a_berry_half_hidden_by_a_leaf_gets_its_whole_box():
    # A leaf-green band over the top of a known ripe berry: colour sees its lower part only,
    # the refiner gives the whole berry's box (the annotation's).
    photo = FIELD["IMG_2851"]
    image = cv2.imread(str(photo.path))
    for truth in photo.boxes:
        x0, y0, x1, y1 = (round(v) for v in truth)
        covered = image.copy()
        cut = y0 + round(0.4 * (y1 - y0))
        covered[y0 - 2 : cut, x0 - 4 : x1 + 4] = (40, 120, 60)  # BGR foliage green
        visible = (x0, cut, x1, y1)
        boxes = [d.bbox_px for d in _detect(covered)]
        assert boxes
        best = int(iou_matrix(boxes, [truth])[:, 0].argmax())
        # The colour fragment alone (the visible part) would score IoU 0.6 at best.
        assert iou_matrix([boxes[best]], [truth])[0, 0] > iou_matrix([visible], [truth])[0, 0]
