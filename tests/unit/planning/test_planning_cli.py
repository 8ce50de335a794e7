"""The planning commands as a user meets them, and the ground-truth blocks of the scene fixtures."""

import json
import math
from pathlib import Path

import pytest

from harvestbot.cli import main
from harvestbot.config.models import CameraConfig
from harvestbot.core.types import BlockName
from harvestbot.sim.scene import load_scene
from harvestbot.sim.scenegen import generate_type_scene
from harvestbot.sim.truth_blocks import truth_targets

ROOT = Path(__file__).resolve().parents[3]
SCENES = ROOT / "fixtures" / "scenes"


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_separation_command_prints_push_and_path(capsys):
    argv = ["separation", "--bottom", "F,R", "--start", "60,-120", "--json", "--rule", "paper"]
    code, out, _ = run(capsys, *argv)
    assert code == 0
    d = json.loads(out)
    assert d["G_push_mm"] == [-50.0, 0.0]  # enters from the right, nearer to S
    assert d["C_as_printed"][0] == 0.0  # the printed eq 5 would push along y
    assert [w["kind"] for w in d["path"]] == ["approach", "push"]
    # The improved rule (the simulated robot's default) reaches P from below first.
    code, out, _ = run(capsys, *argv[:-2])
    assert [w["kind"] for w in json.loads(out)["path"]] == ["approach", "approach", "push"]
    code, out, _ = run(capsys, "separation", "--bottom", "LF,LR,R", "--top", "LF")
    assert code == 0 and "G_push" in out and "swallow lift" in out


def test_separation_command_pushes_an_obstacle_under_the_target_just_under_its_tip(capsys):
    argv = ["separation", "--bottom", "LF,LR", "--json"]
    _, usual, _ = run(capsys, *argv)
    code, under, _ = run(capsys, *argv, "--under")
    tip = -1.2 * 34.0 / 2
    assert code == 0
    assert json.loads(usual)["O_rel_mm"][2] == pytest.approx(tip - 60.0)
    d = json.loads(under)
    assert d["push_under"] and d["O_rel_mm"][2] == pytest.approx(tip - 5.0, abs=0.01)
    assert "F" in d["bottom_occupied"]
    _, paper, _ = run(capsys, *argv, "--under", "--rule", "paper")
    assert not json.loads(paper)["push_under"]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--bottom", "LF,Q"], "unknown block name 'Q'"),
        (["--start", "0,-400"], "start S y = -100.0 mm outside arm1 y limits"),
        (["--start", "a,b"], "--start: expected numbers"),
        (["--target", "2000,300,300"], "target x = 2000.0 mm outside arm1 x limits"),
    ],
)
def test_separation_command_bad_input_is_one_line(capsys, argv, needle):
    code, _, err = run(capsys, "separation", *argv)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1


def test_plan_truth_json_and_png(capsys, tmp_path):
    png = tmp_path / "plan.png"
    code, out, _ = run(
        capsys,
        "plan",
        str(SCENES / "type_D_seed1.yaml"),
        "--truth",
        "--order",
        "optimal",
        "--json",
        "--png",
        str(png),
    )
    assert code == 0
    d = json.loads(out)
    assert d["source"] == "truth" and d["safety_violations"] == 0
    picked = [t for a in d["arms"] for t in a["order"]]
    assert sorted(picked) == ["p1-b1", "p1-b2"]
    first = d["arms"][0]["picks"][0] if d["arms"][0]["picks"] else d["arms"][1]["picks"][0]
    assert first["waypoints"][-1]["kind"] == "retreat"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plan_one_arm_text(capsys):
    code, out, _ = run(capsys, "plan", str(SCENES / "type_B_seed1.yaml"), "--truth", "--arms", "1")
    assert code == 0 and "one_arm order from truth" in out and "arm2" not in out


def test_plan_missing_scene_is_a_clear_error(capsys):
    code, _, err = run(capsys, "plan", "/nonexistent/scene.yaml", "--truth")
    assert code == 2 and "file not found" in err


def test_truth_blocks_of_the_fixtures():
    cam = CameraConfig()
    (a,) = truth_targets(load_scene(SCENES / "type_A_seed1.yaml"), cam, 50, marked_only=True)
    assert a.blocks.bottom_occupied == frozenset() and a.blocks.top_occupied == frozenset()
    (e,) = truth_targets(load_scene(SCENES / "type_E_seed1.yaml"), cam, 50, marked_only=True)
    # Fully surrounded: most top blocks hold neighbours, and there is a front neighbour.
    assert len(e.blocks.top_occupied) >= 4
    assert BlockName.F in e.blocks.top_occupied | e.blocks.bottom_occupied


@pytest.mark.parametrize(("seed", "under"), [(0, True), (5, True), (1, False)])
def test_truth_blocks_see_a_berry_hanging_under_the_target(seed, under):
    scene = generate_type_scene("E", seed)
    (t,) = scene.targets()
    tip = t.center_mm[2] - 0.6 * t.length_mm
    hanging = [
        b
        for b in scene.berries()
        if not b.ripe
        and math.dist(b.center_mm[:2], t.center_mm[:2]) < t.diameter_mm / 2
        and b.center_mm[2] < tip
    ]
    assert bool(hanging) is under
    (e,) = truth_targets(scene, CameraConfig(), 50, marked_only=True)
    assert e.blocks.under_occupied is under


def test_plan_from_the_rendered_frame_finds_the_target(capsys):
    code, out, _ = run(capsys, "plan", str(SCENES / "type_A_seed1.yaml"), "--json")
    assert code == 0
    d = json.loads(out)
    assert d["source"] == "perception"
    xs = [p["position_mm"][0] for a in d["arms"] for p in a["picks"]]
    # The scene's target p1-b1 is at x = 508 mm; perception localises it within a few mm.
    assert any(abs(x - 508.2) < 15 for x in xs)


def test_truth_marked_only(capsys):
    scene = str(SCENES / "type_A_seed1.yaml")
    code, out, _ = run(capsys, "plan", scene, "--truth", "--marked-only", "--json")
    assert code == 0
    assert [t for a in json.loads(out)["arms"] for t in a["order"]] == ["p1-b1"]


def test_bench_planning_runs_small(capsys):
    code, out, _ = run(capsys, "bench", "planning", "--areas", "4", "--timing-areas", "2", "--json")
    assert code == 0
    d = json.loads(out)
    assert d["areas"] == 4 and d["safety_violations"] == {"paper": 0, "optimal": 0}
    assert d["all"]["optimal_total_s"] <= d["all"]["paper_total_s"] + 0.5
    assert d["planning_ms_12_berries"]["optimal"]["areas"] == 2
