"""The yield of the run being harvested, read while the controller writes it (the console's
yield strip).

``LiveYield(db)`` opens the records database read-only on its own connection (the controller's
writes are never waited for or blocked: WAL readers see the last committed state) and
``poll(run_id)`` rebuilds the yield map of that run (with the runs it resumed) only when its rows
changed: ``PRAGMA data_version`` tells, without reading a table, whether any other connection
committed since the last look, and a few counts tell whether the commit touched the run's
attempts, areas or punnets (the event log commits far more often than they change).
Without world truth it lists what the records know: the perceived targets, as ``records yield``
does for the real robot.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Any

from harvestbot.records.yield_map import YieldMap, build_yield

#: A resumed run's chain, newest first (``runs.resumed_from``), in one statement.
_CHAIN_SQL = """
WITH RECURSIVE chain(run_id, resumed_from) AS (
    SELECT run_id, resumed_from FROM runs WHERE run_id = ?
    UNION ALL
    SELECT r.run_id, r.resumed_from FROM runs r JOIN chain c ON r.run_id = c.resumed_from
)
SELECT run_id FROM chain
"""
#: What the yield of some runs depends on, counted (indexed by run).
_FINGERPRINT_SQL = """
SELECT
    (SELECT count(*) FROM pick_attempts WHERE run_id IN ({m})),
    (SELECT count(*) FROM image_areas WHERE run_id IN ({m})),
    (SELECT count(*) FROM image_areas WHERE run_id IN ({m}) AND status != 'started'),
    (SELECT count(*) FROM punnets WHERE run_id IN ({m}) AND status != 'attached')
"""


class ReadOnlyRecords:
    """A read-only connection to a records database (``query`` as ``HarvestStore.query``)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: no records database")
        uri = self.path.resolve().as_uri() + "?mode=ro"
        self._db = sqlite3.connect(uri, uri=True, check_same_thread=False)
        self._db.row_factory = sqlite3.Row

    def query(self, sql: str, params: tuple[Any, ...] = ()) -> list[sqlite3.Row]:
        """Rows of one read-only statement."""
        return list(self._db.execute(sql, params).fetchall())

    def data_version(self) -> int:
        """Changes whenever another connection committed since this one last asked."""
        return int(self._db.execute("PRAGMA data_version").fetchone()[0])

    def close(self) -> None:
        """Close the connection."""
        self._db.close()


class LiveYield:
    """The yield map of the current run, rebuilt only when the run's rows changed.

    Use it from one thread (the console's render thread); the database may not exist yet when
    the observer starts (the controller creates it): ``poll`` then returns None until it does.
    """

    def __init__(self, db_path: str | Path) -> None:
        self.db_path = Path(db_path)
        self._records: ReadOnlyRecords | None = None
        self._version: int | None = None
        self._key: tuple[Any, ...] | None = None
        self.builds = 0  # how many times the map was rebuilt (tests, the console's stats)

    def poll(self, run_id: int | None) -> YieldMap | None:
        """The yield map of ``run_id`` and the runs it resumed when it changed since the last
        poll (or the run changed); None when nothing changed, there is no run or no database."""
        if run_id is None:
            return None
        records = self._open()
        if records is None:
            return None
        version = records.data_version()
        if version == self._version and self._key is not None and self._key[0] == run_id:
            return None
        self._version = version
        runs = [int(r["run_id"]) for r in records.query(_CHAIN_SQL, (run_id,))]
        if not runs:
            return None  # the run's row is not committed yet
        marks = ",".join("?" * len(runs))
        counts = records.query(_FINGERPRINT_SQL.format(m=marks), tuple(runs) * 4)[0]
        key = (run_id, tuple(runs), tuple(counts))
        if key == self._key:
            return None
        self._key = key
        self.builds += 1
        return build_yield(records, sorted(runs))

    def _open(self) -> ReadOnlyRecords | None:
        if self._records is None:
            try:
                self._records = ReadOnlyRecords(self.db_path)
            except (FileNotFoundError, sqlite3.Error):
                return None
        return self._records

    def close(self) -> None:
        """Close the database connection (a later poll opens it again)."""
        if self._records is not None:
            self._records.close()
            self._records = None
            self._version = self._key = None
