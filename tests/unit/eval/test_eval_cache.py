"""The results cache: keys, the stored form, and runs that take what is stored."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from harvestbot.cli import main
from harvestbot.config import load_config
from harvestbot.eval.cache import ResultCache, default_cache_path, trial_key
from harvestbot.eval.configs import HARVESTBOT, PAPER
from harvestbot.eval.fingerprint import code_version, config_hash, differences, environment
from harvestbot.eval.protocol import TrialSpec
from harvestbot.eval.runner import run_trials

SPECS = [
    TrialSpec("paper", "type", "A", 0, 10000, 2),
    TrialSpec("harvestbot", "type", "B", 0, 10000, 2),
]


@pytest.fixture(scope="module")
def fresh() -> list:
    return run_trials(SPECS, load_config(None)).results


def test_keys_change_with_the_configuration_the_spec_and_the_code():
    robot = load_config(None)
    h = config_hash(robot, PAPER)
    key = trial_key(h, SPECS[0], "0.1.0+aaaa")
    assert key == trial_key(config_hash(load_config(None), PAPER), SPECS[0], "0.1.0+aaaa")
    assert key != trial_key(config_hash(robot, HARVESTBOT), SPECS[0], "0.1.0+aaaa")
    deeper = robot.model_copy(
        update={"planning": robot.planning.model_copy(update={"under_push_mm": 9.0})}
    )
    assert key != trial_key(config_hash(deeper, PAPER), SPECS[0], "0.1.0+aaaa")
    assert key != trial_key(h, replace(SPECS[0], scene_seed=10001), "0.1.0+aaaa")
    assert key != trial_key(h, SPECS[0], "0.1.0+bbbb")
    version, digest = code_version().split("+")
    assert version == "0.1.0" and len(digest) == 16


def test_environments_are_compared_key_by_key():
    env = environment(load_config(None), PAPER)
    assert {"harvestbot", "code_version", "config_hash", "python", "numpy"} <= env.keys()
    assert differences(env, dict(env)) == []
    other = {**env, "numpy": "1.0"}
    assert differences(env, other) == [f"numpy: {env['numpy']} here, 1.0 there"]


def test_a_stored_result_reads_back_equal(fresh, tmp_path):
    with ResultCache(tmp_path / "c.sqlite") as cache:
        cache.put("k", "h", "v", fresh[1])
        (back,) = cache.get_many(["k", "missing"]).values()
    assert back == fresh[1] and back.targets == fresh[1].targets
    assert back.cpu_s == fresh[1].cpu_s and len(back.targets) == 2


def test_a_repeated_run_takes_every_trial_from_the_cache(fresh, tmp_path):
    robot = load_config(None)
    with ResultCache(tmp_path / "c.sqlite") as cache:
        first = run_trials(SPECS[:1], robot, cache=cache)
        assert (first.cached, len(first.ran), len(cache)) == (0, 1, 1)
        second = run_trials(SPECS, robot, cache=cache)  # one stored, one new
        assert (second.cached, len(second.ran), len(cache)) == (1, 1, 2)
        third = run_trials(SPECS, robot, cache=cache)
        assert (third.cached, third.ran, third.where) == (2, [], "cache")
    assert third.results == fresh and [r.from_cache for r in third.results] == [True, True]


def test_the_eval_command_uses_the_cache_unless_told_not_to(tmp_path, capsys):
    base = ["eval", "--config", "paper", "--scale", "0.03", "--cycle-repeats", "0", "--quiet"]
    out = tmp_path / "e.json"
    assert main([*base, "--json", str(out)]) == 0
    assert json.loads(out.read_text())["timing"]["cached_trials"] == 0
    assert len(ResultCache(default_cache_path())) == 5
    assert main([*base, "--json", str(out)]) == 0
    assert json.loads(out.read_text())["timing"]["cached_trials"] == 5
    assert "5 trials (5 from the cache)" in capsys.readouterr().out
    other = tmp_path / "other.sqlite"
    assert main([*base, "--no-cache", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["timing"]["cached_trials"] == 0
    assert not other.exists()
    assert main([*base, "--no-cache", "--cache", str(other)]) == 2
    assert "--no-cache" in capsys.readouterr().err
