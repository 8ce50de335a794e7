"""``harvestbot hw camera record --record RUN.mcap``: the captured frames also go to MCAP."""

from __future__ import annotations

import json

import cv2
import numpy as np
from mcap_spec_reader import read

from harvestbot.cli import main
from harvestbot.drivers.camera import ReplayFolder
from harvestbot.recording import topics


def test_camera_record_writes_the_same_frames_to_mcap(tmp_path, capsys):
    out, mcap = tmp_path / "sim", tmp_path / "cam.mcap"
    argv = ["hw", "camera", "record", "--frames", "2", "--sim", str(out), "--record", str(mcap)]
    assert main([*argv, "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["recording"]["messages"] == {
        topics.COLOR: 2,
        topics.DEPTH: 2,
        topics.CALIBRATION: 2,
    }
    f = read(mcap)
    by_topic = f.by_topic()
    replay = ReplayFolder(out)
    for i in range(2):
        color, depth = replay.read(i)
        png = f.decode(by_topic[topics.COLOR][i])
        decoded = cv2.imdecode(np.frombuffer(png.data, np.uint8), cv2.IMREAD_COLOR)
        assert np.array_equal(decoded, color)  # lossless
        raw = f.decode(by_topic[topics.DEPTH][i])
        assert np.array_equal(np.frombuffer(raw.data, "<u2").reshape(depth.shape), depth)
    cal = f.decode(by_topic[topics.CALIBRATION][0])
    assert (cal.width, cal.height) == (640, 480) and cal.K[0] == replay.intrinsics.fx
