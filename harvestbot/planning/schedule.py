"""Rail-safe timing of two arms' pick sequences: waits and retreats inserted so that the arms keep
the safety distance at every instant (the occupancy model of :mod:`harvestbot.planning.rail`).

Each pick is three spans: the fast move from the previous position (x hull of the move), the
separation (hull of S..M waypoints of the push) and the lift, cut and retreat (M's x plus the
scanning correction on both sides). Between picks an arm idles where it is.

The arms are advanced in order of the time they become free. An arm's next pick starts at the
earliest time its spans are clear of everything the other arm has committed; when the other arm's
idle position blocks it, the other arm's next pick is tried first; when both block each other the
secondary (arm 2) retreats to the nearest safe x, and an arm with nothing left to pick parks out of
the way (section 6.3: the primary keeps priority, the secondary gets out of its way).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from harvestbot.core.errors import PlanningError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId
from harvestbot.planning.motion import fast_move_time
from harvestbot.planning.pick import LIFT_KINDS, PickPlan
from harvestbot.planning.rail import GAP_TOLERANCE_MM, Span


@dataclass(frozen=True, slots=True)
class Task:
    """A pick as the scheduler needs it: where it starts, how long its parts take, its hulls."""

    target_id: str
    first: Vec3  # first waypoint after the start (P or O)
    sep_s: float  # from reaching ``first`` to the start of the lift
    sep_hull: tuple[float, float]
    lift_s: float  # search lift to the retreat point, including the cut
    lift_hull: tuple[float, float]
    end: Vec3
    plan: PickPlan


def task_from_plan(plan: PickPlan, scan_correction_mm: float) -> Task:
    """Split a pick plan into the scheduler's parts."""
    phases = plan.phases[1:]  # phases[0] is the move from the start to the first waypoint
    sep_s = lift_s = 0.0
    sep_xs = [plan.waypoints[0].position.x]
    lift_xs: list[float] = []
    in_lift = False
    for ph in phases:
        if ph.kind in LIFT_KINDS or ph.kind is None:
            in_lift = True
        if in_lift:
            lift_s += ph.duration_s
            lift_xs += [ph.start.x, ph.end.x]
        else:
            sep_s += ph.duration_s
            sep_xs.append(ph.end.x)
    if not lift_xs:
        lift_xs = [plan.end.x]
    c = scan_correction_mm
    return Task(
        plan.target_id,
        plan.waypoints[0].position,
        sep_s,
        (min(sep_xs), max(sep_xs)),
        lift_s,
        (min(lift_xs) - c, max(lift_xs) + c),
        plan.end,
        plan,
    )


@dataclass(frozen=True, slots=True)
class ScheduledPick:
    """A pick placed on the timeline."""

    arm: ArmId
    task: Task
    start_s: float
    lift_start_s: float
    end_s: float


@dataclass(frozen=True, slots=True)
class Schedule:
    """Both arms' spans and picks; ``finish_s`` per arm is when its last pick or park ends."""

    spans: dict[ArmId, tuple[Span, ...]]
    picks: dict[ArmId, tuple[ScheduledPick, ...]]
    finish_s: dict[ArmId, float]
    makespan_s: float
    retreats: int


#: Bound on scheduler steps per pick; more means a bug (a livelock), reported, not looped.
_STEPS_PER_PICK = 8


class _Arm:
    __slots__ = ("arm", "i", "limits", "park_x", "picks", "pos", "queue", "ready", "spans", "t1s")

    def __init__(
        self,
        arm: ArmId,
        start: Vec3,
        queue: Sequence[str],
        limits: tuple[float, float],
        park: float,
    ) -> None:
        self.arm = arm
        self.pos = start
        self.queue = list(queue)
        self.i = 0
        self.ready = 0.0
        self.limits = limits
        self.park_x = park
        self.spans: list[Span] = []
        self.t1s: list[float] = []
        self.picks: list[ScheduledPick] = []

    @property
    def remaining(self) -> bool:
        return self.i < len(self.queue)

    def add(self, span: Span) -> None:
        if span.t1_s > span.t0_s:
            self.spans.append(span)
            self.t1s.append(span.t1_s)


def _pieces(
    task: Task, pos: Vec3, v_max: float, accel: float
) -> list[tuple[float, float, float, float, str]]:
    """The task's spans relative to its start: (dt0, dt1, x_lo, x_hi, what)."""
    tr = fast_move_time(pos, task.first, v_max, accel)
    a, b = tr, tr + task.sep_s
    return [
        (0.0, tr, min(pos.x, task.first.x), max(pos.x, task.first.x), "travel"),
        (a, b, task.sep_hull[0], task.sep_hull[1], "separate"),
        (b, b + task.lift_s, task.lift_hull[0], task.lift_hull[1], "pick"),
    ]


def _clear(me_left: bool, lo: float, hi: float, olo: float, ohi: float, safety: float) -> bool:
    gap = (olo - hi) if me_left else (lo - ohi)
    return gap >= safety - GAP_TOLERANCE_MM


def _earliest(
    me: _Arm, other: _Arm, pieces: list[tuple[float, float, float, float, str]], safety: float
) -> float | None:
    """Earliest start >= me.ready at which every piece is clear of the other arm; None when the
    other arm's idle position (after its last commitment) blocks it for ever."""
    left = me.arm == ArmId.ARM1
    s = me.ready
    tail_t, tail_x = other.ready, other.pos.x
    for _ in range(10_000):
        push_to = -math.inf
        for dt0, dt1, lo, hi, _what in pieces:
            a, b = s + dt0, s + dt1
            if b <= a:
                continue
            if b > tail_t and not _clear(left, lo, hi, tail_x, tail_x, safety):
                return None
            k = bisect.bisect_right(other.t1s, a)
            while k < len(other.spans) and other.spans[k].t0_s < b:
                o = other.spans[k]
                if not _clear(left, lo, hi, o.x_lo_mm, o.x_hi_mm, safety):
                    push_to = max(push_to, o.t1_s - dt0)
                k += 1
        if push_to == -math.inf:
            return s
        s = max(push_to, s + 1e-9)
    raise PlanningError("scheduler: no start time found (internal livelock)")


def _commit(
    me: _Arm, task: Task, s: float, pieces: list[tuple[float, float, float, float, str]]
) -> None:
    if s > me.ready:
        me.add(Span(me.ready, s, me.pos.x, me.pos.x, "wait"))
    for dt0, dt1, lo, hi, what in pieces:
        me.add(Span(s + dt0, s + dt1, lo, hi, what, task.target_id))
    end = s + pieces[-1][1]
    me.picks.append(ScheduledPick(me.arm, task, s, s + pieces[-1][0], end))
    me.ready, me.pos = end, task.end
    me.i += 1


def _retreat(me: _Arm, x: float, v_max: float, accel: float, what: str) -> None:
    x = min(max(x, me.limits[0]), me.limits[1])
    dest = Vec3(x, me.pos.y, me.pos.z)
    t = fast_move_time(me.pos, dest, v_max, accel)
    me.add(Span(me.ready, me.ready + t, min(me.pos.x, x), max(me.pos.x, x), what))
    me.ready += t
    me.pos = dest


def schedule(
    sequences: Mapping[ArmId, Sequence[str]],
    task_for: Callable[[ArmId, str, Vec3], Task],
    starts: dict[ArmId, Vec3],
    x_limits: dict[ArmId, tuple[float, float]],
    park_x: dict[ArmId, float],
    safety_distance_mm: float,
    v_max: float,
    accel: float,
) -> Schedule:
    """Place both arms' picks on a rail-safe timeline (see the module docstring).

    ``task_for(arm, target_id, position)`` gives the task of a pick started at ``position``.
    """
    arms = {a: _Arm(a, starts[a], seq, x_limits[a], park_x[a]) for a, seq in sequences.items()}
    retreats = 0
    total = sum(len(s) for s in sequences.values())
    for _ in range(_STEPS_PER_PICK * (total + 2)):
        todo = sorted((a for a in arms.values() if a.remaining), key=lambda a: (a.ready, a.arm))
        if not todo:
            break
        me = todo[0]
        others = [a for a in arms.values() if a is not me]
        task = task_for(me.arm, me.queue[me.i], me.pos)
        pieces = _pieces(task, me.pos, v_max, accel)
        if not others:
            _commit(me, task, me.ready, pieces)
            continue
        other = others[0]
        s = _earliest(me, other, pieces, safety_distance_mm)
        if s is not None:
            _commit(me, task, s, pieces)
            continue
        if other.remaining:
            o_task = task_for(other.arm, other.queue[other.i], other.pos)
            o_pieces = _pieces(o_task, other.pos, v_max, accel)
            s_o = _earliest(other, me, o_pieces, safety_distance_mm)
            if s_o is not None:
                _commit(other, o_task, s_o, o_pieces)
                continue
        # Both blocked, or the blocker has nothing left: someone gets out of the way.
        if not other.remaining:
            mover, stayer, stay_pieces = other, me, pieces
            what = "park"
        else:
            mover = arms[ArmId.ARM2]
            stayer = arms[ArmId.ARM1]
            what = "retreat"
            if stayer is me:
                stay_pieces = pieces
            else:
                st = task_for(stayer.arm, stayer.queue[stayer.i], stayer.pos)
                stay_pieces = _pieces(st, stayer.pos, v_max, accel)
        lo = min(min(p[2] for p in stay_pieces), stayer.pos.x)
        hi = max(max(p[3] for p in stay_pieces), stayer.pos.x)
        if what == "park":
            x = mover.park_x
        elif mover.arm == ArmId.ARM2:
            x = hi + safety_distance_mm
        else:
            x = lo - safety_distance_mm
        if what == "park" and not _clear(mover.arm == ArmId.ARM1, lo, hi, x, x, safety_distance_mm):
            x = (hi + safety_distance_mm) if mover.arm == ArmId.ARM2 else (lo - safety_distance_mm)
        before = mover.pos.x
        _retreat(mover, x, v_max, accel, what)
        retreats += 1
        if abs(mover.pos.x - before) < GAP_TOLERANCE_MM and what != "park":
            raise PlanningError(
                f"scheduler: {mover.arm.label} cannot get out of the way (x limit reached)"
            )
    else:
        raise PlanningError("scheduler: too many steps (internal livelock)")
    makespan = max((a.ready for a in arms.values()), default=0.0)
    spans: dict[ArmId, tuple[Span, ...]] = {}
    for a in arms.values():
        if makespan > a.ready:
            a.add(Span(a.ready, makespan, a.pos.x, a.pos.x, "idle"))
        spans[a.arm] = tuple(a.spans)
    return Schedule(
        spans,
        {a.arm: tuple(a.picks) for a in arms.values()},
        {a.arm: a.ready for a in arms.values()},
        makespan,
        retreats,
    )
