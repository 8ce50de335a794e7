"""Harvest order for one or two arms on one rail (paper section 6.3, Figure 8).

Targets are grouped into *columns*: berries whose horizontal distance is below the gripper mouth
radius plus the lower berry's radius, so that lifting under the upper one would touch the lower one.
A column is picked bottom to top by one arm; columns are ordered by x.

Methods:
- ``paper``: the view (the rail, 0..rail length) is split equally into a section per arm and each
  section into a left and a right subsection. Both arms pick left to right by default; right to
  left when Q_a1R <= Q_a2R, unless Q_a1L >= Q_a2L (the case the paper says is always safe left to
  right, which therefore wins when both hold).
- ``optimal``: minimises the makespan of both arms under the rail constraint over the x-sorted
  order: arm 1 takes a contiguous run of the x-sorted columns from the left, arm 2 the rest (so the
  section boundary moves to balance the load), each arm sweeps its run left-to-right or
  right-to-left. Every candidate is timed by the rail-safe scheduler (waits and retreats included);
  branch and bound: candidates are tried in order of their wait-free lower bound and the search
  stops when the bound reaches the best makespan found, so the result is exact over that space for
  up to ``planning.exact_order_max_berries`` targets. Above that only boundaries within two columns
  of the balanced split are tried (a fast heuristic).
- ``one_arm``: arm 1 alone (a second configured arm stays parked at its ``park_x_mm``) sweeps the
  columns in the direction that is faster from its start.

Targets an arm cannot reach (Table 1 limits from config, for every waypoint of the pick) are
reported unreachable with the reason instead of raising.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

from harvestbot.config.models import RobotConfig
from harvestbot.core.errors import PlanningError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId, Target
from harvestbot.planning.motion import fast_move_time
from harvestbot.planning.pick import PickPlan, plan_pick, restart
from harvestbot.planning.rail import Span, Violation, Workspace, check_spans
from harvestbot.planning.schedule import Schedule, ScheduledPick, Task, schedule, task_from_plan

OrderMethod = Literal["paper", "optimal", "one_arm"]
Direction = Literal["LR", "RL"]


@dataclass(frozen=True, slots=True)
class Unreachable:
    """A target left out of the plan and why."""

    target_id: str
    reason: str


@dataclass(frozen=True, slots=True)
class ArmPlan:
    """One arm's part: its targets in picking order, the timed picks and its x occupancy."""

    arm: ArmId
    picks: tuple[ScheduledPick, ...]
    spans: tuple[Span, ...]
    finish_s: float
    direction: Direction | None

    @property
    def targets(self) -> tuple[str, ...]:
        """Target ids in picking order."""
        return tuple(p.task.target_id for p in self.picks)

    @property
    def busy_s(self) -> float:
        """Time spent moving and picking (not waiting)."""
        return sum(s.t1_s - s.t0_s for s in self.spans if s.what not in ("wait", "idle"))

    @property
    def wait_s(self) -> float:
        """Time spent waiting for the other arm before its last pick."""
        return sum(s.t1_s - s.t0_s for s in self.spans if s.what == "wait")

    @property
    def pick_plans(self) -> tuple[PickPlan, ...]:
        """The pick plans (waypoints, phases) in order."""
        return tuple(p.task.plan for p in self.picks)


@dataclass(frozen=True, slots=True)
class OrderPlan:
    """The harvest plan of one image area."""

    method: OrderMethod
    arms: tuple[ArmPlan, ...]
    makespan_s: float
    unreachable: tuple[Unreachable, ...]
    boundary_x_mm: float | None
    retreats: int
    safety_distance_mm: float
    candidates_timed: int

    def arm(self, arm_id: ArmId) -> ArmPlan:
        """The plan of one arm (KeyError when it has none)."""
        for a in self.arms:
            if a.arm == arm_id:
                return a
        raise KeyError(arm_id)

    def order(self, arm_id: ArmId) -> tuple[str, ...]:
        """Target ids of one arm in picking order (empty when the arm has no plan)."""
        try:
            return self.arm(arm_id).targets
        except KeyError:
            return ()

    def violations(self) -> list[Violation]:
        """Safety-distance violations between the two arms' spans (always empty for plans made
        here; the check is independent of the scheduler)."""
        if len(self.arms) < 2:
            return []
        return check_spans(
            self.arm(ArmId.ARM1).spans, self.arm(ArmId.ARM2).spans, self.safety_distance_mm
        )


def _columns(targets: Sequence[Target], mouth_radius_mm: float) -> list[list[Target]]:
    """Columns (union of overlapping pairs), each bottom to top, sorted by mean x."""
    n = len(targets)
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            a, b = targets[i], targets[j]
            lower = a if a.position.z <= b.position.z else b
            horiz = math.hypot(a.position.x - b.position.x, a.position.y - b.position.y)
            if horiz < mouth_radius_mm + lower.diameter_mm / 2:
                parent[find(i)] = find(j)
    groups: dict[int, list[Target]] = {}
    for i, t in enumerate(targets):
        groups.setdefault(find(i), []).append(t)
    cols = [sorted(g, key=lambda t: (t.position.z, t.target_id)) for g in groups.values()]
    cols.sort(key=lambda c: (sum(t.position.x for t in c) / len(c), c[0].target_id))
    return cols


def _validate(targets: Sequence[Target]) -> tuple[list[Target], list[Unreachable]]:
    ok: list[Target] = []
    bad: list[Unreachable] = []
    seen: set[str] = set()
    for t in targets:
        if t.target_id in seen:
            raise PlanningError(f"duplicate target id {t.target_id!r}")
        seen.add(t.target_id)
        if not all(math.isfinite(v) for v in t.position.as_tuple()):
            bad.append(Unreachable(t.target_id, "position is not finite"))
        elif not (math.isfinite(t.diameter_mm) and 1.0 <= t.diameter_mm <= 200.0):
            bad.append(Unreachable(t.target_id, f"diameter {t.diameter_mm!r} mm not in 1-200 mm"))
        else:
            ok.append(t)
    return ok, bad


class _Planner:
    """Caches pick plans per (arm, target, side of approach) while candidates are timed."""

    def __init__(
        self,
        config: RobotConfig,
        workspaces: dict[ArmId, Workspace],
        targets: dict[str, Target],
        rule: Literal["paper", "improved"] | None,
    ) -> None:
        self.config = config
        self.ws = workspaces
        self.targets = targets
        self.rule = rule
        self._cache: dict[tuple[str, bool], Task] = {}
        self._exact: dict[tuple[str, float, float, float], Task] = {}

    def exact(self, arm: ArmId, target_id: str, start: Vec3) -> Task:
        """The task planned from exactly ``start`` (memoised: the scheduler asks repeatedly)."""
        key = (target_id, start.x, start.y, start.z)
        task = self._exact.get(key)
        if task is None:
            t = self.targets[target_id]
            side = self.cached(arm, target_id, start)
            if side.plan.separation.depends_on_start:
                plan = plan_pick(t, start, self.config.planning, self.config.motion, rule=self.rule)
            else:
                plan = restart(side.plan, start, self.config.motion)
            task = task_from_plan(plan, self.config.planning.scan_correction_mm)
            self._exact[key] = task
        return task

    def cached(self, arm: ArmId, target_id: str, start: Vec3) -> Task:
        t = self.targets[target_id]
        # The plan depends on the start only through the side P is chosen on (and the approach
        # move, which the scheduler times itself), so one plan per side of approach serves.
        key = (target_id, start.x < t.position.x)
        task = self._cache.get(key)
        if task is None:
            side = -1.0 if key[1] else 1.0
            nominal = Vec3(t.position.x + side * 200.0, t.position.y, t.position.z - 150.0)
            plan = plan_pick(t, nominal, self.config.planning, self.config.motion, rule=self.rule)
            task = task_from_plan(plan, self.config.planning.scan_correction_mm)
            self._cache[key] = task
        return task

    def unreachable_reason(self, arm: ArmId, target_id: str) -> str | None:
        ws = self.ws[arm]
        for from_left in (True, False):
            t = self.targets[target_id]
            start = Vec3(t.position.x + (-1 if from_left else 1), t.position.y, t.position.z)
            task = self.cached(arm, target_id, start)
            for i, wp in enumerate(task.plan.waypoints):
                why = ws.violation(wp.position, f"{wp.kind.value} waypoint {i}")
                if why is not None:
                    return why
            lo, hi = task.lift_hull
            if lo < ws.x[0] or hi > ws.x[1]:
                return (
                    f"scan reserve x [{lo:.0f}, {hi:.0f}] mm leaves {arm.label} x limits "
                    f"[{ws.x[0]:.0f}, {ws.x[1]:.0f}]"
                )
        return None

    def nowait_duration(self, arm: ArmId, seq: Sequence[str], start: Vec3) -> float:
        """Lower bound of an arm's time for ``seq``: its moves and picks without any waiting."""
        m = self.config.motion
        pos, total = start, 0.0
        for tid in seq:
            task = self.cached(arm, tid, pos)
            total += fast_move_time(pos, task.first, m.max_velocity_mm_s, m.acceleration_mm_s2)
            total += task.sep_s + task.lift_s
            pos = task.end
        return total


def _sequence(columns: Sequence[Sequence[Target]], direction: Direction) -> list[str]:
    cols = columns if direction == "LR" else list(reversed(columns))
    return [t.target_id for c in cols for t in c]


def default_starts(config: RobotConfig) -> dict[ArmId, Vec3]:
    """Each arm at its park x, y and z at their home positions."""
    return {a.id: Vec3(a.park_x_mm, a.y.home_mm, a.z.home_mm) for a in config.arms}


def plan_order(
    targets: Sequence[Target],
    arms: int,
    config: RobotConfig,
    method: OrderMethod = "paper",
    starts: dict[ArmId, Vec3] | None = None,
    *,
    rule: Literal["paper", "improved"] | None = None,
    sequences: Mapping[ArmId, Sequence[str]] | None = None,
) -> OrderPlan:
    """The harvest plan of one image area (see the module docstring).

    With ``sequences`` the per-arm orders are given (ids of reachable targets) and only timed on
    the rail-safe scheduler: for comparing orders and for testing the search.

    ``arms`` is 1 or 2 (``method="one_arm"`` implies 1); ``starts`` gives each arm's gripper
    position at the start (default :func:`default_starts`). ``rule`` selects the separation rule
    (default ``config.planning.separation_rule``). Raises PlanningError for impossible requests
    (unknown method, two arms asked of a one-arm config, a start outside its arm's workspace,
    duplicate ids); targets that cannot be picked are returned in ``unreachable``.
    """
    if method not in ("paper", "optimal", "one_arm"):
        raise PlanningError(f"order method must be paper, optimal or one_arm, got {method!r}")
    if arms not in (1, 2):
        raise PlanningError(f"arms must be 1 or 2, got {arms!r}")
    if method == "one_arm":
        arms = 1
    if arms == 2 and len(config.arms) < 2:
        raise PlanningError("two arms requested but the config has one arm")
    safety = config.rail.safety_distance_mm
    workspaces = {a.id: Workspace.from_config(a) for a in config.arms}
    used = [ArmId.ARM1, ArmId.ARM2] if arms == 2 else [config.arms[0].id]
    if arms == 1 and len(config.arms) == 2:
        # The unused arm stays parked; the used one keeps the safety distance from it.
        parked = next(a for a in config.arms if a.id not in used)
        ws = workspaces[used[0]]
        if used[0] == ArmId.ARM1:
            ws = ws.with_x(ws.x[0], min(ws.x[1], parked.park_x_mm - safety))
        else:
            ws = ws.with_x(max(ws.x[0], parked.park_x_mm + safety), ws.x[1])
        workspaces[used[0]] = ws
    if arms == 2:
        # Each arm must be able to get out of the other's way: arm 1 never works closer than the
        # safety distance to arm 2's far end, and the other way round.
        w1, w2 = workspaces[ArmId.ARM1], workspaces[ArmId.ARM2]
        workspaces[ArmId.ARM1] = w1.with_x(w1.x[0], min(w1.x[1], w2.x[1] - safety))
        workspaces[ArmId.ARM2] = w2.with_x(max(w2.x[0], w1.x[0] + safety), w2.x[1])
    starts = {**default_starts(config), **(starts or {})}
    for a in used:
        workspaces[a].require(starts[a], f"start of {a.label}")
    if arms == 2:
        gap = starts[ArmId.ARM2].x - starts[ArmId.ARM1].x
        if gap < safety:
            raise PlanningError(
                f"the arms start {gap:.0f} mm apart in x, closer than the safety distance "
                f"{safety:.0f} mm (or crossed)"
            )

    valid, unreachable = _validate(targets)
    planner = _Planner(config, workspaces, {t.target_id: t for t in valid}, rule)
    reach: dict[str, set[ArmId]] = {}
    reasons: dict[str, list[str]] = {}
    for t in valid:
        reach[t.target_id] = set()
        for a in used:
            why = planner.unreachable_reason(a, t.target_id)
            if why is None:
                reach[t.target_id].add(a)
            else:
                reasons.setdefault(t.target_id, []).append(why)
    pickable = [t for t in valid if reach[t.target_id]]
    unreachable += [
        Unreachable(t.target_id, "; ".join(reasons[t.target_id]))
        for t in valid
        if not reach[t.target_id]
    ]
    mouth_r = config.gripper.mouth_diameter_mm / 2
    columns = _columns(pickable, mouth_r)
    arm_cfg = {a.id: a for a in config.arms}
    x_limits = {a: workspaces[a].x for a in used}
    park = {a: arm_cfg[a].park_x_mm for a in used}
    m = config.motion

    def run(seqs: dict[ArmId, list[str]], exact: bool) -> Schedule:
        return schedule(
            seqs,
            planner.exact if exact else planner.cached,
            {a: starts[a] for a in used},
            x_limits,
            park,
            safety,
            m.max_velocity_mm_s,
            m.acceleration_mm_s2,
        )

    directions: dict[ArmId, Direction] = {}
    boundary: float | None = None
    timed = 0
    col_arms = [set.intersection(*(reach[t.target_id] for t in c)) for c in columns]
    for c, can in zip(columns, col_arms, strict=True):
        if not can:
            unreachable += [
                Unreachable(t.target_id, "its column has berries only different arms reach")
                for t in c
            ]
    columns = [c for c, can in zip(columns, col_arms, strict=True) if can]
    col_arms = [can for can in col_arms if can]
    if sequences is not None:
        seqs = {a: list(sequences.get(a, ())) for a in used}
        given = [tid for seq in seqs.values() for tid in seq]
        known = {t.target_id for c in columns for t in c}
        if len(set(given)) != len(given) or not set(given) <= known:
            raise PlanningError("sequences must name each reachable target at most once")
        for a, seq in seqs.items():
            for tid in seq:
                if a not in reach[tid]:
                    raise PlanningError(f"{a.label} cannot reach target {tid!r}")
    elif arms == 1:
        a = used[0]
        both: tuple[Direction, Direction] = ("LR", "RL")
        seqs_by_dir = {d: _sequence(columns, d) for d in both}
        best_d = min(both, key=lambda d: planner.nowait_duration(a, seqs_by_dir[d], starts[a]))
        directions[a] = best_d
        seqs = {a: seqs_by_dir[best_d]}
    elif method == "paper":
        seqs, directions, boundary, extra = _paper(columns, col_arms, config)
        unreachable += extra
    else:
        seqs, directions, boundary, timed, extra = _optimal(
            columns, col_arms, planner, starts, run, config.planning.exact_order_max_berries
        )
        unreachable += extra
    final = run(seqs, exact=True)
    plans = tuple(
        ArmPlan(a, final.picks[a], final.spans[a], final.finish_s[a], directions.get(a))
        for a in used
    )
    return OrderPlan(
        method=method,
        arms=plans,
        makespan_s=final.makespan_s,
        unreachable=tuple(unreachable),
        boundary_x_mm=boundary,
        retreats=final.retreats,
        safety_distance_mm=safety,
        candidates_timed=timed,
    )


def _paper(
    columns: list[list[Target]], col_arms: list[set[ArmId]], config: RobotConfig
) -> tuple[dict[ArmId, list[str]], dict[ArmId, Direction], float, list[Unreachable]]:
    """Section 6.3: fixed sections and subsections, direction by the subsection counts."""
    length = config.rail.length_mm
    mid, quarter = length / 2, length / 4
    sections: dict[ArmId, list[list[Target]]] = {ArmId.ARM1: [], ArmId.ARM2: []}
    extra: list[Unreachable] = []
    q = {"1L": 0, "1R": 0, "2L": 0, "2R": 0}
    for col, can in zip(columns, col_arms, strict=True):
        x = sum(t.position.x for t in col) / len(col)
        arm = ArmId.ARM1 if x < mid else ArmId.ARM2
        if arm not in can:
            extra += [
                Unreachable(t.target_id, f"in {arm.label}'s section but out of its reach")
                for t in col
            ]
            continue
        sections[arm].append(col)
        sub = "L" if (x < quarter if arm == ArmId.ARM1 else x < mid + quarter) else "R"
        q[f"{int(arm)}{sub}"] += len(col)
    if q["1L"] >= q["2L"]:
        d: Direction = "LR"  # the paper's always-safe case
    elif q["1R"] <= q["2R"]:
        d = "RL"
    else:
        d = "LR"
    seqs = {a: _sequence(cols, d) for a, cols in sections.items()}
    return seqs, {ArmId.ARM1: d, ArmId.ARM2: d}, mid, extra


def _optimal(
    columns: list[list[Target]],
    col_arms: list[set[ArmId]],
    planner: _Planner,
    starts: dict[ArmId, Vec3],
    run: Callable[[dict[ArmId, list[str]], bool], Schedule],
    exact_max: int,
) -> tuple[dict[ArmId, list[str]], dict[ArmId, Direction], float | None, int, list[Unreachable]]:
    """Branch and bound over (boundary, direction of arm 1, direction of arm 2)."""
    n_cols = len(columns)
    n_targets = sum(len(c) for c in columns)
    # Boundary k: arm 1 takes columns[:k]. Feasible when each side can reach its columns.
    ks = [
        k
        for k in range(n_cols + 1)
        if all(ArmId.ARM1 in col_arms[i] for i in range(k))
        and all(ArmId.ARM2 in col_arms[i] for i in range(k, n_cols))
    ]
    extra: list[Unreachable] = []
    if not ks:
        # Only possible when arm 2's reach lies left of arm 1's: a configuration error.
        raise PlanningError("no section boundary lets each arm reach its own columns")
    if n_targets > exact_max:
        counts = [len(c) for c in columns]
        prefix = [sum(counts[:k]) for k in range(n_cols + 1)]
        balanced = min(ks, key=lambda k: abs(2 * prefix[k] - n_targets))
        ks = [k for k in ks if abs(k - balanced) <= 2]
    cands: list[tuple[float, int, Direction, Direction]] = []
    dirs: tuple[Direction, Direction] = ("LR", "RL")
    for k in ks:
        left, right = columns[:k], columns[k:]
        lb1 = {
            d: planner.nowait_duration(ArmId.ARM1, _sequence(left, d), starts[ArmId.ARM1])
            for d in dirs
        }
        lb2 = {
            d: planner.nowait_duration(ArmId.ARM2, _sequence(right, d), starts[ArmId.ARM2])
            for d in dirs
        }
        for d1 in dirs:
            if not left and d1 == "RL":
                continue
            for d2 in dirs:
                if not right and d2 == "RL":
                    continue
                cands.append((max(lb1[d1], lb2[d2]), k, d1, d2))
    cands.sort(key=lambda c: (c[0], c[1], c[2], c[3]))
    best: tuple[float, int, Direction, Direction] | None = None
    timed = 0
    for lb, k, d1, d2 in cands:
        if best is not None and lb >= best[0] - 1e-9:
            break
        seqs = {ArmId.ARM1: _sequence(columns[:k], d1), ArmId.ARM2: _sequence(columns[k:], d2)}
        sched = run(seqs, False)
        timed += 1
        if best is None or sched.makespan_s < best[0] - 1e-9:
            best = (sched.makespan_s, k, d1, d2)
    assert best is not None
    _, k, d1, d2 = best
    seqs = {ArmId.ARM1: _sequence(columns[:k], d1), ArmId.ARM2: _sequence(columns[k:], d2)}
    boundary = _boundary_x(columns, k)
    return seqs, {ArmId.ARM1: d1, ArmId.ARM2: d2}, boundary, timed, extra


def _boundary_x(columns: Sequence[Sequence[Target]], k: int) -> float | None:
    """x half-way between the last column of arm 1 and the first of arm 2 (None at the ends)."""
    if k == 0 or k == len(columns):
        return None
    left = max(t.position.x for t in columns[k - 1])
    right = min(t.position.x for t in columns[k])
    return (left + right) / 2
