"""The commissioning commands against the emulated drives (``--sim``)."""

from __future__ import annotations

import json

from harvestbot.cli import main


def test_can_scan_sim_finds_every_configured_drive(capsys):
    assert main(["hw", "can-scan", "--sim", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    names = [n["name"] for n in data["nodes"]]
    assert names == ["arm1.x", "arm1.y", "arm1.z", "arm2.x", "arm2.y", "arm2.z", "station"]
    assert all(n["device_type"] == "0x00020192" for n in data["nodes"])
    assert data["missing"] == []


def test_station_up_and_arm_move_sim(capsys):
    assert main(["hw", "station", "up", "--sim", "--sim-speed", "4", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert abs(data["position_mm"] - 180.0) < 0.6 and data["health"] == "normal"
    argv = ["hw", "arm", "move", "120", "80", "40", "--sim", "--sim-speed", "4", "--json"]
    assert main(argv) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["target_reached"] and data["homed"]
    assert max(abs(a - b) for a, b in zip(data["position_mm"], (120, 80, 40), strict=True)) < 0.6


def test_arm_move_outside_the_workspace_is_one_clear_error(capsys):
    assert main(["hw", "arm", "move", "100", "900", "40", "--sim", "--sim-speed", "4"]) == 2
    assert "workspace" in capsys.readouterr().err
