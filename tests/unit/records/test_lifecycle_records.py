"""Records of the run lifecycle: version-1 databases migrate to the interrupted outcome; runs a
killed process left running are closed at the next start."""

from __future__ import annotations

import sqlite3

from harvestbot.core.types import ArmId, PickOutcome
from harvestbot.records import AttemptRecord, HarvestStore, summarise
from harvestbot.records.schema import SCHEMA_VERSION


def _v1_database(path) -> None:
    """A version-1 database with one attempt (its CHECK refuses 'interrupted')."""
    store = HarvestStore(path)
    run = store.start_run(robot="sim", source="row", arms=1, seed=1)
    area = store.start_area(run, 0, "n0", row="r1", offset_mm=0.0, time_s=0.0)
    store.record_attempt(
        AttemptRecord(run, area, ArmId.ARM1, "t1", 1, PickOutcome.PICKED, 1.0, 5.0)
    )
    store.close()
    con = sqlite3.connect(path)
    con.executescript(
        "PRAGMA foreign_keys=OFF; BEGIN;"
        "CREATE TABLE old AS SELECT * FROM pick_attempts; DROP TABLE pick_attempts;"
        "CREATE TABLE pick_attempts (attempt_id INTEGER PRIMARY KEY, run_id INTEGER NOT NULL,"
        " area_id INTEGER NOT NULL, arm INTEGER NOT NULL, target_key TEXT NOT NULL, berry_id TEXT,"
        " attempt INTEGER NOT NULL, outcome TEXT NOT NULL CHECK (outcome IN"
        " ('picked', 'failed', 'skipped')), failure_cause TEXT, x_mm REAL, y_mm REAL, z_mm REAL,"
        " diameter_mm REAL, started_s REAL NOT NULL, ended_s REAL NOT NULL,"
        " duration_s REAL NOT NULL, detail TEXT);"
        "INSERT INTO pick_attempts SELECT * FROM old; DROP TABLE old;"
        "UPDATE meta SET value = '1' WHERE key = 'schema_version'; COMMIT;"
    )
    con.close()


def test_a_version_1_database_migrates_keeping_its_rows(tmp_path):
    db = tmp_path / "v1.sqlite"
    _v1_database(db)
    store = HarvestStore(db)
    assert store.query("SELECT value FROM meta WHERE key = 'schema_version'")[0][0] == str(
        SCHEMA_VERSION
    )
    (row,) = store.query("SELECT attempt_id, target_key, outcome FROM pick_attempts")
    assert tuple(row) == (1, "t1", "picked")
    run = store.start_run(robot="sim", source="row", arms=1, seed=1)
    area = store.start_area(run, 0, "n0", row="r1", offset_mm=0.0, time_s=0.0)
    store.record_attempt(
        AttemptRecord(run, area, ArmId.ARM1, "t2", 1, PickOutcome.INTERRUPTED, 1.0, 2.0)
    )
    s = summarise(store, run)
    assert (s["targets"], s["attempts"], s["interrupted_attempts"]) == (0, 0, 1)
    store.close()


def test_runs_left_running_by_a_killed_process_are_closed_with_their_areas_and_punnets(tmp_path):
    store = HarvestStore(tmp_path / "k.sqlite")
    killed = store.start_run(robot="sim", source="row", arms=2, seed=1)
    store.start_area(killed, 0, "n0", row="r1", offset_mm=0.0, time_s=0.0)
    store.punnet_attached(killed, ArmId.ARM1, 0.0)
    done = store.start_run(robot="sim", source="row", arms=2, seed=1)
    store.end_run(done, "completed")
    assert store.close_abandoned_runs() == [killed]
    rows = {r["run_id"]: (r["status"], r["stop_reason"]) for r in store.query("SELECT * FROM runs")}
    assert rows == {killed: ("stopped", "process killed"), done: ("completed", None)}
    assert store.query("SELECT status FROM image_areas")[0][0] == "aborted"
    assert store.query("SELECT status FROM punnets")[0][0] == "released"
    assert store.close_abandoned_runs() == []
    store.close()
