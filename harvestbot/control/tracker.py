"""What the operator watches, kept up to date by the coordinator: counters, the current area's
targets, cycle times. ``snapshot()`` freezes it together with the devices' latest status.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field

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
    RunState,
    Snapshot,
    TargetState,
    TargetView,
    check_transition,
)

#: Cycle times kept for the console's time plot.
CYCLE_HISTORY = 300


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
    # This run's attempts as the records hold them: the counters are their ``tally``.
    _rows: list[dict[str, object]] = field(default_factory=list)
    _area: int | None = None
    _cycles: deque[tuple[float, int, float]] = field(
        default_factory=lambda: deque(maxlen=CYCLE_HISTORY)
    )
    _targets: dict[str, _TargetRecord] = field(default_factory=dict)

    def set_state(self, state: RunState, message: str = "") -> None:
        """Change the run state (and say why); the lifecycle's rules are checked."""
        check_transition(self.run_state, state)
        self.run_state = state
        self.message = message

    def new_run(self) -> None:
        """A run begins: its counters start from zero."""
        self._rows.clear()
        self._cycles.clear()
        self._targets = {}
        self.image_areas = 0
        self.punnets_filled = 0
        self._area = None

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
        t = tally(self._rows)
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
    ) -> Snapshot:
        """Freeze the current state for observers."""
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
        return Snapshot(
            time_s=self.clock.now(),
            run_state=self.run_state,
            message=self.message,
            arms_mode=self.arms_mode,
            arms=tuple(views),
            devices=dict(devices),
            counters=self.counters(),
            targets=tuple(self._target_views(workers)),
            base_pose=(pose.x_m, pose.y_m, pose.yaw_rad) if pose else (0.0, 0.0, 0.0),
            base_node=self.base_node,
            tour_ahead=self.tour_ahead,
            rail_gap_mm=gap,
            rail_violation=gap is not None and gap < safety_distance_mm,
            cycle_times=tuple(self._cycles),
            events=self.events.recent(40),
            frame_id=self.frame_id,
            sampled_at_s=time.monotonic(),
            run_id=run_id,
            resumable=resumable,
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


def _fraction(percent: float | None) -> float | None:
    """The tally's percentage as the console's fraction 0-1."""
    return None if percent is None else round(percent / 100.0, 3)
