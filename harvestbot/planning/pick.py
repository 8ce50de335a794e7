"""One whole pick: waypoints and predicted duration (paper Figures 10c and 12b, section 7.2).

Phases, all timed with the shared trapezoid model (:mod:`harvestbot.planning.motion`):
1. approach (fast) from the start S to P, or to O when there is no push;
2. push P -> O or P -> M, offset O -> M (``motion.push_speed_mm_s``);
3. search lift from M at ``search_lift_speed_mm_s`` until the IR sensors see the berry's tip (the
   bottom of the target's box), with the stop overshoot v^2 / 2a above it;
4. return to the first detection point, then the scanning lift through the berry's height at
   ``scan_speed_mm_s`` (until it leaves the sensing range at the top of the box);
5. peduncle compensation: a fast lift by ``peduncle_compensation_mm``;
6. cut (``cut_time_s``) and finger release into the punnet (``fingers_time_s``), no motion;
7. retreat (fast) straight down to the height of O, clear of the cluster; the move to the next
   target starts there.
Punnet swaps are not part of a pick (``punnet_swap_time_s`` is charged by the caller when the
punnet is full).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from harvestbot.config.models import MotionConfig, PlanningConfig
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import Target, Waypoint, WaypointKind
from harvestbot.planning.blocks import size_from_diameter
from harvestbot.planning.motion import fast_move_time
from harvestbot.planning.separation import SeparationPlan, SeparationRule, plan_separation

#: Waypoint kinds during which the scanning control may correct x sideways (rail reservation).
LIFT_KINDS = frozenset(
    {WaypointKind.SEARCH_LIFT, WaypointKind.SCAN, WaypointKind.PEDUNCLE, WaypointKind.RETREAT}
)


@dataclass(frozen=True, slots=True)
class PickPhase:
    """One timed piece of a pick: a move to ``waypoint`` (or a dwell when ``waypoint`` is None)."""

    name: str
    kind: WaypointKind | None
    start: Vec3
    end: Vec3
    duration_s: float


@dataclass(frozen=True, slots=True)
class PickPlan:
    """The planned pick of one target from the start point ``start``.

    The SEARCH_LIFT waypoint is where the IR sensors are predicted to see the berry's tip (plus
    the stop overshoot); a controller lifts slowly until they do, at most to ``search_limit``
    (the top of the target's box), and skips the target when nothing was seen by then.
    """

    target_id: str
    start: Vec3
    separation: SeparationPlan
    waypoints: tuple[Waypoint, ...]
    phases: tuple[PickPhase, ...]
    search_limit: Vec3

    @property
    def duration_s(self) -> float:
        """Predicted time from leaving ``start`` to reaching the retreat point."""
        return sum(p.duration_s for p in self.phases)

    @property
    def approach_s(self) -> float:
        """Time of the first (fast) move from ``start``."""
        return self.phases[0].duration_s

    @property
    def end(self) -> Vec3:
        """Where the gripper is when the pick is over (the retreat point)."""
        return self.waypoints[-1].position


def target_size(target: Target) -> tuple[float, float, float]:
    """The bounding-box size used for a target's blocks (from its diameter)."""
    return size_from_diameter(target.diameter_mm)


def plan_pick(
    target: Target,
    start: Vec3,
    planning: PlanningConfig,
    motion: MotionConfig,
    *,
    size_mm: tuple[float, float, float] | None = None,
    rule: SeparationRule | None = None,
) -> PickPlan:
    """Waypoints and phase times of a whole pick of ``target`` starting at ``start``."""
    size = target_size(target) if size_mm is None else size_mm
    sep = plan_separation(target.blocks, target.position, size, start, planning, motion, rule=rule)
    h = size[2]
    tip_z = target.position.z - h / 2
    top_z = target.position.z + h / 2
    m = sep.m
    accel = motion.acceleration_mm_s2
    v_search = motion.search_lift_speed_mm_s
    overshoot = v_search * v_search / (2 * accel)
    wps = list(sep.waypoints)
    lift_from = m
    wps.append(Waypoint(m.with_z(max(tip_z, m.z) + overshoot), v_search, WaypointKind.SEARCH_LIFT))
    wps.append(Waypoint(m.with_z(max(tip_z, m.z)), v_search, WaypointKind.SCAN))  # back to it
    wps.append(Waypoint(m.with_z(max(top_z, m.z)), motion.scan_speed_mm_s, WaypointKind.SCAN))
    cut_at = m.with_z(max(top_z, m.z) + motion.peduncle_compensation_mm)
    wps.append(Waypoint(cut_at, motion.max_velocity_mm_s, WaypointKind.PEDUNCLE))
    n_before_cut = len(wps)
    wps.append(Waypoint(lift_from, motion.max_velocity_mm_s, WaypointKind.RETREAT))

    phases: list[PickPhase] = []
    here = start
    for i, wp in enumerate(wps):
        if i == n_before_cut:
            dwell = motion.cut_time_s + motion.fingers_time_s
            phases.append(PickPhase("cut", None, here, here, dwell))
        t = fast_move_time(here, wp.position, wp.speed_mm_s, accel)
        phases.append(PickPhase(wp.kind.value, wp.kind, here, wp.position, t))
        here = wp.position
    limit = m.with_z(max(top_z, m.z))
    return PickPlan(target.target_id, start, sep, tuple(wps), tuple(phases), limit)


def pick_duration_s(
    target: Target, start: Vec3, planning: PlanningConfig, motion: MotionConfig
) -> float:
    """Predicted seconds of a whole pick of ``target`` from ``start`` (see :func:`plan_pick`)."""
    return plan_pick(target, start, planning, motion).duration_s


def restart(plan: PickPlan, start: Vec3, motion: MotionConfig) -> PickPlan:
    """The same pick started from ``start``: only the first move changes. Valid when the
    separation does not depend on the start (``plan.separation.depends_on_start`` False);
    otherwise plan again with :func:`plan_pick`."""
    if plan.separation.depends_on_start:
        raise ValueError("this pick's separation depends on its start: plan it again")
    first = plan.phases[0]
    t = fast_move_time(start, first.end, plan.waypoints[0].speed_mm_s, motion.acceleration_mm_s2)
    moved = PickPhase(first.name, first.kind, start, first.end, t)
    sep = replace(plan.separation, start=start)
    return replace(plan, start=start, separation=sep, phases=(moved, *plan.phases[1:]))


def punnet_swap_duration_s(position: Vec3, station: Vec3, motion: MotionConfig) -> float:
    """Predicted seconds to take a full punnet from ``position`` to the punnet station, exchange it
    (``motion.punnet_swap_time_s``: release, verify, pick a new one) and come back."""
    v, a = motion.max_velocity_mm_s, motion.acceleration_mm_s2
    travel = fast_move_time(position, station, v, a) + fast_move_time(station, position, v, a)
    return travel + motion.punnet_swap_time_s
