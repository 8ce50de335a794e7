"""Harvest records: SQLite in WAL mode, written as each event completes (docs/records.md)."""

from harvestbot.records.store import AsyncHarvestStore, AttemptRecord, HarvestStore, ResumePoint
from harvestbot.records.summary import format_summary, summarise

__all__ = [
    "AsyncHarvestStore",
    "AttemptRecord",
    "HarvestStore",
    "ResumePoint",
    "format_summary",
    "summarise",
]
