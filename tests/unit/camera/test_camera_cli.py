"""``harvestbot hw camera record|check``."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest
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


@pytest.mark.skipif(
    importlib.util.find_spec("harvestbot.sim.sim_camera") is None, reason="no simulated camera"
)
def test_record_from_the_simulated_camera(tmp_path, capsys):
    out = tmp_path / "sim"
    argv = ["hw", "camera", "record", "--frames", "2", "--sim", str(out), "--json"]
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["frames"] == 2
    replay = ReplayFolder(out)
    color, depth = replay.read(1)
    assert color.shape == (480, 640, 3)
    assert depth.max() > 0
    ts = [f.timestamp_s for f in replay.frames]
    assert ts[1] > ts[0]
