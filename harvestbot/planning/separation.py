"""Active obstacle separation (paper section 8.1, equations 3-8): the push and the offset.

The gripper goes from its start point S to an intermediate point P beside the bottom blocks at
their height, pushes the bottom obstacles aside from P to the origin O below the target (the push
vector G_push = O - P, eqs 3-6, |G_push| = r), then moves by the offset OM away from the top
obstacles (eqs 7-8, |OM| = R) and lifts to swallow the target from M. When both bottom and top
blocks hold obstacles it goes from P to M directly; with empty bottom blocks there is no push.

Equation (5) as printed sums the axes of the empty opposite pairs, all oriented towards +y; for the
paper's own example (only the front and rear blocks occupied) that yields a push along the
front-rear axis, straight into an obstacle, while the text says the entrance is then left or right,
chosen by the shorter distance from S. ``rule="paper"`` implements the stated intent when A = 0
and j != 0 (docs/separation.md):
- one opposite pair occupied: the entrance axis is perpendicular to that pair's axis;
- two pairs occupied: the entrance axis is the axis of the one empty pair;
- all six occupied: no entrance (C = 0 in eq. 5 too), no push.
Of the two points P on the entrance axis the one closer to S is taken (ties: front, then left).
Equation (8) divides by |K|; when the top vectors cancel (K = 0) the offset is zero.

``rule="improved"`` keeps the paper's push whenever its P lies outside every occupied bottom block;
otherwise (eq. 6 can aim P into an occupied block, e.g. bottom F, LR and RR) it takes the clear
direction of 16 closest to the paper's, and it reaches P from below the bottom blocks instead of
sweeping through them at their height. When the vision sees an obstacle directly under the target
(``ObstacleBlocks.under_occupied``, the under column of
:func:`harvestbot.planning.blocks.under_box`) it pushes with the rim ``planning.under_push_mm``
(default ``UNDER_PUSH_MM``, 5 mm) under the target's tip instead of at O's usual depth
(``planning.approach_clearance_mm``, 60 mm), which passes beneath a berry hanging there: the
fingers' outer wall sweeps that berry aside and holds it off while the mouth rises.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Literal

from harvestbot.config.models import MotionConfig, PlanningConfig
from harvestbot.core.errors import PlanningError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import BlockCounts, BlockName, ObstacleBlocks, Waypoint, WaypointKind
from harvestbot.planning.blocks import (
    BLOCK_UNIT,
    OPPOSITE_PAIRS,
    Box,
    Layer,
    block_boxes,
    check_size,
)

SeparationRule = Literal["paper", "improved"]

#: Vectors shorter than this (unit-vector sums) count as zero: A and K are sums of at most six
#: unit vectors at multiples of 45 degrees, so any non-zero sum is longer than 0.1.
_ZERO = 1e-9
#: Two candidate points P closer in distance to S than this (mm) are a tie.
_TIE_MM = 1e-6
#: Directions the improved rule may enter from: every 22.5 degrees.
_IMPROVED_DIRECTIONS = 16
#: The improved rule passes this far (mm) below the bottom blocks on its way to P.
_BELOW_BLOCKS_MM = 10.0
#: With an obstacle directly under the target the improved rule pushes with the rim this far
#: (mm) under the target's tip unless ``planning.under_push_mm`` says otherwise: above the widest
#: section of a berry hanging there (its centre is 5-23 mm under the tip in the generated scenes),
#: below the target's own tip. `harvestbot`'s E first attempt pooled over seeds 1-8 with 2, 5, 10
#: and 15 mm: 19.4, 22.5, 21.9, 23.1 %.
UNDER_PUSH_MM: float = PlanningConfig.model_fields["under_push_mm"].default


@dataclass(frozen=True, slots=True)
class SeparationPlan:
    """The separation path of one target (arm frame, mm).

    ``g_push`` and ``offset`` are horizontal vectors (z = 0). ``p`` is None when there is no push.
    ``waypoints`` run from (not including) S to the start of the swallow lift (M).
    ``c_printed`` is eq. 5 evaluated as printed, kept for the record; ``entrance`` says in words
    where the push comes from. ``push_under``: the improved rule saw an obstacle under the target
    and set O just under the target's tip.
    """

    rule: SeparationRule
    start: Vec3
    origin: Vec3
    g_push: Vec3
    p: Vec3 | None
    offset: Vec3
    m: Vec3
    waypoints: tuple[Waypoint, ...]
    a: tuple[float, float]
    j: int
    c_printed: tuple[float, float]
    k: tuple[float, float]
    entrance: str
    bottom_occupied: frozenset[BlockName]
    top_occupied: frozenset[BlockName]
    push_under: bool = False

    @property
    def depends_on_start(self) -> bool:
        """True when another start S could give another path: a push chosen by the distance
        from S (A = 0) or by the improved rule (which also passes below S's height)."""
        if self.p is None:
            return False
        return self.rule == "improved" or math.hypot(*self.a) <= _ZERO

    @property
    def tie_broken(self) -> bool:
        """True when two entrances were equally near S and the fixed tie-break chose."""
        return "(tie:" in self.entrance

    @property
    def pushes(self) -> bool:
        """True when the plan pushes bottom obstacles aside."""
        return self.p is not None


@functools.lru_cache(maxsize=4096)
def _occupied(blocks: ObstacleBlocks) -> tuple[frozenset[BlockName], frozenset[BlockName]]:
    """(bottom, top) occupied blocks, memoised: planners ask for the same targets many times."""
    return blocks.bottom_occupied, blocks.top_occupied


def _sum(names: frozenset[BlockName]) -> tuple[float, float]:
    x = sum(BLOCK_UNIT[n][0] for n in names)
    y = sum(BLOCK_UNIT[n][1] for n in names)
    return (x, y)


def _norm(v: tuple[float, float]) -> float:
    return math.hypot(v[0], v[1])


def equation5_as_printed(occupied: frozenset[BlockName]) -> tuple[float, float]:
    """C of eq. (5) exactly as printed (for documentation; see the module docstring)."""
    cx = cy = 0.0
    for a, b in OPPOSITE_PAIRS:
        weight = 2 - (a in occupied) - (b in occupied)
        cx += weight * (BLOCK_UNIT[a][0] - BLOCK_UNIT[b][0])
        cy += weight * (BLOCK_UNIT[a][1] - BLOCK_UNIT[b][1])
    return (cx, cy)


def _pair_axis(pair: tuple[BlockName, BlockName]) -> tuple[float, float]:
    ux, uy = BLOCK_UNIT[pair[0]]
    return (ux, uy)


def entrance_axis(occupied: frozenset[BlockName]) -> tuple[float, float] | None:
    """The unit entrance axis when the bottom vectors cancel (A = 0, j != 0), stated intent of
    eqs. (5)-(6); None when every block is occupied (no entrance) or nothing is."""
    pairs = [p for p in OPPOSITE_PAIRS if p[0] in occupied and p[1] in occupied]
    if len(pairs) == 1:
        ax, ay = _pair_axis(pairs[0])
        return (-ay, ax)  # perpendicular to the one occupied pair
    if len(pairs) == 2:
        (empty,) = [p for p in OPPOSITE_PAIRS if p not in pairs]
        return _pair_axis(empty)
    return None


def _closer_to_start(
    candidates: list[tuple[float, float]], origin: Vec3, start: Vec3, r: float
) -> tuple[tuple[float, float], bool]:
    """Of candidate P directions, the one whose P is closest to S (ties: front, then left), and
    whether that was a tie."""

    def dist(u: tuple[float, float]) -> float:
        return math.hypot(origin.x + r * u[0] - start.x, origin.y + r * u[1] - start.y)

    best = min(dist(u) for u in candidates)
    near = [u for u in candidates if dist(u) <= best + _TIE_MM]
    return min(near, key=lambda u: (u[1], u[0])), len(near) > 1


def _paper_direction(
    bottom: frozenset[BlockName], origin: Vec3, start: Vec3, r: float
) -> tuple[tuple[float, float] | None, str]:
    """Unit direction from O to P by eqs. (3)-(6) (stated intent), and the reason in words."""
    if not bottom:
        return None, "no bottom obstacles: no push"
    a = _sum(bottom)
    na = _norm(a)
    if na > _ZERO:
        return (a[0] / na, a[1] / na), "from the empty side, opposite A (eq. 6, A != 0)"
    axis = entrance_axis(bottom)
    if axis is None:
        return None, "all bottom blocks occupied: no entrance, no push"
    u, tie = _closer_to_start([axis, (-axis[0], -axis[1])], origin, start, r)
    why = "vectors cancel (A = 0): entrance on the axis between the pairs, nearer to S"
    return u, why + (" (tie: front, then left)" if tie else "")


def _inside_occupied(
    x: float, y: float, bottom: frozenset[BlockName], boxes: dict[tuple[Layer, BlockName], Box]
) -> bool:
    return any(boxes[(Layer.BOTTOM, n)].contains_xy(x, y) for n in bottom)


def _improved_direction(
    bottom: frozenset[BlockName],
    paper_u: tuple[float, float] | None,
    paper_why: str,
    origin: Vec3,
    start: Vec3,
    r: float,
    boxes: dict[tuple[Layer, BlockName], Box],
) -> tuple[tuple[float, float] | None, str]:
    if paper_u is None:
        return None, "no clear entrance: no push"

    def clear(u: tuple[float, float]) -> bool:
        return not _inside_occupied(origin.x + r * u[0], origin.y + r * u[1], bottom, boxes)

    if clear(paper_u):
        return paper_u, paper_why + "; P outside every occupied block"
    best: list[tuple[float, float]] = []
    best_score = -2.0
    for i in range(_IMPROVED_DIRECTIONS):
        ang = 2 * math.pi * i / _IMPROVED_DIRECTIONS
        u = (math.cos(ang), math.sin(ang))
        if not clear(u):
            continue
        score = round(u[0] * paper_u[0] + u[1] * paper_u[1], 9)
        if score > best_score + 1e-9:
            best, best_score = [u], score
        elif abs(score - best_score) <= 1e-9:
            best.append(u)
    if not best:
        return None, "no clear entrance: no push"
    u, tie = _closer_to_start(best, origin, start, r)
    return u, "clear entrance nearest the paper's" + (" (tie: front, then left)" if tie else "")


def plan_separation(
    blocks: ObstacleBlocks,
    target: Vec3,
    target_size_mm: tuple[float, float, float],
    start: Vec3,
    planning: PlanningConfig,
    motion: MotionConfig | None = None,
    *,
    rule: SeparationRule | None = None,
) -> SeparationPlan:
    """The push and offset for one target and the gripper path from ``start`` (S) to M.

    ``target`` is the target's centre, ``target_size_mm`` its bounding box (w, d, h) in mm (see
    :func:`harvestbot.planning.blocks.size_from_diameter`). O lies below the target's block by
    ``planning.approach_clearance_mm`` (kept inside the bottom blocks). ``rule`` defaults to
    ``planning.separation_rule``. Raises PlanningError for non-finite points or a bad size.
    """
    rule = planning.separation_rule if rule is None else rule
    if rule not in ("paper", "improved"):
        raise PlanningError(f"separation rule must be 'paper' or 'improved', got {rule!r}")
    motion = MotionConfig() if motion is None else motion
    for name, p in (("target", target), ("start", start)):
        if not all(math.isfinite(v) for v in p.as_tuple()):
            raise PlanningError(f"{name} point must be finite, got {p.as_tuple()}")
    w, d, h = check_size(target_size_mm)
    r, big_r = planning.push_radius_mm, planning.offset_mm
    clearance = min(planning.approach_clearance_mm, 3 * h)
    bottom, top = _occupied(blocks)
    push_under = rule == "improved" and blocks.under_occupied
    if push_under:
        # Something hangs directly under the target: push it aside at its own height. Its
        # visible face lies in the front bottom block, which counts as occupied even when the
        # obstacle is too small to fill it.
        clearance = planning.under_push_mm
        bottom = bottom | {BlockName.F}
    origin = Vec3(target.x, target.y, target.z - h / 2 - clearance)
    u, entrance = _paper_direction(bottom, origin, start, r)
    if rule == "improved":
        boxes = block_boxes(target, (w, d, h))
        u, entrance = _improved_direction(bottom, u, entrance, origin, start, r, boxes)
        if push_under:
            entrance += f"; obstacle under the target: push {clearance:g} mm under its tip"
    if u is None:
        g_push, p_point = Vec3(0.0, 0.0, 0.0), None
    else:
        p_point = Vec3(origin.x + r * u[0], origin.y + r * u[1], origin.z)
        g_push = origin - p_point

    k = _sum(top)
    nk = _norm(k)
    offset = Vec3(big_r * k[0] / nk, big_r * k[1] / nk, 0.0) if nk > _ZERO else Vec3(0, 0, 0)
    m = origin + offset

    fast, push = motion.max_velocity_mm_s, motion.push_speed_mm_s
    wps: list[Waypoint] = []
    if p_point is not None:
        if rule == "improved":
            below_z = min(start.z, target.z - h / 2 - 3 * h - _BELOW_BLOCKS_MM)
            wps.append(Waypoint(p_point.with_z(below_z), fast, WaypointKind.APPROACH))
        wps.append(Waypoint(p_point, fast, WaypointKind.APPROACH))
        if offset.norm() > 0:
            wps.append(Waypoint(m, push, WaypointKind.PUSH))  # P -> M directly
        else:
            wps.append(Waypoint(origin, push, WaypointKind.PUSH))
    else:
        wps.append(Waypoint(origin, fast, WaypointKind.APPROACH))
        if offset.norm() > 0:
            wps.append(Waypoint(m, push, WaypointKind.OFFSET))
    return SeparationPlan(
        rule=rule,
        start=start,
        origin=origin,
        g_push=g_push,
        p=p_point,
        offset=offset,
        m=m,
        waypoints=tuple(wps),
        a=_sum(bottom),
        j=len(bottom),
        c_printed=equation5_as_printed(bottom),
        k=k,
        entrance=entrance,
        bottom_occupied=bottom,
        top_occupied=top,
        push_under=push_under,
    )


def blocks_from_names(
    bottom: frozenset[BlockName] | set[BlockName],
    top: frozenset[BlockName] | set[BlockName],
    threshold: int = 50,
    *,
    under: bool = False,
) -> ObstacleBlocks:
    """ObstacleBlocks with the named blocks occupied (one point above ``threshold``), and the
    under column too when ``under``."""
    return ObstacleBlocks(
        top=BlockCounts.from_names(frozenset(top), threshold + 1),
        bottom=BlockCounts.from_names(frozenset(bottom), threshold + 1),
        threshold=threshold,
        under=threshold + 1 if under else 0,
    )


def parse_block_names(text: str, what: str) -> frozenset[BlockName]:
    """``"LF,LR,R"`` -> block names; PlanningError naming the bad one and the allowed names."""
    names: set[BlockName] = set()
    for part in (s.strip().upper() for s in text.split(",")):
        if not part:
            continue
        try:
            names.add(BlockName(part))
        except ValueError:
            allowed = ", ".join(b.value for b in BlockName)
            raise PlanningError(
                f"{what}: unknown block name {part!r} (expected some of {allowed})"
            ) from None
    return frozenset(names)
