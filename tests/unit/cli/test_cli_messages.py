"""Messages that help (issue 19.5): a file of the wrong kind is named as such, a missing output
folder is an error (never created), every command that writes a file says where."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from harvestbot.cli import main
from harvestbot.core.filekind import file_kind

ROOT = Path(__file__).resolve().parents[3]
SCENE = ROOT / "fixtures/scenes/type_A_seed1.yaml"
MAP = ROOT / "fixtures/maps/paper_tunnel.yaml"
TMAP2 = ROOT / "fixtures/maps/sample_polytunnel.tmap2"


def _error(capsys, *argv) -> str:
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1, err
    return err.strip()


@pytest.fixture
def png(tmp_path) -> Path:
    p = tmp_path / "map.png"
    cv2.imwrite(str(p), np.zeros((4, 4, 3), np.uint8))
    return p


def test_file_kinds_are_told_from_their_first_bytes(tmp_path, png):
    db = tmp_path / "h.db"
    db.write_bytes(b"SQLite format 3\x00" + bytes(100))
    assert [file_kind(p) for p in (png, db, SCENE, MAP, TMAP2)] == [
        "a PNG image",
        "an SQLite database (harvest records?)",
        "a scene file",
        "a map file",
        "an LCAS tmap2 map",
    ]
    (tmp_path / "x.yaml").write_text("name: x\n")
    assert file_kind(tmp_path / "x.yaml") is None  # unknown: the parser says what is wrong


def test_plan_given_a_png_names_it(capsys, png):
    assert _error(capsys, "plan", png, "--truth") == (
        f"harvestbot: error: {png}: expected a scene file (YAML, format: harvestbot-scene/1); "
        "map.png is a PNG image"
    )


def test_config_check_given_a_png_names_it(capsys, png):
    assert _error(capsys, "config", "check", png) == (
        f"harvestbot: error: {png}: expected TOML; map.png is a PNG image"
    )


def test_run_given_a_map_file_says_how_to_simulate_it(capsys):
    assert _error(capsys, "run", "--sim", MAP, "--headless", "--direct", "--speed", "max") == (
        f"harvestbot: error: {MAP}: expected a scene or farm file; paper_tunnel.yaml is a map "
        "file: a map alone has no plants; name it in a farm file (`map: FILE` with its `rows:`, "
        "docs/simulation.md) and pass that to --sim"
    )


def test_scene_and_map_commands_given_each_others_files(capsys):
    assert _error(capsys, "scene", "check", MAP).endswith(
        "paper_tunnel.yaml is a map file (maps go to the map commands, or to a farm file's "
        "`map:` key; docs/maps.md)"
    )
    assert _error(capsys, "map", "check", SCENE).endswith(
        "expected a map file (YAML, format: harvestbot-map/1); type_A_seed1.yaml is a scene file"
    )
    assert _error(capsys, "scene", "draw", TMAP2, "--png", "x.png").endswith(
        "sample_polytunnel.tmap2 is an LCAS tmap2 map (import it with `harvestbot map import`; "
        "docs/maps.md)"
    )


@pytest.mark.parametrize(
    "argv",
    [
        ("scene", "draw", SCENE, "--png"),
        ("plan", SCENE, "--truth", "--png"),
        ("map", "draw", "--png"),
        ("scene", "new", "--type", "A", "--out"),
        ("map", "import", TMAP2, "--out"),
    ],
    ids=lambda a: " ".join(str(x) for x in a[:2]),
)
def test_a_missing_output_folder_is_an_error_and_is_not_created(tmp_path, capsys, argv):
    target = tmp_path / "no_such_folder" / "out.png"
    err = _error(capsys, *argv, target)
    assert err.startswith(f"harvestbot: error: {target}: cannot write the ")
    assert err.endswith(
        f"the folder '{target.parent}' does not exist (it is not created; make it first or "
        "choose another path)"
    )
    assert not target.parent.exists()


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        (("scene", "draw", SCENE, "--png"), "wrote the scene drawing ("),
        (("plan", SCENE, "--truth", "--png"), "wrote the plan drawing ("),
        (("map", "draw", "--png"), "wrote the map drawing ("),
    ],
    ids=lambda a: a[0] if isinstance(a, tuple) else "",
)
def test_commands_that_write_a_picture_say_where(tmp_path, capsys, argv, said):
    target = tmp_path / "out.png"
    assert main([*(str(a) for a in argv), str(target)]) == 0
    err = capsys.readouterr().err
    assert f"{said}" in err and f"px) to {target}\n" in err
    assert target.read_bytes()[:4] == b"\x89PNG"


def test_writing_a_png_to_another_name_is_refused_before_any_work(tmp_path, capsys):
    err = _error(capsys, "plan", SCENE, "--truth", "--png", tmp_path / "p.jpg")
    assert err.endswith("the plan drawing is written as PNG; use a .png name")


def test_package_metadata_uses_an_spdx_license_string():
    """setuptools >= 77 reads ``license = "SPDX"``; the old ``{text = ...}`` table printed three
    deprecation blocks on every install."""
    import tomllib

    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert data["project"]["license"] == "Apache-2.0"
    assert "setuptools>=77" in data["build-system"]["requires"]
