"""Sweep files: the grid, the settings' names, the baseline, and a clear error per bad key."""

from pathlib import Path

import pytest

from harvestbot.config import load_config
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import GrowthType
from harvestbot.eval.sweep import sweep_trials
from harvestbot.eval.sweepspec import load_sweep, setting_setup

FIXTURES = Path(__file__).parents[3] / "fixtures" / "sweeps"


def write(tmp_path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


GOOD = """
[sweep]
seeds = "1-3"
targets = { E = 4 }
cycle_repeats = 0
baseline = { planning = { under_push_mm = 15.0 } }
[grid.planning]
under_push_mm = [5.0, 15.0]
separation_rule = "improved"
[grid.vision]
segmentation = ["paper", "improved"]
"""


def test_a_grid_is_every_combination_named_by_what_varies(tmp_path):
    sweep = load_sweep(write(tmp_path, GOOD))
    names = [s.name for s in sweep.settings]
    assert names == [
        "under_push_mm=5, segmentation=paper",
        "under_push_mm=5, segmentation=improved",
        "under_push_mm=15, segmentation=paper",
        "under_push_mm=15, segmentation=improved",
    ]
    # Unspecified baseline keys take the grid's first value.
    assert sweep.baseline == "under_push_mm=15, segmentation=paper"
    assert sweep.seeds == [1, 2, 3] and sweep.targets == {GrowthType.E: 4}
    assert sweep.base == "harvestbot" and sweep.name == "s"


def test_a_setting_changes_the_robot_and_the_controller_settings(tmp_path):
    sweep = load_sweep(write(tmp_path, GOOD))
    robot = load_config(None)
    changed, config = setting_setup(sweep, sweep.settings[2], robot)
    assert changed.planning.under_push_mm == 15.0 and robot.planning.under_push_mm == 5.0
    assert config.segmentation == "paper" and config.settings.separation_rule == "improved"
    assert config.settings.order == "optimal"  # the rest is the base configuration's
    specs, setups = sweep_trials(sweep, robot)
    # 4 settings x 3 seeds x 4 E scenes, every setting on the same scene seeds.
    assert len(specs) == 48 and set(setups) == {s.name for s in sweep.settings}
    seeds = {n: sorted(s.scene_seed for s in specs if s.config == n) for n in setups}
    assert len({tuple(v) for v in seeds.values()}) == 1
    assert len({s.hash for s in setups.values()}) == 4


def test_the_example_sweeps_load():
    push = load_sweep(FIXTURES / "under_push.toml")
    assert [s.name for s in push.settings] == ["under_push_mm=5", "under_push_mm=15"]
    assert push.baseline == "under_push_mm=5" and len(push.seeds) == 16
    small = load_sweep(FIXTURES / "small.toml")
    assert len(small.settings) == 4 and small.areas_per_seed() == 2


@pytest.mark.parametrize(
    ("text", "key", "words"),
    [
        ("[sweep]\nseeds='1-2'\n[grid.planning]\nno_such=[1]", "grid.planning.no_such", "unknown"),
        ("[sweep]\nseeds='1-2'\n[grid.motion]\nx=[1]", "grid.motion", "unknown key"),
        (
            "[sweep]\nseeds='1-2'\n[grid.planning]\nunder_push_mm=[-3]",
            "grid.planning.under_push_mm",
            "greater",
        ),
        ("[sweep]\nseeds='1-2'\n[grid.planning]\narms=[1, 2]", "grid.planning.arms", "per trial"),
        (
            "[sweep]\nseeds='1-2'\n[grid.planning]\norder=['paper','paper']",
            "grid.planning.order",
            "repeated",
        ),
        (
            "[sweep]\nseeds='1-2'\n[grid.vision]\nsegmentation=['fancy']",
            "grid.vision.segmentation",
            "'paper' or 'improved'",
        ),
        ("[sweep]\n[grid.planning]\norder=['paper']", "sweep.seeds", "missing"),
        ("[sweep]\nseeds='3-1'", "sweep.seeds", "go up"),
        ("[sweep]\nseeds=[1, 1]", "sweep.seeds", "repeated"),
        ("[sweep]\nseeds='1'\nbase='robot'", "sweep.base", "expected one of"),
        ("[sweep]\nseeds='1'\ntargets={F=3}", "sweep.targets.F", "growth type"),
        ("[sweep]\nseeds='1'\ntargets={E=3}\nscale=0.2", "sweep.targets", "not both"),
        ("[sweep]\nseeds='1'\nscale=0", "sweep.scale", "(0, 10]"),
        ("[sweep]\nseeds='1'\ncycle_repeats=-1", "sweep.cycle_repeats", "whole number"),
        ("[sweep]\nseeds='1'\ncycle_tests=[[3, 2]]", "sweep.cycle_tests", "arms 1 or 2"),
        ("[sweep]\nseeds='1'\nworkers=2", "sweep.workers", "unknown key"),
        (
            "[sweep]\nseeds='1'\nbaseline={planning={order='paper'}}\n[grid.planning]\norder=['optimal']",
            "sweep.baseline.planning.order",
            "not one of",
        ),
        (
            "[sweep]\nseeds='1'\nbaseline={planning={arms=1}}\n[grid.planning]\norder=['optimal']",
            "sweep.baseline.planning.arms",
            "not a key",
        ),
        ("[sweeps]\nseeds='1'", "sweeps", "unknown key"),
    ],
)
def test_bad_sweep_files_name_the_key(tmp_path, text, key, words):
    path = write(tmp_path, text)
    with pytest.raises(ConfigurationError) as e:
        load_sweep(path)
    assert e.value.key == key and e.value.source == str(path)
    assert words in str(e.value)


def test_a_missing_or_broken_file_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigurationError, match="file not found"):
        load_sweep(tmp_path / "none.toml")
    with pytest.raises(ConfigurationError, match="not valid TOML"):
        load_sweep(write(tmp_path, "[sweep"))
