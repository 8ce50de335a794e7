"""Trials on Dask: a LocalCluster and a scheduler + worker started with Dask's own command line
give the results of the local path; a worker with other code is refused before any trial; a
client killed with SIGKILL mid-sweep resumes from the cache without running a trial twice; a
trial's result does not depend on what ran before it in the same process."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from harvestbot.cli import main
from harvestbot.config import load_config
from harvestbot.core.errors import ConfigurationError
from harvestbot.eval import cluster
from harvestbot.eval.cache import ResultCache
from harvestbot.eval.protocol import TrialSpec
from harvestbot.eval.sweep import deterministic_part, run_sweep
from harvestbot.eval.sweepspec import load_sweep
from harvestbot.eval.trial import run_trial

#: Two settings, two seeds, one A and one E scene each: 8 short trials (Table 4 areas, longer,
#: are in test_sweep_cmd.py).
TINY = """
[sweep]
name = "tiny"
seeds = "1-2"
targets = { A = 1, E = 1 }
cycle_repeats = 0
[grid.planning]
under_push_mm = [5.0, 15.0]
"""
TRIALS = 8


@pytest.fixture(scope="module")
def tiny_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("sweep") / "tiny.toml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def reference(tiny_file) -> dict:
    """The tiny sweep on the local path, in this process, without a cache."""
    return run_sweep(load_sweep(tiny_file), load_config(None))


def test_the_reference_ran_every_trial(reference):
    assert reference["trials"] == TRIALS and reference["timing"]["trials_run"] == TRIALS
    assert reference["timing"]["where"] == "local"


def test_a_local_cluster_gives_the_local_results(tiny_file, reference):
    doc = run_sweep(load_sweep(tiny_file), load_config(None), scheduler="local:2")
    assert doc["workers"] == 2 and doc["timing"]["where"] == "local:2"
    assert deterministic_part(doc) == deterministic_part(reference)


def test_a_cli_scheduler_and_worker_give_the_local_results(tiny_file, reference, dask_cli_cluster):
    doc = run_sweep(load_sweep(tiny_file), load_config(None), scheduler=dask_cli_cluster)
    assert doc["workers"] == 1 and doc["timing"]["where"] == dask_cli_cluster
    assert deterministic_part(doc) == deterministic_part(reference)


def test_a_worker_with_other_code_is_refused_before_any_trial(
    tiny_file, dask_cli_cluster, monkeypatch, tmp_path
):
    real = cluster.environment

    def edited(robot, config):  # this client's sources differ from the worker's
        return {**real(robot, config), "code_version": "0.1.0+edited"}

    monkeypatch.setattr(cluster, "environment", edited)
    cache = ResultCache(tmp_path / "c.sqlite")
    with pytest.raises(cluster.WorkerMismatchError) as e:
        run_sweep(load_sweep(tiny_file), load_config(None), scheduler=dask_cli_cluster, cache=cache)
    assert "worker tcp://127.0.0.1:" in str(e.value) and "code_version: 0.1.0+edited here" in str(
        e.value
    )
    assert len(cache) == 0  # nothing ran


def test_scheduler_addresses_are_checked(monkeypatch):
    for bad in ("local:0", "local:x", "host:8786"):
        with pytest.raises(ConfigurationError, match="--scheduler"):
            cluster.parse_scheduler(bad)
    assert cluster.parse_scheduler("local:3") == 3
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT_S", 1.0)
    with (
        pytest.raises(ConfigurationError, match="cannot reach a Dask scheduler"),
        cluster.connect("tcp://127.0.0.1:9"),
    ):
        pass
    assert main(["eval", "--workers", "2", "--scheduler", "local:2", "--quiet"]) == 2


def test_a_killed_client_resumes_without_running_a_trial_twice(
    tiny_file, reference, dask_cli_cluster, tmp_path
):
    db = tmp_path / "resume.sqlite"
    harvestbot = str(Path(sys.executable).parent / "harvestbot")
    command = [harvestbot, "sweep", str(tiny_file), "--scheduler", dask_cli_cluster]
    client = subprocess.Popen(
        [*command, "--cache", str(db), "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ},
    )
    stored = 0
    deadline = time.monotonic() + 50
    while stored < 3 and time.monotonic() < deadline and client.poll() is None:
        time.sleep(0.05)
        stored = _rows(db)
    client.send_signal(signal.SIGKILL)
    client.wait()
    assert client.returncode == -signal.SIGKILL, client.stderr.read().decode()  # type: ignore[union-attr]
    client.stderr.close()  # type: ignore[union-attr]
    stored = _rows(db)
    assert 3 <= stored < TRIALS
    with ResultCache(db) as cache:
        doc = run_sweep(
            load_sweep(tiny_file), load_config(None), scheduler=dask_cli_cluster, cache=cache
        )
        assert len(cache) == TRIALS
    assert doc["timing"]["cached_trials"] == stored
    assert doc["timing"]["trials_run"] == TRIALS - stored  # none of the stored ones again
    assert deterministic_part(doc) == deterministic_part(reference)


def _rows(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as con:
            return int(con.execute("SELECT COUNT(*) FROM trial").fetchone()[0])
    except sqlite3.OperationalError:  # the table is not there yet
        return 0


def test_a_trial_does_not_depend_on_what_ran_before_it():
    robot = load_config(None)
    a = TrialSpec("harvestbot", "type", "A", 0, 10000, 2)
    e = TrialSpec("harvestbot", "type", "E", 0, 20000, 2)
    first = run_trial(a, robot)
    run_trial(e, robot)  # fills every cache and module state a trial touches
    again = run_trial(a, robot)
    assert again == first
    # Everything but where, when and how long it ran.
    machine = {"cpu_s", "wall_s", "started_at", "worker", "from_cache"}
    assert {k: v for k, v in again.as_dict().items() if k not in machine} == {
        k: v for k, v in first.as_dict().items() if k not in machine
    }
