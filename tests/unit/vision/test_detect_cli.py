"""``harvestbot detect`` on rendered images (PNG, JPEG, other sizes) and bad input."""

from __future__ import annotations

import json

import cv2

from harvestbot.cli import main
from harvestbot.config import load_config
from harvestbot.sim.render import render_frame
from harvestbot.sim.render_eval import perception_scene

CONFIG = load_config(None)


def _render(tmp_path):
    r = render_frame(perception_scene(77, 200.0), CONFIG.camera, seed=7)
    img, depth = tmp_path / "f.png", tmp_path / "f_depth.png"
    cv2.imwrite(str(img), r.frame.color_bgr)
    cv2.imwrite(str(depth), r.frame.depth_mm)
    return r, img, depth


def test_detect_json_with_depth_and_overlay(tmp_path, capsys):
    r, img, depth = _render(tmp_path)
    overlay = tmp_path / "ov.png"
    code = main(["detect", str(img), "--depth", str(depth), "--light", "200", "--json",
                 "--overlay", str(overlay)])  # fmt: skip
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["width"], out["height"]) == (640, 480)
    dets = out["detections"]
    assert len(dets) >= len(r.truth.ripe_visible()) - 1
    for d in dets:
        x0, y0, x1, y1 = d["bbox"]
        assert 0 <= x0 < x1 <= 640 and 0 <= y0 < y1 <= 480
        assert "xyz_mm" in d and "diameter_mm" in d and 0 <= d["score"] <= 1
    assert cv2.imread(str(overlay)) is not None


def test_detect_any_size_jpeg_without_depth(tmp_path, capsys):
    r, img, _ = _render(tmp_path)
    big = tmp_path / "big.jpg"
    cv2.imwrite(str(big), cv2.resize(cv2.imread(str(img)), (1280, 960)))
    assert main(["detect", str(big), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["width"] == 1280 and out["light_source"] == "image"
    # Most of the ripe berries (the photo path's refiner finds 84 % of them over the 12
    # accuracy scenes without depth; here 8 of 11).
    assert len(out["detections"]) >= 0.7 * len(r.truth.ripe_visible())
    assert all("xyz_mm" not in d for d in out["detections"])


def test_detect_bad_input_exits_2(tmp_path, capsys):
    assert main(["detect", str(tmp_path / "missing.png")]) == 2
    junk = tmp_path / "junk.png"
    junk.write_text("not an image")
    assert main(["detect", str(junk)]) == 2
    _, img, _ = _render(tmp_path)
    assert main(["detect", str(img), "--light", "bright"]) == 2
    assert main(["detect", str(img), "--depth", str(img)]) == 2  # 8-bit colour is not depth
    err = capsys.readouterr().err
    assert "missing.png" in err and "--light" in err
