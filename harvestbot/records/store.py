"""Harvest records in SQLite (WAL), one transaction per completed event.

Every method commits before it returns, so a process killed at any moment (``kill -9``) leaves a
database that opens with every completed attempt in it; ``synchronous=FULL`` extends that to a
power cut (the robot runs on a battery). ``AsyncHarvestStore`` runs the same calls on one worker
thread so the event loop never waits on an fsync.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import json
import sqlite3
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from harvestbot.core.clock import Clock, SystemClock
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import ArmId, FailureCause, PickOutcome
from harvestbot.records.schema import SCHEMA, SCHEMA_VERSION, pick_attempts_table

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class AttemptRecord:
    """One pick attempt as it completed."""

    run_id: int
    area_id: int
    arm: ArmId
    target_key: str
    attempt: int
    outcome: PickOutcome
    started_s: float
    ended_s: float
    failure_cause: FailureCause | None = None
    berry_id: str | None = None
    position_mm: tuple[float, float, float] | None = None
    diameter_mm: float | None = None
    detail: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class ResumePoint:
    """Where an interrupted run stopped: the run and the tour positions already harvested."""

    run_id: int
    source: str
    arms: int
    seed: int | None
    done_seqs: frozenset[int]

    @property
    def next_seq(self) -> int:
        """First tour position not yet done (areas are visited in order)."""
        seq = 0
        while seq in self.done_seqs:
            seq += 1
        return seq


def _utc_now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


class HarvestStore:
    """Synchronous access to one records database (use from one thread at a time)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        source = str(self.path)
        if self.path.exists() and not self.path.is_file():
            raise ConfigurationError(
                "not a regular file (expected a SQLite database)", source=source
            )
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
            self._db.row_factory = sqlite3.Row
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.execute("PRAGMA foreign_keys=ON")
            self._db.executescript(SCHEMA)
        except sqlite3.DatabaseError as e:
            raise ConfigurationError(
                f"not a harvest records database: {e}", source=source
            ) from None
        except OSError as e:
            raise ConfigurationError(f"cannot open: {e}", source=source) from None
        version = self._meta("schema_version")
        if version is None:
            self._write(
                "INSERT INTO meta(key, value) VALUES ('schema_version', ?)", (SCHEMA_VERSION,)
            )
        elif int(version) > SCHEMA_VERSION:
            raise ConfigurationError(
                f"records schema version {version} is newer than this harvestbot's "
                f"({SCHEMA_VERSION})",
                source=source,
            )
        elif int(version) == 1:
            self._migrate_1_to_2()

    def _migrate_1_to_2(self) -> None:
        """Version 2 allows the ``interrupted`` outcome: SQLite cannot alter a CHECK constraint,
        so the attempts table is rebuilt, in one transaction, rows and ids kept."""
        self._db.executescript(
            "BEGIN;"
            + pick_attempts_table("pick_attempts_v2")
            + "INSERT INTO pick_attempts_v2 SELECT * FROM pick_attempts;"
            "DROP TABLE pick_attempts;"
            "ALTER TABLE pick_attempts_v2 RENAME TO pick_attempts;"
            "CREATE INDEX IF NOT EXISTS attempts_by_run ON pick_attempts(run_id);"
            "UPDATE meta SET value = '2' WHERE key = 'schema_version';"
            "COMMIT;"
        )

    def close(self) -> None:
        """Close the connection (a checkpoint folds the WAL into the main file)."""
        self._db.close()

    def _meta(self, key: str) -> str | None:
        row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else str(row["value"])

    def _write(self, sql: str, params: tuple[Any, ...]) -> int:
        """Run one statement as its own committed transaction; returns the new row id."""
        cur = self._db.execute(sql, params)
        return int(cur.lastrowid or 0)

    # Runs ---------------------------------------------------------------------------------------

    def start_run(
        self,
        *,
        robot: str,
        source: str,
        arms: int,
        seed: int | None,
        resumed_from: int | None = None,
    ) -> int:
        """Record the start of a run; returns its id."""
        return self._write(
            "INSERT INTO runs(started_utc, robot, source, arms, seed, status, resumed_from) "
            "VALUES (?, ?, ?, ?, ?, 'running', ?)",
            (_utc_now(), robot, source, arms, seed, resumed_from),
        )

    def end_run(self, run_id: int, status: str, reason: str | None = None) -> None:
        """Record how a run ended: completed, stopped (operator/SIGINT) or faulted."""
        self._write(
            "UPDATE runs SET ended_utc = ?, status = ?, stop_reason = ? WHERE run_id = ?",
            (_utc_now(), status, reason, run_id),
        )

    def close_abandoned_runs(self) -> list[int]:
        """Close the runs a killed process left ``running`` (one process owns a database at a
        time, so at the start of a run every other running run is dead): status ``stopped``,
        reason "process killed", their open image areas aborted and the punnets they held
        released. Returns the run ids closed."""
        rows = self._db.execute("SELECT run_id FROM runs WHERE status = 'running'").fetchall()
        closed = [int(r["run_id"]) for r in rows]
        for run_id in closed:
            self._db.executescript("BEGIN;")
            try:
                self._db.execute(
                    "UPDATE image_areas SET status = 'aborted' WHERE run_id = ? AND "
                    "status = 'started'",
                    (run_id,),
                )
                self._db.execute(
                    "UPDATE punnets SET status = 'released' WHERE run_id = ? AND "
                    "status != 'released'",
                    (run_id,),
                )
                self._db.execute(
                    "UPDATE runs SET status = 'stopped', stop_reason = 'process killed' "
                    "WHERE run_id = ?",
                    (run_id,),
                )
                self._db.execute("COMMIT")
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
        return closed

    # Image areas --------------------------------------------------------------------------------

    def start_area(
        self,
        run_id: int,
        seq: int,
        node: str,
        *,
        row: str | None,
        offset_mm: float | None,
        time_s: float,
        sunlight: float | None = None,
    ) -> int:
        """Record arrival at an image area; returns its id."""
        return self._write(
            "INSERT INTO image_areas(run_id, seq, node, row_name, offset_mm, started_s, sunlight,"
            " status) VALUES (?, ?, ?, ?, ?, ?, ?, 'started')",
            (run_id, seq, node, row, offset_mm, time_s, sunlight),
        )

    def end_area(
        self, area_id: int, *, time_s: float, detections: int, status: str = "done"
    ) -> None:
        """Record that an image area is finished (``done``) or was left unfinished (``aborted``)."""
        self._write(
            "UPDATE image_areas SET ended_s = ?, detections = ?, status = ? WHERE area_id = ?",
            (time_s, detections, status, area_id),
        )

    # Attempts and punnets -----------------------------------------------------------------------

    def record_attempt(self, rec: AttemptRecord) -> int:
        """Record one completed pick attempt; returns its id."""
        x, y, z = rec.position_mm if rec.position_mm is not None else (None, None, None)
        return self._write(
            "INSERT INTO pick_attempts(run_id, area_id, arm, target_key, berry_id, attempt,"
            " outcome, failure_cause, x_mm, y_mm, z_mm, diameter_mm, started_s, ended_s,"
            " duration_s, detail)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                rec.run_id,
                rec.area_id,
                int(rec.arm),
                rec.target_key,
                rec.berry_id,
                rec.attempt,
                rec.outcome.value,
                rec.failure_cause.value if rec.failure_cause else None,
                x,
                y,
                z,
                rec.diameter_mm,
                rec.started_s,
                rec.ended_s,
                rec.ended_s - rec.started_s,
                json.dumps(rec.detail, sort_keys=True, default=str),
            ),
        )

    def punnet_attached(self, run_id: int, arm: ArmId, time_s: float) -> int:
        """Record that an arm picked an empty punnet from the station; returns its id."""
        return self._write(
            "INSERT INTO punnets(run_id, arm, attached_s, status) VALUES (?, ?, ?, 'attached')",
            (run_id, int(arm), time_s),
        )

    def punnet_filled(self, punnet_id: int, berries: int, fill_fraction: float) -> None:
        """Update a punnet's berry count and measured fill."""
        status = "full" if fill_fraction >= 1.0 else "attached"
        self._write(
            "UPDATE punnets SET berries = ?, fill_fraction = ?, status = ? WHERE punnet_id = ?",
            (berries, fill_fraction, status, punnet_id),
        )

    def punnet_released(self, punnet_id: int, time_s: float) -> None:
        """Record that a punnet went back to the station."""
        self._write(
            "UPDATE punnets SET released_s = ?, status = 'released' WHERE punnet_id = ?",
            (time_s, punnet_id),
        )

    def log_event(
        self, run_id: int | None, time_s: float, level: str, source: str, message: str
    ) -> None:
        """Append a line to the event log."""
        self._write(
            "INSERT INTO events(run_id, time_s, level, source, message) VALUES (?, ?, ?, ?, ?)",
            (run_id, time_s, level, source, message),
        )

    # Reading ------------------------------------------------------------------------------------

    def resume_point(self) -> ResumePoint | None:
        """The newest run, when it did not complete, with the tour positions it and the runs it
        resumed finished (a completed newest run leaves nothing to resume)."""
        row = self._db.execute(
            "SELECT run_id, source, arms, seed, status FROM runs ORDER BY run_id DESC LIMIT 1"
        ).fetchone()
        if row is None or row["status"] == "completed":
            return None
        chain = self._run_chain(int(row["run_id"]))
        marks = ",".join("?" * len(chain))
        done = self._db.execute(
            f"SELECT seq FROM image_areas WHERE status = 'done' AND run_id IN ({marks})", chain
        ).fetchall()
        return ResumePoint(
            int(row["run_id"]),
            str(row["source"]),
            int(row["arms"]),
            None if row["seed"] is None else int(row["seed"]),
            frozenset(int(r["seq"]) for r in done),
        )

    def cut_berries(self, run_ids: tuple[int, ...]) -> frozenset[str]:
        """Scene berries (simulation truth) these runs cut off their plants: every picked
        target, every target whose cut was verified in a failed attempt, and what the cuts
        swallowed with them (``detail.swallowed``)."""
        marks = ",".join("?" * len(run_ids))
        rows = self._db.execute(
            f"SELECT berry_id, outcome, detail FROM pick_attempts WHERE run_id IN ({marks}) "
            "AND berry_id IS NOT NULL",
            run_ids,
        ).fetchall()
        cut: set[str] = set()
        for r in rows:
            detail = json.loads(r["detail"] or "{}")
            if r["outcome"] == "picked" or detail.get("cut_verified"):
                cut.add(str(r["berry_id"]))
            cut.update(str(b) for b in detail.get("swallowed", ()))
        return frozenset(cut)

    def run_chain(self, run_id: int) -> tuple[int, ...]:
        """A run and every run it resumed, newest first."""
        return self._run_chain(run_id)

    def _run_chain(self, run_id: int) -> tuple[int, ...]:
        """A run and every run it resumed, newest first."""
        chain = [run_id]
        while True:
            row = self._db.execute(
                "SELECT resumed_from FROM runs WHERE run_id = ?", (chain[-1],)
            ).fetchone()
            if row is None or row["resumed_from"] is None:
                return tuple(chain)
            chain.append(int(row["resumed_from"]))

    def query(self, sql: str, params: tuple[Any, ...] = ()) -> list[sqlite3.Row]:
        """Read-only query helper for summaries and tests."""
        return list(self._db.execute(sql, params).fetchall())

    def execute(self, sql: str, params: tuple[Any, ...] = ()) -> int:
        """One write statement of a table another module owns (``records.incidents``), as its
        own committed transaction; returns the new row id."""
        return self._write(sql, params)


class AsyncHarvestStore:
    """The store's calls on one dedicated thread, awaited from the event loop, in call order."""

    def __init__(self, store: HarvestStore, clock: Clock | None = None) -> None:
        self.store = store
        self.clock: Clock = clock or SystemClock()
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="records")

    async def call(self, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        """Run ``fn(*args, **kwargs)`` (a HarvestStore method) on the records thread."""
        loop = asyncio.get_running_loop()
        async with self.clock.busy():  # a virtual clock must not jump during the write
            return await loop.run_in_executor(self._executor, lambda: fn(*args, **kwargs))

    async def close(self) -> None:
        """Finish queued writes, then close the database."""
        await self.call(self.store.close)
        self._executor.shutdown(wait=True)
