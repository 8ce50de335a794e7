"""``detect`` on many images, ``bench perception --photos`` (YOLO and COCO), ``train berries``, and
the scoring they share, on the real photographs of fixtures/photos."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import pytest

from harvestbot.cli import main
from harvestbot.cli.detect_cmd import photo_frame
from harvestbot.cli.photo_sets import load_photos
from harvestbot.config import load_config
from harvestbot.core.errors import ConfigurationError
from harvestbot.vision.pipeline import Perception
from harvestbot.vision.refiner import Refiner
from harvestbot.vision.scoring import Tally, match

FIELD = Path(__file__).resolve().parents[3] / "fixtures" / "photos" / "field"


def test_match_is_one_to_one_and_greedy_by_iou():
    truths = [(0, 0, 10, 10), (20, 0, 30, 10)]
    dets = [(0, 0, 10, 10), (1, 0, 11, 10), (50, 50, 60, 60), (21, 0, 31, 10)]
    m = match(dets, truths, 0.5)
    assert sorted(m.pairs) == [(0, 0), (3, 1)]
    assert m.false_positives == [1, 2] and m.missed == []
    t = Tally()
    t.add(m)
    t.add(match([], truths, 0.5))
    figures = t.as_dict()
    assert (figures["true_positives"], figures["false_positives"], figures["missed"]) == (2, 2, 2)
    assert figures["f1"] == pytest.approx(0.5)


def test_detect_many_images_json_lines_overlays_and_progress(tmp_path, capsys):
    out = tmp_path / "ov"
    code = main(["detect", str(FIELD), str(FIELD / "images" / "*.jpg"), str(FIELD / "images"),
                 "--json", "--overlay", str(out)])  # fmt: skip
    assert code == 0
    captured = capsys.readouterr()
    lines = captured.out.strip().splitlines()
    assert len(lines) == 3  # the same three images, each once
    records = [json.loads(line) for line in lines]
    for r in records:
        assert r["width"] == 640 and r["detections"] and Path(r["overlay"]).is_file()
        assert cv2.imread(r["overlay"]) is not None
    # Few images: no progress lines, but where each overlay went (stderr).
    assert captured.err.count("wrote the overlay") == 3


def test_detect_progress_and_min_ripeness(tmp_path, capsys):
    for k in range(2):
        for f in (FIELD / "images").iterdir():
            shutil.copy(f, tmp_path / f"{k}_{f.name}")
    assert main(["detect", str(tmp_path), "--json"]) == 0
    captured = capsys.readouterr()
    assert "detect: 6/6" in captured.err
    all_ripe = [json.loads(line)["detections"] for line in captured.out.splitlines()]
    assert main(["detect", str(tmp_path), "--json", "--min-ripeness", "0.99"]) == 0
    strict = [json.loads(line)["detections"] for line in capsys.readouterr().out.splitlines()]
    assert all(d["ripeness"] >= 0.99 for dets in strict for d in dets)
    assert sum(map(len, strict)) < sum(map(len, all_ripe))


def test_detect_bad_paths_and_options(tmp_path, capsys):
    assert main(["detect", str(tmp_path / "nothing*.png")]) == 2
    assert main(["detect", str(tmp_path)]) == 2  # an empty folder
    assert main(["detect", str(FIELD), "--depth", str(tmp_path / "d.png")]) == 2
    assert main(["detect", str(FIELD), "--min-ripeness", "1.5"]) == 2
    assert main(["detect", str(FIELD), "--overlay", str(tmp_path / "no" / "such")]) == 2
    err = capsys.readouterr().err
    assert "nothing*.png" in err and "--depth" in err and "--min-ripeness" in err


def test_bench_photos_json_shape_and_report(tmp_path, capsys):
    report = tmp_path / "report.html"
    code = main(["bench", "perception", "--photos", str(FIELD.parent), "--split", "field",
                 "--json", "--report", str(report)])  # fmt: skip
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert 0.5 <= out["f1"] <= 1.0 and out["images"] == 3 and out["truth_boxes"] == 9
    assert set(out["iou"]) == {"0.5", "0.3"}
    assert out["iou"]["0.3"]["f1"] >= out["iou"]["0.5"]["f1"]
    assert out["ms_per_megapixel"]["median"] > 0
    page = report.read_text()
    assert page.count("<img ") == 3 and "missed" in page and "false" in page and "found" in page


def test_coco_annotations_score_like_yolo(tmp_path, capsys):
    yolo = load_photos(str(FIELD), "yolo", None)
    images, annotations = [], []
    for i, p in enumerate(yolo):
        shutil.copy(p.path, tmp_path / p.path.name)
        images.append({"id": i, "file_name": p.path.name, "width": 640, "height": 640})
        annotations += [
            {"image_id": i, "bbox": [b[0], b[1], b[2] - b[0], b[3] - b[1]]} for b in p.boxes
        ]
    (tmp_path / "set.json").write_text(json.dumps({"images": images, "annotations": annotations}))
    assert main(["bench", "perception", "--photos", str(tmp_path), "--format", "coco",
                 "--json"]) == 0  # fmt: skip
    coco = json.loads(capsys.readouterr().out)
    assert main(["bench", "perception", "--photos", str(FIELD), "--json"]) == 0
    assert coco["iou"] == json.loads(capsys.readouterr().out)["iou"]


def test_bad_annotations_name_the_file_and_line(tmp_path):
    (tmp_path / "images").mkdir()
    (tmp_path / "labels").mkdir()
    shutil.copy(next((FIELD / "images").iterdir()), tmp_path / "images" / "a.jpg")
    (tmp_path / "labels" / "a.txt").write_text("0 0.5 0.5 0.1 0.1\n0 0.5 oops 0.1\n")
    with pytest.raises(ConfigurationError, match=r"a\.txt:2"):
        load_photos(str(tmp_path), "yolo", None)
    with pytest.raises(ConfigurationError, match="no split 'test'"):
        load_photos(str(tmp_path), "yolo", "test")


def test_train_berries_writes_a_net_the_pipeline_reads(tmp_path, capsys):
    out = tmp_path / "refiner.onnx"
    code = main(["train", "berries", "--photos", str(FIELD.parent), "--split", "field",
                 "--rendered", "1", "--epochs", "1", "--jitter", "0", "--out", str(out),
                 "--json"])  # fmt: skip
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    # 9 annotated berries, 9 crops of those that touch no other, and the rendered ripe ones.
    assert summary["berries_to_find"] > 18 and summary["candidates"] >= 18
    # No moved copies asked for: one crop per candidate judged right or wrong.
    assert 18 <= summary["training_crops"] <= summary["candidates"]
    assert set(summary["tune_f1_estimate"]) == {"photos", "crops", "rendered"}
    assert 0.1 <= summary["threshold"] <= 0.9
    config = load_config(None)
    perception = Perception(
        config.vision, config.camera, config.planning, refiner=Refiner.from_file(out)
    )
    photo = load_photos(str(FIELD), "yolo", None)[0]
    result = perception.process(photo_frame(cv2.imread(str(photo.path)), config), None)
    assert all(0.5 <= d.score <= 1.0 for d in result.detections)
