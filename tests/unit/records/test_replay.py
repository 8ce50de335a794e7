"""``harvestbot replay RUN.mcap``: today's perception on the recorded frames."""

from __future__ import annotations

import json

import cv2
from recording_kit import recorded_run

from harvestbot.cli import main


async def test_replay_of_todays_recording_reports_no_change_and_paper_segmentation_does(
    tmp_path, capsys
):
    _db, mcap, seen = await recorded_run(tmp_path)
    assert main(["replay", str(mcap), "--json"]) == 0
    same = json.loads(capsys.readouterr().out)
    assert same["frames"] == seen["frames"] > 0
    assert same["recorded_detections"] > 0
    assert (same["moved"], same["lost"], same["new"], same["changed_frames"]) == (0, 0, 0, 0)
    assert same["matched"] == same["recorded_detections"] == same["today_detections"]

    sheet = tmp_path / "sheet.png"
    argv = ["replay", str(mcap), "--segmentation", "paper", "--sheet", str(sheet)]
    assert main([*argv, "--json"]) == 0
    paper = json.loads(capsys.readouterr().out)
    assert paper["changed_frames"] > 0
    assert paper["moved"] + paper["lost"] + paper["new"] > 0
    assert len(paper["changed"]) == paper["changed_frames"]
    assert cv2.imread(str(sheet)).shape[1] == 1280
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert f"wrote the contact sheet to {sheet}" in text and "changed frame(s)" in text


def test_replay_of_a_missing_file_says_so(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "none.mcap")]) == 2
    assert "file not found (expected an MCAP recording)" in capsys.readouterr().err
