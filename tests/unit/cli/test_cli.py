"""The command line as a user meets it: exit status 2 and one clear line on bad input."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from harvestbot.cli import main

ROOT = Path(__file__).resolve().parents[3]


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_config_check_prints_the_resolved_config(capsys):
    code, out, _ = run(capsys, "config", "check", str(ROOT / "fixtures/config/sim.toml"))
    assert code == 0
    assert "rail.safety_distance_mm = 300.0" in out
    code, out, _ = run(capsys, "config", "check", str(ROOT / "fixtures/config/sim.toml"), "--json")
    assert json.loads(out)["config"]["planning"]["push_radius_mm"] == 50.0


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("[camera]\nfx = -1\n", "camera.fx"),
        ("nope = 1\n", "nope: unknown key"),
        ("[[[", "not valid TOML"),
        ("", "file is empty"),
    ],
)
def test_config_check_bad_files_exit_2_with_one_line(tmp_path, capsys, content, needle):
    p = tmp_path / "bad.toml"
    p.write_text(content)
    code, _, err = run(capsys, "config", "check", str(p))
    assert code == 2
    assert needle in err
    assert len(err.strip().splitlines()) == 1


def test_config_check_missing_file(capsys):
    code, _, err = run(capsys, "config", "check", "/nonexistent/robot.toml")
    assert code == 2 and "file not found" in err


def test_scene_new_check_draw(tmp_path, capsys):
    scene = tmp_path / "c.yaml"
    png = tmp_path / "c.png"
    assert run(capsys, "scene", "new", "--type", "C", "--seed", "3", "--out", str(scene))[0] == 0
    code, out, _ = run(capsys, "scene", "check", str(scene), "--json")
    assert code == 0 and json.loads(out)["growth_type"] == "C"
    assert run(capsys, "scene", "draw", str(scene), "--png", str(png))[0] == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_scene_new_to_stdout_is_deterministic(capsys):
    _, first, _ = run(capsys, "scene", "new", "--type", "E", "--seed", "11")
    _, second, _ = run(capsys, "scene", "new", "--type", "E", "--seed", "11")
    assert first == second and first.startswith("format: harvestbot-scene/1")


def test_scene_errors_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nsunlight: 10\nplants: 5\n")
    code, _, err = run(capsys, "scene", "check", str(bad))
    assert code == 2 and "plants" in err
    code, _, err = run(
        capsys,
        "scene",
        "draw",
        str(ROOT / "fixtures/scenes/type_A_seed1.yaml"),
        "--png",
        str(tmp_path / "x.jpg"),
    )
    assert code == 2 and "PNG" in err
    code, _, err = run(capsys, "scene", "new", "--row", "50")
    assert code == 2 and "--row" in err


def test_usage_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["scene", "new", "--type", "Q"])
    assert info.value.code == 2


def test_console_script_runs():
    r = subprocess.run(
        [sys.executable, "-m", "harvestbot", "--version"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0 and "harvestbot" in r.stdout
