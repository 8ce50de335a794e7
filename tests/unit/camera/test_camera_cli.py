"""``harvestbot hw camera record|check``."""

from __future__ import annotations

import json

import numpy as np
from camera_frames import synthetic_frame, write_folder

from harvestbot.cli import main
from harvestbot.drivers.camera import ReplayFolder


def test_record_from_a_replay_and_check(tmp_path, capsys):
    src = write_folder(tmp_path / "src", 3)
    out = tmp_path / "out"
    assert main(["hw", "camera", "record", "--frames", "5", "--replay", str(src), str(out)]) == 0
    assert "recorded 5 frames (64x48)" in capsys.readouterr().out
    replay = ReplayFolder(out)
    assert len(replay) == 5
    color, depth = replay.read(3)  # the source looped: frame 3 is source frame 0
    assert np.array_equal(color, synthetic_frame(0).color_bgr)
    assert np.array_equal(depth, synthetic_frame(0).depth_mm)
    assert main(["hw", "camera", "check", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["frames"] == 5
    assert report["per_frame"][1]["depth_median_mm"] == 810.0


def test_bad_folder_is_one_line(tmp_path, capsys):
    assert main(["hw", "camera", "check", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "replay folder does not exist" in err[0]


def test_record_refuses_a_used_folder(tmp_path, capsys):
    src = write_folder(tmp_path / "src", 1)
    argv = ["hw", "camera", "record", "--frames", "1", "--replay", str(src), str(src)]
    assert main(argv) == 2
    assert "not an empty folder" in capsys.readouterr().err
