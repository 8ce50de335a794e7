"""What the operator watches, kept up to date by the coordinator: counters, the current area's
targets, cycle times. ``snapshot()`` freezes it together with the devices' latest status.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from harvestbot.control.area import AttemptReport
from harvestbot.control.events import EventLog
from harvestbot.control.picker import ArmWorker
from harvestbot.control.rail_guard import rail_gap_mm
from harvestbot.core.clock import Clock
from harvestbot.core.types import ArmId, BlockName, PickOutcome, Target
from harvestbot.devices import Arm, Platform
from harvestbot.records.summary import tally
from harvestbot.state import (
    ArmView,
    Counters,
    Event,
    Progress,
    RunState,
    Snapshot,
    TargetState,
    TargetView,
    check_transition,
)

#: Cycle times kept for the console's time plot.
CYCLE_HISTORY = 300
#: Wall-clock times kept for the newest events (the snapshot carries 40 of them).
EVENT_WALL_HISTORY = 200


@dataclass
class _TargetRecord:
    target: Target
    arm: ArmId | None = None
    state: TargetState = TargetState.PENDING
    attempts: int = 0


@dataclass
class Tracker:
    """Mutable run state owned by the coordinator's task (observers only get snapshots)."""

    clock: Clock
    events: EventLog
    run_state: RunState = RunState.IDLE
    message: str = ""
    arms_mode: int = 2
    image_areas: int = 0
    punnets_filled: int = 0
    sunlight: float | None = None
    thresholds: dict[str, float] = field(default_factory=dict)
    base_node: str | None = None
    tour_ahead: tuple[str, ...] = ()
    frame_id: int | None = None
    # The tour's image areas in order: (node, row); progress counts along it.
    tour_stops: tuple[tuple[str, str], ...] = ()
    run_started_s: float | None = None
    # This run's attempts as the records hold them: the counters are their ``tally``.
    _rows: list[dict[str, object]] = field(default_factory=list)
    _area: int | None = None
    _tallied: tuple[int, dict[str, Any]] | None = None  # (rows counted, their tally)
    _cycles: deque[tuple[float, int, float]] = field(
        default_factory=lambda: deque(maxlen=CYCLE_HISTORY)
    )
    _targets: dict[str, _TargetRecord] = field(default_factory=dict)
    # id(event) -> time.time() when it was logged (events are kept alive by the log's history).
    _event_wall: dict[int, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.events.add_listener(self._stamp)

    def _stamp(self, event: Event) -> None:
        self._event_wall[id(event)] = time.time()
        if len(self._event_wall) > EVENT_WALL_HISTORY:
            del self._event_wall[next(iter(self._event_wall))]

    def set_state(self, state: RunState, message: str = "") -> None:
        """Change the run state (and say why); the lifecycle's rules are checked."""
        check_transition(self.run_state, state)
        self.run_state = state
        self.message = message

    def new_run(self) -> None:
        """A run begins: its counters start from zero."""
        self._rows.clear()
        self._tallied = None
        self._cycles.clear()
        self._targets = {}
        self.image_areas = 0
        self.punnets_filled = 0
        self._area = None
        self.run_started_s = self.clock.now()

    def area_started(self, seq: int) -> None:
        """The run arrived at the image area at tour position ``seq`` (a records row)."""
        self.image_areas += 1
        self._area = seq

    def new_area(self, targets: dict[str, Target]) -> None:
        """The current image area's targets from its newest frame (drawn by the console)."""
        self._targets = {k: _TargetRecord(t) for k, t in targets.items()}

    def active(self, target_id: str, arm: ArmId) -> None:
        """An arm started on a target."""
        rec = self._targets.get(target_id)
        if rec is not None:
            rec.arm, rec.state = arm, TargetState.ACTIVE

    def report(self, report: AttemptReport) -> None:
        """Count a finished attempt."""
        r = report.result
        self._rows.append(
            {
                "area": self._area,
                "target_key": r.target_id,
                "arm": int(r.arm),
                "attempt": r.attempt,
                "outcome": report.outcome.value,
                "failure_cause": report.cause.value if report.cause else None,
                "duration_s": r.duration_s,
                "cut_verified": r.cut_verified,
            }
        )
        rec = self._targets.setdefault(r.target_id, _TargetRecord(report.target))
        rec.arm, rec.attempts = r.arm, max(rec.attempts, r.attempt)
        rec.target = report.target
        if report.outcome is PickOutcome.PICKED:
            rec.state = TargetState.PICKED
            self._cycles.append((self.clock.now(), int(r.arm), r.duration_s))
        elif report.outcome is PickOutcome.SKIPPED:
            rec.state = TargetState.SKIPPED
        elif report.outcome is PickOutcome.INTERRUPTED:
            rec.state = TargetState.PENDING
        else:
            rec.state = TargetState.RETRY if r.attempt < 2 else TargetState.FAILED

    def counters(self) -> Counters:
        """The counters as the console shows them: the same ``tally`` of the same attempts as
        the run's summary and ``records summary``."""
        if self._tallied is None or self._tallied[0] != len(self._rows):
            # Rows are only appended (or cleared for a new run): the count says when to recount,
            # so a snapshot at the status rate does not tally the whole run again.
            self._tallied = (len(self._rows), tally(self._rows))
        t = self._tallied[1]
        return Counters(
            picked=t["picked"],
            targets=t["targets"],
            attempts=t["attempts"],
            first_attempt_rate=_fraction(t["first_attempt_rate"]),
            two_attempt_rate=_fraction(t["two_attempt_rate"]),
            seconds_per_berry=t["seconds_per_berry"],
            punnets_filled=self.punnets_filled,
            sunlight=self.sunlight,
            thresholds=dict(self.thresholds),
            image_areas=self.image_areas,
            interrupted=t["interrupted_attempts"],
        )

    def snapshot(
        self,
        arms: dict[ArmId, Arm],
        workers: dict[ArmId, ArmWorker],
        devices: dict[str, str],
        platform: Platform | None,
        safety_distance_mm: float,
        punnet_fill: dict[ArmId, float],
        run_id: int | None = None,
        resumable: str | None = None,
        done_seqs: frozenset[int] = frozenset(),
        run_areas_done: int = 0,
        resumes_on_reset: bool = False,
    ) -> Snapshot:
        """Freeze the current state for observers. ``done_seqs`` are the tour positions of the
        image areas done (with those of a resumed run), ``run_areas_done`` counts this run's;
        ``resumes_on_reset``: the operator's Reset, not Start, resumes the faulted run."""
        views = []
        for arm_id, arm in sorted(arms.items()):
            s = arm.status()
            w = workers.get(arm_id)
            views.append(
                ArmView(
                    arm=arm_id,
                    position_mm=s.position.as_tuple(),
                    speed_mm_s=s.speed_mm_s,
                    health=s.health.value,
                    fault_reason=s.fault_reason,
                    activity=w.activity if w else "idle",
                    target_key=w.current_target if w else None,
                    punnet_fill=punnet_fill.get(arm_id, 0.0),
                    picked=w.picked if w else 0,
                )
            )
        gap = rail_gap_mm(arms)
        pose = platform.pose() if platform is not None else None
        counters = self.counters()
        events = self.events.recent(40)
        return Snapshot(
            time_s=self.clock.now(),
            run_state=self.run_state,
            message=self.message,
            arms_mode=self.arms_mode,
            arms=tuple(views),
            devices=dict(devices),
            counters=counters,
            targets=tuple(self._target_views(workers)),
            base_pose=(pose.x_m, pose.y_m, pose.yaw_rad) if pose else (0.0, 0.0, 0.0),
            base_node=self.base_node,
            tour_ahead=self.tour_ahead,
            rail_gap_mm=gap,
            rail_violation=gap is not None and gap < safety_distance_mm,
            cycle_times=tuple(self._cycles),
            events=events,
            frame_id=self.frame_id,
            sampled_at_s=time.monotonic(),
            run_id=run_id,
            resumable=resumable,
            resumes_on_reset=resumes_on_reset,
            progress=self.progress(counters, done_seqs, run_areas_done),
            wall_time_s=time.time(),
            event_wall_s=tuple(self._event_wall.get(id(e)) for e in events),
            run_started_s=self.run_started_s,
        )

    def progress(
        self, counters: Counters, done_seqs: frozenset[int], run_areas_done: int
    ) -> Progress:
        """Where the run is on its tour and what is left, extrapolated from this run's areas."""
        stops = self.tour_stops
        areas_done = len(done_seqs)
        rows = list(dict.fromkeys(row for _, row in stops))
        seq = self._area
        here = stops[seq] if seq is not None and 0 <= seq < len(stops) else None
        elapsed = 0.0
        if self.run_started_s is not None:
            elapsed = max(0.0, self.clock.now() - self.run_started_s)
        left = max(len(stops) - areas_done, 0)
        expected = remaining = None
        if run_areas_done > 0:
            per_area = counters.targets / run_areas_done
            # The area in progress has shown its targets already: count what is left after it.
            ahead = left - 1 if self.run_state in _WORKING and here is not None else left
            expected = counters.targets + round(per_area * max(ahead, 0))
            remaining = elapsed / run_areas_done * left
        return Progress(
            row=rows.index(here[1]) + 1 if here is not None else 0,
            rows=len(rows),
            row_name=here[1] if here is not None else None,
            area=seq + 1 if here is not None and seq is not None else 0,
            areas=len(stops),
            areas_done=areas_done,
            done_nodes=tuple(stops[i][0] for i in sorted(done_seqs) if 0 <= i < len(stops)),
            picked=counters.picked,
            attempted=counters.targets,
            expected=expected,
            punnets=self.punnets_filled,
            elapsed_s=elapsed,
            remaining_s=remaining,
        )

    def _target_views(self, workers: dict[ArmId, ArmWorker]) -> list[TargetView]:
        plans = {w.current_target: w.last_plan for w in workers.values() if w.current_target}
        out = []
        for key, rec in self._targets.items():
            t = rec.target
            plan = plans.get(key)
            path = tuple(wp.position.as_tuple() for wp in plan.waypoints) if plan else ()
            out.append(
                TargetView(
                    key=key,
                    arm=rec.arm,
                    position_mm=t.position.as_tuple(),
                    diameter_mm=t.diameter_mm,
                    state=rec.state,
                    attempts=rec.attempts,
                    blocks_top=tuple(b in t.blocks.top_occupied for b in BlockName),
                    blocks_bottom=tuple(b in t.blocks.bottom_occupied for b in BlockName),
                    path_mm=path,
                )
            )
        return out


#: States in which the current image area is still being worked on.
_WORKING = frozenset({RunState.STARTING, RunState.RUNNING, RunState.PAUSED, RunState.WAITING})


def _fraction(percent: float | None) -> float | None:
    """The tally's percentage as the console's fraction 0-1."""
    return None if percent is None else round(percent / 100.0, 3)
