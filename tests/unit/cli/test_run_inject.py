"""``run --sim --inject PLAN``: faults on a schedule, refused with the reason before anything
starts when the plan is malformed or needs the wire emulators."""

from __future__ import annotations

from harvestbot.cli import main


def test_a_malformed_plan_names_the_item_and_the_kinds(capsys):
    assert main(["run", "--sim", "--headless", "--inject", "camera-stall:3@1,melt@2"]) == 2
    err = capsys.readouterr().err
    assert "--inject: 'melt@2': expected KIND[:ARG]@AREA" in err and "camera-stall" in err


def test_wire_faults_with_direct_devices_are_refused(capsys):
    argv = ["run", "--sim", "--headless", "--direct", "--inject", "drive-emcy:arm2.y@0"]
    assert main(argv) == 2
    assert "drive-emcy need(s) the wire emulators: drop --direct" in capsys.readouterr().err


def test_a_camera_stall_is_ridden_out_and_shown_as_an_incident(tmp_path, capsys):
    argv = ["run", "--sim", "--headless", "--direct", "--speed", "max", "--max-areas", "2"]
    argv += ["--db", str(tmp_path / "h.sqlite"), "--inject", "camera-stall:3@0"]
    assert main(argv) == 0
    out = capsys.readouterr()
    assert "camera outage" in out.out + out.err
    assert "device incidents: camera camera_outage 1 (1 recovered" in out.out
