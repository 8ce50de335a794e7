"""The harvest-record schema (SQLite). Documented in docs/records.md; bump SCHEMA_VERSION with any
change and add a migration in ``store.py``."""

from __future__ import annotations

SCHEMA_VERSION = 2

_PICK_ATTEMPTS = """
CREATE TABLE IF NOT EXISTS {name} (
    attempt_id    INTEGER PRIMARY KEY,
    run_id        INTEGER NOT NULL REFERENCES runs(run_id),
    area_id       INTEGER NOT NULL REFERENCES image_areas(area_id),
    arm           INTEGER NOT NULL CHECK (arm IN (1, 2)),
    target_key    TEXT NOT NULL,         -- stable id of the perceived target within the area
    berry_id      TEXT,                  -- scene berry id (simulation ground truth), else NULL
    attempt       INTEGER NOT NULL CHECK (attempt IN (1, 2)),
    outcome       TEXT NOT NULL CHECK (outcome IN ('picked', 'failed', 'skipped', 'interrupted')),
    failure_cause TEXT,                  -- Table 3 category (FailureCause) when not picked
    x_mm REAL, y_mm REAL, z_mm REAL,     -- perceived target, arm frame
    diameter_mm   REAL,
    started_s     REAL NOT NULL,
    ended_s       REAL NOT NULL,
    duration_s    REAL NOT NULL,         -- manipulation time: pick plus travel to the next target
    detail        TEXT                   -- JSON: phase durations, swallowed ids, ...
);
"""


def pick_attempts_table(name: str = "pick_attempts") -> str:
    """The DDL of the attempts table (the migration to version 2 rebuilds it under a new name)."""
    return _PICK_ATTEMPTS.format(name=name)


SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS runs (
    run_id       INTEGER PRIMARY KEY,
    started_utc  TEXT NOT NULL,
    ended_utc    TEXT,
    robot        TEXT NOT NULL,
    source       TEXT NOT NULL,          -- scene, row or farm the run harvests
    arms         INTEGER NOT NULL CHECK (arms IN (1, 2)),
    seed         INTEGER,
    status       TEXT NOT NULL CHECK (status IN ('running', 'completed', 'stopped', 'faulted')),
    stop_reason  TEXT,
    resumed_from INTEGER REFERENCES runs(run_id)
);
CREATE TABLE IF NOT EXISTS image_areas (
    area_id      INTEGER PRIMARY KEY,
    run_id       INTEGER NOT NULL REFERENCES runs(run_id),
    seq          INTEGER NOT NULL,       -- position in the tour
    node         TEXT NOT NULL,          -- topological node of the image area
    row_name     TEXT,
    offset_mm    REAL,                   -- base offset along the row
    started_s    REAL NOT NULL,
    ended_s      REAL,
    sunlight     REAL,
    detections   INTEGER,
    status       TEXT NOT NULL CHECK (status IN ('started', 'done', 'aborted')),
    UNIQUE (run_id, seq)
);
{pick_attempts}CREATE TABLE IF NOT EXISTS punnets (
    punnet_id     INTEGER PRIMARY KEY,
    run_id        INTEGER NOT NULL REFERENCES runs(run_id),
    arm           INTEGER NOT NULL CHECK (arm IN (1, 2)),
    attached_s    REAL NOT NULL,
    released_s    REAL,
    berries       INTEGER NOT NULL DEFAULT 0,
    fill_fraction REAL NOT NULL DEFAULT 0,
    status        TEXT NOT NULL CHECK (status IN ('attached', 'full', 'released'))
);
CREATE TABLE IF NOT EXISTS events (
    event_id INTEGER PRIMARY KEY,
    run_id   INTEGER REFERENCES runs(run_id),
    time_s   REAL NOT NULL,
    level    TEXT NOT NULL,
    source   TEXT NOT NULL,
    message  TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS attempts_by_run ON pick_attempts(run_id);
CREATE INDEX IF NOT EXISTS areas_by_run ON image_areas(run_id);
""".replace("{pick_attempts}", pick_attempts_table())
