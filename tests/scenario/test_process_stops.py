"""``harvestbot run --sim ... --headless`` as a process: SIGINT stops it safely and prints the
summary; ``kill -9`` mid-run leaves a database that opens with every committed attempt, and
``harvestbot run --resume`` continues from the next unvisited image area."""

from __future__ import annotations

import os
import queue
import signal
import sqlite3
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from scenario_kit import ROOT, db_rows, row_farm, sim_config

from harvestbot.app import SimOptions, simulated_robot
from harvestbot.core.errors import ConfigurationError
from harvestbot.records import HarvestStore
from harvestbot.sim.scene import save_scene
from harvestbot.sim.scenegen import generate_row

#: Real seconds to wait for a progress line (the process imports, homes and perceives first).
LINE_TIMEOUT_S = 30.0
#: Real seconds a stopped or resumed process may take to exit.
EXIT_TIMEOUT_S = 30.0
#: A 3.6 m row segment: three image areas, a few seconds at --speed max with direct devices.
ROW_MM, ROW_SEED = 3600.0, 5


class Harvest:
    """A ``harvestbot run`` subprocess whose stdout lines are read by a thread."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "harvestbot", "run", *args],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        self.lines: queue.Queue[str | None] = queue.Queue()
        self.seen: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))
        self.lines.put(None)

    def wait_for(self, text: str) -> str:
        """The first output line containing ``text`` (fails on exit or timeout)."""
        while True:
            try:
                line = self.lines.get(timeout=LINE_TIMEOUT_S)
            except queue.Empty:
                pytest.fail(f"no line with {text!r} within {LINE_TIMEOUT_S} s: {self.seen[-5:]}")
            if line is None:
                pytest.fail(f"the process ended before {text!r}: {self.seen[-10:]}")
            self.seen.append(line)
            if text in line:
                return line

    def finish(self) -> tuple[int, str]:
        """Exit code and the rest of the output."""
        code = self.proc.wait(timeout=EXIT_TIMEOUT_S)
        self._reader.join(timeout=EXIT_TIMEOUT_S)
        rest = []
        while not self.lines.empty():
            line = self.lines.get()
            if line is not None:
                rest.append(line)
        self.seen.extend(rest)
        return code, "\n".join(self.seen)

    def close(self) -> None:
        """Make sure the process is gone and its pipe closed (test clean-up)."""
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=EXIT_TIMEOUT_S)
        self._reader.join(timeout=EXIT_TIMEOUT_S)
        if self.proc.stdout is not None:
            self.proc.stdout.close()


@pytest.fixture
def row_scene(tmp_path: Path) -> Path:
    path = tmp_path / "row.yaml"
    save_scene(generate_row(ROW_MM, ROW_SEED), path)
    return path


def _sim_args(scene: Path, db: Path, *extra: str) -> tuple[str, ...]:
    return (
        "--sim",
        str(scene),
        "--headless",
        "--direct",
        "--speed",
        "max",
        "--db",
        str(db),
        *extra,
    )


def test_sigint_stops_the_run_safely_and_prints_the_summary(row_scene, tmp_path):
    db = tmp_path / "sigint.sqlite"
    run = Harvest(*_sim_args(row_scene, db))
    try:
        run.wait_for("perception: a0")
        run.proc.send_signal(signal.SIGINT)
        code, out = run.finish()
    finally:
        run.close()
    assert code == 0, out
    assert "run stopped: stopped by SIGINT" in out
    assert "image areas" in out and "picked" in out  # the summary
    assert "Traceback" not in out
    (row,) = db_rows(db, "SELECT status, stop_reason, ended_utc FROM runs")
    assert row["status"] == "stopped" and row["stop_reason"] == "stopped by SIGINT"
    assert row["ended_utc"] is not None
    statuses = [a["status"] for a in db_rows(db, "SELECT status FROM image_areas ORDER BY seq")]
    assert statuses and "started" not in statuses


def _attempts(db: Path, run_id: int) -> list[tuple[object, ...]]:
    return [
        tuple(r)
        for r in db_rows(
            db,
            "SELECT attempt_id, area_id, arm, target_key, attempt, outcome, failure_cause, "
            "berry_id, started_s, ended_s FROM pick_attempts WHERE run_id = ? ORDER BY attempt_id",
            (run_id,),
        )
    ]


def test_kill_9_then_resume_continues_from_the_next_unvisited_area(row_scene, tmp_path):
    db = tmp_path / "killed.sqlite"
    first = Harvest(*_sim_args(row_scene, db))
    try:
        first.wait_for("perception: a1")  # area 0 is done, area 1 being harvested
        (killed_run,) = [r["run_id"] for r in db_rows(db, "SELECT run_id FROM runs")]
        committed = _attempts(db, killed_run)
        os.kill(first.proc.pid, signal.SIGKILL)
        code, _ = first.finish()
    finally:
        first.close()
    assert code == -signal.SIGKILL

    # The database opens and holds every attempt committed before the kill (and maybe more).
    con = sqlite3.connect(db)
    try:
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        con.close()
    after_kill = _attempts(db, killed_run)
    assert after_kill[: len(committed)] == committed
    assert after_kill, "the killed run recorded no attempt"
    (run,) = db_rows(db, "SELECT status FROM runs")
    assert run["status"] == "running"  # nobody could close it: the next start does
    done_before = {
        a["seq"]
        for a in db_rows(
            db, "SELECT seq FROM image_areas WHERE run_id = ? AND status = 'done'", (killed_run,)
        )
    }
    assert 0 in done_before

    second = Harvest(*_sim_args(row_scene, db, "--resume"))
    try:
        code, out = second.finish()
    finally:
        second.close()
    assert code == 0, out
    assert f"resuming run {killed_run}: {len(done_before)} of 3 image areas done" in out
    assert f"run {killed_run} was left running by a killed process: stopped" in out
    runs = db_rows(db, "SELECT run_id, status, stop_reason, resumed_from FROM runs ORDER BY run_id")
    assert len(runs) == 2
    assert (runs[0]["status"], runs[0]["stop_reason"]) == ("stopped", "process killed")
    assert not db_rows(db, "SELECT * FROM punnets WHERE status != 'released' AND run_id = ?",
                       (killed_run,))  # fmt: skip
    # The resumed world no longer hangs what the killed run cut: no berry is picked twice.
    picked = db_rows(
        db,
        "SELECT berry_id, COUNT(*) AS n FROM pick_attempts WHERE outcome = 'picked' "
        "AND berry_id IS NOT NULL GROUP BY berry_id",
    )
    assert picked and all(r["n"] == 1 for r in picked)
    resumed = runs[1]
    assert resumed["resumed_from"] == killed_run and resumed["status"] == "completed"
    new_seqs = [
        a["seq"]
        for a in db_rows(
            db,
            "SELECT seq FROM image_areas WHERE run_id = ? ORDER BY area_id",
            (resumed["run_id"],),
        )
    ]
    # It starts at the first area the killed run did not finish and never redoes a done one.
    next_seq = min(set(range(max(done_before) + 2)) - done_before)
    assert new_seqs and new_seqs[0] == next_seq
    assert not set(new_seqs) & done_before
    done = db_rows(
        db, "SELECT seq, COUNT(*) AS n FROM image_areas WHERE status = 'done' GROUP BY seq"
    )
    assert all(r["n"] == 1 for r in done)
    assert {r["seq"] for r in done} == done_before | set(new_seqs)
    # The killed run's attempts are still there, untouched.
    assert _attempts(db, killed_run) == after_kill


async def test_resume_refuses_a_database_whose_unfinished_run_harvested_another_farm(tmp_path):
    config = sim_config()
    db = tmp_path / "other.sqlite"
    store = HarvestStore(db)
    store.start_run(robot="harvestbot", source="another-farm", arms=2, seed=1)
    store.close()
    farm = row_farm(config, 1200.0, 1)
    options = SimOptions(speed=None, wire=False, db_path=str(db), resume=True)
    with pytest.raises(ConfigurationError, match="resume it with the same farm and seed"):
        async with simulated_robot(config, farm, options):
            pytest.fail("a resumed run must not start on another farm")
