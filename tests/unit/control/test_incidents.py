"""Incidents: occurrences fold into one open incident, quiet ones end recovered, an outage stays
open until its owner ends it, the run's end closes the faulted device's as not recovered; the
fault watch turns driver counters into incidents and writes them to the records."""

from __future__ import annotations

from harvestbot.control.events import EventLog
from harvestbot.control.fault_watch import FaultWatch, split_reason
from harvestbot.control.incidents import Incident, IncidentLog
from harvestbot.core.clock import VirtualClock
from harvestbot.records.incidents import (
    IncidentRecord,
    format_incidents,
    incident_summary,
    incidents,
    record_incident,
)
from harvestbot.records.store import HarvestStore


def _log():
    clock = VirtualClock()
    events = EventLog(clock)
    closed: list[Incident] = []

    async def sink(inc: Incident) -> None:
        closed.append(inc)

    return clock, events, IncidentLog(clock, events, sink), closed


async def test_occurrences_fold_into_one_incident_that_ends_recovered_when_quiet():
    clock, events, log, closed = _log()
    log.note("gripper1", "firmware_reset", "watchdog")
    await clock.advance(0.5)
    log.note("gripper1", "firmware_reset")
    await log.close_quiet(2.0)
    assert log.is_open("gripper1", "firmware_reset")
    assert "now: firmware reset x2" in log.health_note("gripper1")
    await clock.advance(2.0)
    await log.close_quiet(2.0)
    (inc,) = closed
    assert (inc.count, inc.recovered, inc.started_s, inc.ended_s) == (2, True, 0.0, 2.5)
    levels = [(e.level.value, e.message) for e in events.recent()]
    assert levels[0] == ("warning", "firmware reset: watchdog")
    assert levels[-1][0] == "info" and "recovered" in levels[-1][1]
    assert log.health_note("gripper1") == " (1 incident this run)"


async def test_an_outage_stays_open_until_ended_and_the_run_end_names_the_culprit():
    clock, _events, log, closed = _log()
    log.note("camera", "camera_outage", "no frame", ends_when_quiet=False)
    await clock.advance(10.0)
    await log.close_quiet(2.0)
    assert log.is_open("camera", "camera_outage")  # not quiet-closed while being retried
    log.note("arm2", "late_status_frames")
    log.note("gripper1", "corrupt_frames")
    await log.finish("arm2", "arm2.y: motor blocked")
    by = {i.device: (i.recovered, i.detail) for i in closed}
    assert by == {
        "camera": (False, "still out when the run ended"),
        "arm2": (False, "arm2.y: motor blocked"),
        "gripper1": (True, ""),
    }


async def test_the_watch_turns_counters_into_incidents_once_per_shared_counter():
    clock, _events, log, closed = _log()

    class Source:
        def __init__(self):
            self.n = 0

        def fault_counters(self):
            return {("gripper1", "corrupt_frames"): self.n, ("can", "error_frame_bursts"): self.n}

    a, b = Source(), Source()

    async def no_fault(_d: str, _r: str) -> None:
        raise AssertionError

    watch = FaultWatch({}, None, clock, log, no_fault, [a, b, object()])
    watch._baseline()
    a.n = b.n = 3  # the bus totals are reported by both sources
    await watch.poll_once()
    assert {(i.device, i.kind, i.count) for i in log.open_incidents()} == {
        ("gripper1", "corrupt_frames", 3),
        ("can", "error_frame_bursts", 3),
    }
    await clock.advance(3.0)
    await watch.poll_once()
    assert sorted((i.device, i.recovered) for i in closed) == [("can", True), ("gripper1", True)]


def test_a_status_reason_names_its_axis():
    assert split_reason("y: motor blocked (stall) (EMCY 0x7121)") == (
        "y",
        "motor blocked (stall) (EMCY 0x7121)",
    )
    assert split_reason("no status yet") == (None, "no status yet")


def test_incidents_are_written_read_and_summarised(tmp_path):
    store = HarvestStore(tmp_path / "r.sqlite")
    try:
        assert incidents(store) == [] and format_incidents({}) == "device incidents: none"
        run = store.start_run(robot="r", source="s", arms=2, seed=1)
        record_incident(store, IncidentRecord(run, "gripper1", "firmware_reset", 1.0, 1.5, True, 2))
        record_incident(store, IncidentRecord(run, "arm2", "fault", 9.0, 9.0, False, 1, "y: x"))
        rows = incidents(store, run)
        assert [(r["device"], r["recovered"]) for r in rows] == [("gripper1", 1), ("arm2", 0)]
        summary = incident_summary(store, run)
        assert summary["gripper1 firmware_reset"] == {
            "incidents": 1,
            "count": 2,
            "recovered": 1,
            "seconds": 0.5,
        }
        assert "arm2 fault 1 (0 recovered, 1 times)" in format_incidents(summary)
    finally:
        store.close()
