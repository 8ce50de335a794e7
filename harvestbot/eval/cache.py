"""The results cache: every finished trial in a local SQLite file, keyed by what decides it.

The key is a hash of (configuration hash, trial spec, code version) (:mod:`.fingerprint`): a
trial is a pure function of those three, so a stored result is the result a new run would
produce. An interrupted evaluation or sweep therefore continues where it stopped, and a repeated
one runs nothing. Each result is committed as soon as it arrives (a ``kill -9`` of the client
loses only the trials still running). Changing any source file of the package, the robot
configuration or a setting makes new keys; old rows are simply never asked for again (delete the
file to reclaim the space).
"""

from __future__ import annotations

import hashlib
import json
import os
import sqlite3
import time
from collections.abc import Iterable
from dataclasses import asdict
from pathlib import Path
from types import TracebackType

from harvestbot.core.errors import ConfigurationError
from harvestbot.eval.protocol import TrialSpec
from harvestbot.eval.trial import TrialResult

#: Environment variable naming the cache file (default: the user's cache folder).
CACHE_ENV = "HARVESTBOT_EVAL_CACHE"
#: Bumped when the stored form changes, so old files are not misread.
SCHEMA = 1

_TABLE = """
CREATE TABLE IF NOT EXISTS trial (
    key TEXT PRIMARY KEY,
    config_hash TEXT NOT NULL,
    code_version TEXT NOT NULL,
    spec TEXT NOT NULL,
    result TEXT NOT NULL,
    stored_at REAL NOT NULL
)
"""


def default_cache_path() -> Path:
    """``$HARVESTBOT_EVAL_CACHE``, else ``$XDG_CACHE_HOME/harvestbot/eval-trials.sqlite``
    (``~/.cache`` without XDG_CACHE_HOME)."""
    named = os.environ.get(CACHE_ENV)
    if named:
        return Path(named)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "harvestbot" / "eval-trials.sqlite"


def trial_key(config_hash: str, spec: TrialSpec, code_version: str) -> str:
    """The cache key of one trial (hex SHA-256)."""
    text = json.dumps(
        [SCHEMA, config_hash, asdict(spec), code_version], sort_keys=True, separators=(",", ":")
    )
    return hashlib.sha256(text.encode()).hexdigest()


class ResultCache:
    """Finished trials in one SQLite file (WAL: readers and a writer do not block each other)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(self.path, timeout=30.0)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.execute(_TABLE)
            self._db.commit()
        except (OSError, sqlite3.Error) as e:
            raise ConfigurationError(
                f"cannot open the results cache: {e}", source=str(path), key="--cache"
            ) from None

    def get_many(self, keys: Iterable[str]) -> dict[str, TrialResult]:
        """The stored results of those keys that are in the cache."""
        wanted = list(keys)
        found: dict[str, TrialResult] = {}
        for start in range(0, len(wanted), 500):  # SQLite's limit on bound parameters
            chunk = wanted[start : start + 500]
            marks = ",".join("?" * len(chunk))
            rows = self._db.execute(f"SELECT key, result FROM trial WHERE key IN ({marks})", chunk)
            for key, text in rows:
                found[key] = TrialResult.from_dict(json.loads(text))
        return found

    def put(self, key: str, config_hash: str, code_version: str, result: TrialResult) -> None:
        """Store one finished trial and commit at once."""
        self._db.execute(
            "INSERT OR REPLACE INTO trial VALUES (?, ?, ?, ?, ?, ?)",
            (
                key,
                config_hash,
                code_version,
                json.dumps(asdict(result.spec), sort_keys=True),
                json.dumps(result.as_dict(), separators=(",", ":")),
                time.time(),
            ),
        )
        self._db.commit()

    def __len__(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM trial").fetchone()[0])

    def close(self) -> None:
        """Close the file."""
        self._db.close()

    def __enter__(self) -> ResultCache:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
