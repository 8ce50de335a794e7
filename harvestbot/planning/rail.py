"""Rail rules for two arms on one x rail (paper section 6.3): workspace limits, the x-occupancy
model of both arms over time, and the primary/secondary decision of the collision lock.

Occupancy: each arm's plan is a sequence of :class:`Span` s, each a time window with the x
interval the gripper (carriage) may occupy in it. A pair of plans is safe when, at every instant
both arms have a span, arm 2's interval starts at least ``safety_distance_mm`` to the right of the
end of arm 1's (which also rules out crossing). Arm 1 is the primary (left), arm 2 the secondary.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

from harvestbot.config.models import ArmConfig
from harvestbot.core.errors import PlanningError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId

#: Gaps are compared with this tolerance (mm) so float round-off never reads as a violation.
GAP_TOLERANCE_MM = 1e-6


@dataclass(frozen=True, slots=True)
class Workspace:
    """Table 1 limits of one arm from config: the box its gripper may reach (arm frame, mm)."""

    arm: ArmId
    x: tuple[float, float]
    y: tuple[float, float]
    z: tuple[float, float]

    @classmethod
    def from_config(cls, arm: ArmConfig) -> Workspace:
        """The limits of a configured arm."""
        return cls(
            arm.id,
            (arm.x.min_mm, arm.x.max_mm),
            (arm.y.min_mm, arm.y.max_mm),
            (arm.z.min_mm, arm.z.max_mm),
        )

    def with_x(self, lo: float, hi: float) -> Workspace:
        """The same workspace with other x limits (e.g. narrowed by a parked neighbour)."""
        return Workspace(self.arm, (lo, hi), self.y, self.z)

    def violation(self, p: Vec3, what: str = "point") -> str | None:
        """Why ``p`` is out of reach, or None when it is inside the limits."""
        for axis, v, (lo, hi) in (("x", p.x, self.x), ("y", p.y, self.y), ("z", p.z, self.z)):
            if not math.isfinite(v):
                return f"{what} {axis} is not a finite number"
            if v < lo - GAP_TOLERANCE_MM or v > hi + GAP_TOLERANCE_MM:
                return (
                    f"{what} {axis} = {v:.1f} mm outside {self.arm.label} {axis} limits "
                    f"[{lo:.0f}, {hi:.0f}]"
                )
        return None

    def require(self, p: Vec3, what: str) -> None:
        """Raise PlanningError when ``p`` is out of reach."""
        why = self.violation(p, what)
        if why is not None:
            raise PlanningError(why)


@dataclass(frozen=True, slots=True)
class Span:
    """An arm's x occupancy [x_lo_mm, x_hi_mm] during [t0_s, t1_s]."""

    t0_s: float
    t1_s: float
    x_lo_mm: float
    x_hi_mm: float
    what: str
    target_id: str | None = None


@dataclass(frozen=True, slots=True)
class Violation:
    """Arm 1 and arm 2 closer than the safety distance during [t0_s, t1_s]."""

    t0_s: float
    t1_s: float
    gap_mm: float
    arm1: Span
    arm2: Span


def check_spans(
    arm1: Sequence[Span], arm2: Sequence[Span], safety_distance_mm: float
) -> list[Violation]:
    """Every pair of time-overlapping spans whose gap (arm 2's low end minus arm 1's high end) is
    below the safety distance. Spans of one arm need not be sorted or contiguous."""
    a = sorted(arm1, key=lambda s: s.t0_s)
    b = sorted(arm2, key=lambda s: s.t0_s)
    out: list[Violation] = []
    j0 = 0
    for s in a:
        while j0 < len(b) and b[j0].t1_s <= s.t0_s:
            j0 += 1
        j = j0
        while j < len(b) and b[j].t0_s < s.t1_s:
            o = b[j]
            lo, hi = max(s.t0_s, o.t0_s), min(s.t1_s, o.t1_s)
            if hi > lo:
                gap = o.x_lo_mm - s.x_hi_mm
                if gap < safety_distance_mm - GAP_TOLERANCE_MM:
                    out.append(Violation(lo, hi, gap, s, o))
            j += 1
    return out


def min_gap_mm(arm1: Sequence[Span], arm2: Sequence[Span]) -> float:
    """The smallest gap between the arms over all overlapping spans (inf when none overlap)."""
    v = check_spans(arm1, arm2, math.inf)
    return min((x.gap_mm for x in v), default=math.inf)


class RailAction(StrEnum):
    """What the collision lock tells an arm before its next move."""

    PROCEED = "proceed"
    WAIT = "wait"
    RETREAT = "retreat"


@dataclass(frozen=True, slots=True)
class ArmRailState:
    """One arm as the collision lock sees it: where it is, where it is going, whether picking.

    ``reserve_mm`` is the half-width reserved around the gripper (push and scan corrections).
    """

    arm: ArmId
    x_mm: float
    target_x_mm: float | None
    picking: bool
    reserve_mm: float = 0.0

    def hull(self) -> tuple[float, float]:
        """The x interval this arm occupies until its current move ends."""
        xs = [self.x_mm] if self.target_x_mm is None else [self.x_mm, self.target_x_mm]
        return min(xs) - self.reserve_mm, max(xs) + self.reserve_mm


@dataclass(frozen=True, slots=True)
class RailDecision:
    """The lock's answer: the action, the x to retreat to (RETREAT only) and why.

    ``standing_still``: the arm waits at the rail's end without a margin (see :func:`decide`).
    """

    action: RailAction
    safe_x_mm: float | None
    reason: str
    standing_still: bool = False


def _gap(left: tuple[float, float], right: tuple[float, float]) -> float:
    return right[0] - left[1]


def decide(
    me: ArmRailState,
    other: ArmRailState,
    safety_distance_mm: float,
    my_x_limits_mm: tuple[float, float],
) -> RailDecision:
    """The primary/secondary rule of section 6.3 for ``me`` given the ``other`` arm.

    - If my move keeps the safety distance from the other arm's move: proceed.
    - A secondary (arm 2) that is picking is never interrupted: it proceeds.
    - The primary (arm 1) waits when the secondary is picking close to its target, and waits for
      a non-picking secondary to get out of the way (the secondary's own call says retreat).
    - A secondary that is not picking retreats to the nearest safe x (away from the primary),
      or waits there when it is already safe where it stands. Once the secondary's pick ends the
      primary's priority is restored by the same rules.
    """
    if me.arm == other.arm:
        raise PlanningError(f"decide: both states are {me.arm.label}")
    mine, theirs = me.hull(), other.hull()
    left, right = (mine, theirs) if me.arm == ArmId.ARM1 else (theirs, mine)
    gap = _gap(left, right)
    if gap >= safety_distance_mm - GAP_TOLERANCE_MM:
        return RailDecision(RailAction.PROCEED, None, f"gap {gap:.0f} mm >= safety distance")
    if me.arm == ArmId.ARM1:
        if other.picking:
            return RailDecision(RailAction.WAIT, None, "secondary is picking near my target: wait")
        return RailDecision(RailAction.WAIT, None, "secondary must retreat first: wait")
    if me.picking:
        return RailDecision(RailAction.PROCEED, None, "picking is not interrupted")
    # Where I stand (without my planned move) may already be safe: just hold.
    here = (me.x_mm - me.reserve_mm, me.x_mm + me.reserve_mm)
    if _gap(theirs, here) >= safety_distance_mm - GAP_TOLERANCE_MM:
        return RailDecision(RailAction.WAIT, None, "primary has priority: hold at a safe x")
    safe_x = theirs[1] + safety_distance_mm + me.reserve_mm
    limit = my_x_limits_mm[1]
    if safe_x > limit + GAP_TOLERANCE_MM:
        # The margin is for a moving gripper's corrections; an arm waiting at the rail's end
        # stands still, so the end will do while the carriages keep the safety distance.
        if theirs[1] + safety_distance_mm > limit + GAP_TOLERANCE_MM:
            raise PlanningError(
                f"{me.arm.label}: no safe x to retreat to (needs "
                f"{theirs[1] + safety_distance_mm:.0f} mm, limit {limit:.0f} mm)"
            )
        if me.x_mm >= limit - GAP_TOLERANCE_MM:
            return RailDecision(
                RailAction.WAIT, None, "primary has priority: hold at the rail's end", True
            )
        safe_x = limit
    return RailDecision(RailAction.RETREAT, safe_x, "primary has priority: retreat to a safe x")


def worst_case_gap_mm(x1_mm: float, reach1_mm: float, x2_mm: float, reach2_mm: float) -> float:
    """The smallest gap the carriages can have now when arm 1 was last seen at ``x1_mm`` and may
    have gone ``reach1_mm`` since (towards arm 2), and arm 2 likewise from ``x2_mm`` (towards
    arm 1): the rail check's envelope of a stale axis. ``reach`` is zero for a fresh value."""
    if reach1_mm < 0 or reach2_mm < 0:
        raise ValueError("reach must be >= 0")
    return (x2_mm - reach2_mm) - (x1_mm + reach1_mm)


def stale_reach_mm(age_s: float, max_speed_mm_s: float) -> float:
    """How far an axis can have travelled along the rail since a sample ``age_s`` old, at
    ``max_speed_mm_s`` (the whole rail when it was never seen)."""
    if math.isinf(age_s):
        return math.inf
    return max(0.0, age_s) * max_speed_mm_s
