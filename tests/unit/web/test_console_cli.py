"""``harvestbot console --fake``: binding rules at the command line, scene files, a short serve."""

from __future__ import annotations

from pathlib import Path

from harvestbot.cli import main
from harvestbot.cli.console_cmd import scene_view
from harvestbot.sim.scene import load_scene

SCENE = Path(__file__).resolve().parents[3] / "fixtures" / "scenes" / "type_D_seed1.yaml"


def test_refuses_a_public_bind_without_token(capsys, monkeypatch):
    monkeypatch.delenv("HARVESTBOT_TOKEN", raising=False)
    assert main(["console", "--fake", "--host", "0.0.0.0", "--port", "0"]) == 2
    assert "without an operator token" in capsys.readouterr().err


def test_needs_fake_until_the_controller_has_a_link(capsys):
    assert main(["console"]) == 2
    assert "--fake" in capsys.readouterr().err


def test_serves_briefly_and_stops(capsys, monkeypatch):
    monkeypatch.delenv("HARVESTBOT_TOKEN", raising=False)
    assert main(["console", "--fake", "--port", "0", "--duration", "0.2", "--start"]) == 0
    out = capsys.readouterr()
    assert "http://127.0.0.1:" in out.out and "console stopped" in out.err


def test_scene_file_becomes_a_scene_view():
    view = scene_view(load_scene(SCENE))
    assert view.berries and view.plants and view.boxes[0].name == "table"
    assert all(b.anchor_mm is not None for b in view.berries)
    assert {b.state for b in view.berries} <= {"target", "hanging"}
