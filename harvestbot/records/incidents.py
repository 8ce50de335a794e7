"""Device incidents in the harvest records: one row per incident (a fault the robot rode out or
one that stopped the run), written when the incident closes, so a later analysis sees how often
and how long the robot limped (docs/records.md "device_incidents").

The table is created on first use (``CREATE TABLE IF NOT EXISTS``): older databases gain it
without a schema migration, and reading a database without it gives no incidents.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from harvestbot.records.store import HarvestStore

INCIDENTS_SCHEMA = """
CREATE TABLE IF NOT EXISTS device_incidents (
    incident_id  INTEGER PRIMARY KEY,
    run_id       INTEGER NOT NULL REFERENCES runs(run_id),
    device       TEXT NOT NULL,          -- arm1, arm2, gripper1, camera, base, can, station
    kind         TEXT NOT NULL,          -- firmware_reset, port_lost, stale_status, ...
    started_s    REAL NOT NULL,          -- controller clock
    ended_s      REAL NOT NULL,
    recovered    INTEGER NOT NULL CHECK (recovered IN (0, 1)),
    count        INTEGER NOT NULL CHECK (count >= 1),  -- occurrences folded into it
    detail       TEXT NOT NULL DEFAULT ''
)
"""


@dataclass(frozen=True, slots=True)
class IncidentRecord:
    """One closed incident, as written."""

    run_id: int
    device: str
    kind: str
    started_s: float
    ended_s: float
    recovered: bool
    count: int
    detail: str = ""


def record_incident(store: HarvestStore, rec: IncidentRecord) -> int:
    """Write one closed incident (its own committed transaction); returns its id."""
    store.execute(INCIDENTS_SCHEMA)
    return store.execute(
        "INSERT INTO device_incidents(run_id, device, kind, started_s, ended_s, recovered, "
        "count, detail) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
        (
            rec.run_id,
            rec.device,
            rec.kind,
            rec.started_s,
            rec.ended_s,
            int(rec.recovered),
            rec.count,
            rec.detail,
        ),
    )


def _has_table(store: HarvestStore) -> bool:
    rows = store.query(
        "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'device_incidents'"
    )
    return bool(rows)


def incidents(store: HarvestStore, run_id: int | None = None) -> list[dict[str, Any]]:
    """Every incident (of one run), oldest first."""
    if not _has_table(store):
        return []
    where, params = ("WHERE run_id = ?", (run_id,)) if run_id is not None else ("", ())
    rows = store.query(f"SELECT * FROM device_incidents {where} ORDER BY incident_id", params)
    return [dict(r) for r in rows]


def incident_summary(store: HarvestStore, run_id: int | None = None) -> dict[str, Any]:
    """Per device and kind: incidents, occurrences, how many recovered, total seconds."""
    out: dict[str, dict[str, Any]] = {}
    for row in incidents(store, run_id):
        key = f"{row['device']} {row['kind']}"
        s = out.setdefault(key, {"incidents": 0, "count": 0, "recovered": 0, "seconds": 0.0})
        s["incidents"] += 1
        s["count"] += int(row["count"])
        s["recovered"] += int(row["recovered"])
        s["seconds"] = round(s["seconds"] + float(row["ended_s"]) - float(row["started_s"]), 3)
    return out


def format_incidents(summary: dict[str, Any]) -> str:
    """One line for a person: ``device incidents: gripper1 firmware_reset 2 (2 recovered), ...``."""
    if not summary:
        return "device incidents: none"
    parts = [
        f"{key} {s['incidents']} ({s['recovered']} recovered, {s['count']} times)"
        for key, s in summary.items()
    ]
    return "device incidents: " + ", ".join(parts)
