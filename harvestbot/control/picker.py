"""The arm worker: one arm picking its targets (paper sections 7.2, 8 and 9.2, Figure 15).

A pick: reserve the rail span; open the fingers; follow the separation path (fast approach to P,
push to O or M, offset to M); search lift until the IR sensors see the berry, back to the first
detection point after the overshoot; scanning control through the berry; lift by the peduncle
compensation; close and cut with IR verification; release into the punnet; retreat down to the
height of O. If the sensors never see the berry the arm moves on to its next target.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field
from typing import Any

from harvestbot.config.models import PlanningConfig, RobotConfig
from harvestbot.control.events import EventLog
from harvestbot.control.rail_guard import RailGuard
from harvestbot.control.scanning import scan, search_lift
from harvestbot.core.clock import Clock
from harvestbot.core.errors import DeviceError, PlanningError, ResetNotRestored
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId, FailureCause, PickOutcome, Target, WaypointKind
from harvestbot.devices import Arm, Gripper
from harvestbot.planning.pick import PickPlan, plan_pick, target_size
from harvestbot.planning.rail import Workspace

#: Extra height the search lift may go above the berry's box before giving up (mm): perception
#: may place the berry too low by this much and the gripper still finds it.
SEARCH_MARGIN_MM = 30.0
#: With ``scan_to_target`` the scan may end only above the target's centre minus this fraction
#: of its height (perception places the centre within a few millimetres).
SCAN_END_FRACTION = 0.25


@dataclass(frozen=True, slots=True)
class PickResult:
    """How one attempt went, as the controller observed it."""

    arm: ArmId
    target_id: str
    attempt: int
    outcome: PickOutcome
    cause: FailureCause | None
    started_s: float
    ended_s: float
    end: Vec3
    detected: bool = False
    cut_verified: bool = False
    scan_diameter_mm: float | None = None
    punnet_fill: float | None = None
    phases_s: dict[str, float] = field(default_factory=dict)
    reason: str = ""

    @property
    def duration_s(self) -> float:
        """Manipulation time of this attempt (including the travel from the previous one)."""
        return self.ended_s - self.started_s

    def detail(self) -> dict[str, Any]:
        """JSON-ready detail for the records."""
        return {
            "phases_s": {k: round(v, 3) for k, v in self.phases_s.items()},
            "detected": self.detected,
            "cut_verified": self.cut_verified,
            "scan_diameter_mm": self.scan_diameter_mm,
            "reason": self.reason,
        }


def pick_reserve_mm(
    plan: PickPlan, x_mm: float, target_x_mm: float, planning: PlanningConfig
) -> float:
    """The rail margin a pick from ``x_mm`` needs around [x, target x]: how far its planned path
    reaches outside that interval, plus the scanning control's correction bound. Every move of a
    pick is a straight line between its waypoints and the scan corrects x by at most
    ``planning.scan_correction_mm``, so the gripper never leaves that span."""
    lo, hi = min(x_mm, target_x_mm), max(x_mm, target_x_mm)
    xs = [wp.position.x for wp in plan.waypoints]
    beyond = max(0.0, lo - min(xs), max(xs) - hi)
    return beyond + planning.scan_correction_mm


class ArmWorker:
    """Picks targets with one arm and its gripper, sharing the rail through the guard."""

    def __init__(
        self,
        arm: Arm,
        gripper: Gripper,
        config: RobotConfig,
        guard: RailGuard,
        clock: Clock,
        events: EventLog,
        *,
        separation_rule: str | None = None,
        scan_to_target: bool = False,
        plan_reservations: bool = False,
    ) -> None:
        self.arm = arm
        self.gripper = gripper
        self.config = config
        self.guard = guard
        self.clock = clock
        self.events = events
        self.rule = separation_rule
        self.scan_to_target = scan_to_target
        self.plan_reservations = plan_reservations
        self.arm_id = arm.arm_id
        self.workspace = Workspace.from_config(config.arm(self.arm_id))
        self.activity = "idle"
        self.current_target: str | None = None
        self.picked = 0
        # The last attempt failed because a reset gripper could not be restored: a second such
        # attempt in a row means the gripper is not coming back, and ends the run.
        self._unrestored = False
        self.last_plan: PickPlan | None = None

    @property
    def label(self) -> str:
        """``arm1`` or ``arm2``."""
        return self.arm_id.label

    def plan(self, target: Target, start: Vec3) -> PickPlan:
        """The pick plan of ``target`` from ``start`` (PlanningError if out of reach)."""
        plan = plan_pick(
            target,
            start,
            self.config.planning,
            self.config.motion,
            rule=self.rule,  # type: ignore[arg-type]
        )
        for wp in plan.waypoints:
            self.workspace.require(wp.position, f"{wp.kind.value} waypoint of {target.target_id}")
        return plan

    def reaches(self, target: Target) -> bool:
        """True when every waypoint of a pick of ``target`` from here is inside this arm's
        workspace."""
        try:
            self.plan(target, self.arm.status().position)
        except PlanningError:
            return False
        return True

    async def _move(self, to: Vec3, speed_mm_s: float, activity: str) -> None:
        self.activity = activity
        await self.arm.move_to(to, speed_mm_s)

    async def _retreat(self, safe_x_mm: float) -> None:
        """Get out of the other arm's way: back out of the plants (y = 0), then along the rail."""
        here = self.arm.status().position
        v = self.config.motion.max_velocity_mm_s
        self.events.info(self.label, f"retreating to x = {safe_x_mm:.0f} mm for the other arm")
        await self._move(Vec3(here.x, self.workspace.y[0], here.z), v, "retreat")
        await self._move(Vec3(safe_x_mm, self.workspace.y[0], here.z), v, "retreat")

    async def pick(self, target: Target, attempt: int) -> PickResult:
        """One attempt at ``target``. Raises DeviceError on a device fault (after the caller's
        records are given a result through the exception's ``pick_result`` attribute)."""
        t0 = self.clock.now()
        start = self.arm.status().position
        self.current_target = target.target_id
        phases: dict[str, float] = {}
        try:
            plan = self.plan(target, start)
        except PlanningError as e:
            self.events.warning(self.label, f"{target.target_id}: skipped, {e}")
            self.current_target = None
            return PickResult(
                self.arm_id,
                target.target_id,
                attempt,
                PickOutcome.SKIPPED,
                FailureCause.UNREACHABLE,
                t0,
                t0,
                start,
                reason=str(e),
            )
        self.last_plan = plan
        try:
            result = await self._execute(target, attempt, plan, t0, phases)
            self._unrestored = False
            return result
        except ResetNotRestored as e:
            if self._unrestored:
                self._attach_fault(e, target, attempt, t0, phases)
                raise
            self._unrestored = True
            return await self._reset_not_restored(e, target, attempt, start, t0, phases)
        except DeviceError as e:
            self._attach_fault(e, target, attempt, t0, phases)
            raise
        finally:
            self.current_target = None
            self.activity = "idle"

    def _attach_fault(
        self, e: DeviceError, target: Target, attempt: int, t0: float, phases: dict[str, float]
    ) -> None:
        """Give the caller's records the attempt a device fault ended (``e.pick_result``)."""
        e.pick_result = self._failed(  # type: ignore[attr-defined]
            target,
            attempt,
            FailureCause.DEVICE_FAULT,
            t0,
            self.arm.status().position,
            phases,
            str(e),
        )

    def _failed(
        self,
        target: Target,
        attempt: int,
        cause: FailureCause,
        t0: float,
        end: Vec3,
        phases: dict[str, float],
        reason: str,
    ) -> PickResult:
        """A failed attempt, ending now at ``end``."""
        return PickResult(
            self.arm_id,
            target.target_id,
            attempt,
            PickOutcome.FAILED,
            cause,
            t0,
            self.clock.now(),
            end,
            phases_s=phases,
            reason=reason,
        )

    async def _reset_not_restored(
        self,
        e: ResetNotRestored,
        target: Target,
        attempt: int,
        start: Vec3,
        t0: float,
        phases: dict[str, float],
    ) -> PickResult:
        """The attempt fails, not the run: the gripper's request was not sent, so nothing was
        cut loose. Back out of the plant as a failed attempt does; the next request restores
        the gripper again."""
        self.events.error(self.label, f"{target.target_id}: attempt failed: {e}")
        end = await self._leave(start)
        return self._failed(target, attempt, FailureCause.DEVICE_FAULT, t0, end, phases, str(e))

    async def _execute(
        self, target: Target, attempt: int, plan: PickPlan, t0: float, phases: dict[str, float]
    ) -> PickResult:
        motion = self.config.motion
        here = self.arm.status().position
        await self.guard.request(
            self.arm_id,
            here.x,
            target.position.x,
            picking=True,
            retreat=self._retreat,
            reserve_mm=(
                pick_reserve_mm(plan, here.x, target.position.x, self.config.planning)
                if self.plan_reservations
                else None
            ),
        )
        mark = self.clock.now()
        await self.gripper.set_fingers(True)
        lift_start: Vec3 = here
        for wp in plan.waypoints:
            if wp.kind in (WaypointKind.APPROACH, WaypointKind.PUSH, WaypointKind.OFFSET):
                await self._move(wp.position, wp.speed_mm_s, wp.kind.value)
                lift_start = wp.position
        phases["approach"] = self.clock.now() - mark

        height_mm = target_size(target)[2]
        top = lift_start.with_z(
            min(self.workspace.z[1], target.position.z + height_mm / 2 + SEARCH_MARGIN_MM)
        )
        mark = self.clock.now()
        self.activity = "search"
        found = await search_lift(self.arm, self.gripper, top, motion.search_lift_speed_mm_s)
        phases["search"] = self.clock.now() - mark
        if found.detected_at is None:
            self.events.warning(self.label, f"{target.target_id}: the gripper did not sense it")
            end = await self._leave(lift_start)
            return self._failed(
                target,
                attempt,
                FailureCause.LOCALISATION,
                t0,
                end,
                phases,
                "not sensed by the gripper's IR sensors",
            )

        mark = self.clock.now()
        self.activity = "scan"
        scan_height = height_mm + SEARCH_MARGIN_MM
        min_end_z = None
        if self.scan_to_target:
            # The sensors lose a berry near its calyx, above its centre: losing what they saw
            # below the target's lower half means it was a leaf or a lower neighbour.
            min_end_z = target.position.z - SCAN_END_FRACTION * height_mm
            top_z = target.position.z + height_mm / 2 + SEARCH_MARGIN_MM
            scan_height = max(scan_height, top_z - found.detected_at.z)
        scanned = await scan(
            self.arm,
            self.gripper,
            found.detected_at,
            scan_height,
            motion.scan_speed_mm_s,
            max_offset_mm=self.config.planning.scan_correction_mm,
            max_z_mm=self.workspace.z[1],
            min_end_z_mm=min_end_z,
        )
        phases["scan"] = self.clock.now() - mark

        mark = self.clock.now()
        cut_at = scanned.end.with_z(
            min(self.workspace.z[1], scanned.end.z + motion.peduncle_compensation_mm)
        )
        await self._move(cut_at, motion.max_velocity_mm_s, "peduncle")
        self.activity = "cut"
        await self.gripper.set_fingers(False)
        verified = await self.gripper.cut()
        await self.gripper.set_fingers(True)
        phases["cut"] = self.clock.now() - mark

        end = await self._leave(lift_start)
        fill = (await self.gripper.punnet()).fill_fraction
        if verified:
            self.picked += 1
        outcome = PickOutcome.PICKED if verified else PickOutcome.FAILED
        return PickResult(
            self.arm_id,
            target.target_id,
            attempt,
            outcome,
            None if verified else FailureCause.NOT_CUT,
            t0,
            self.clock.now(),
            end,
            detected=True,
            cut_verified=verified,
            scan_diameter_mm=scanned.max_diameter_mm,
            punnet_fill=fill,
            phases_s=phases,
            reason="" if verified else "the IR sensors still see the berry after the cut",
        )

    async def _leave(self, lift_start: Vec3) -> Vec3:
        """Retreat straight down out of the plant to the height where the lift began."""
        here = self.arm.status().position
        down = here.with_z(lift_start.z)
        await self._move(down, self.config.motion.max_velocity_mm_s, "retreat")
        # Standing still between picks it pushes nothing: no margin (planned reservations).
        await self.guard.arrived(
            self.arm_id, down.x, reserve_mm=0.0 if self.plan_reservations else None
        )
        return down

    async def out_of_view(self) -> None:
        """Back out of the plants and down, in one move, to the lowest height where the arm
        stands along the rail: below the camera's view of the plants. A pick ends below the
        cluster (the retreat), so the move only goes away from it; x is unchanged, so it needs
        no rail permission."""
        here = self.arm.status().position
        v = self.config.motion.max_velocity_mm_s
        await self._move(Vec3(here.x, self.workspace.y[0], self.workspace.z[0]), v, "clear view")
        self.activity = "idle"

    async def park(self) -> None:
        """Move to this arm's park position (always away from the other arm)."""
        cfg = self.config.arm(self.arm_id)
        here = self.arm.status().position
        v = self.config.motion.max_velocity_mm_s
        self.activity = "park"
        await self.guard.move_away(self.arm_id, here.x, cfg.park_x_mm)
        await self._move(Vec3(here.x, self.workspace.y[0], here.z), v, "park")
        await self._move(Vec3(cfg.park_x_mm, self.workspace.y[0], self.workspace.z[0]), v, "park")
        await self.guard.parked(self.arm_id, cfg.park_x_mm)
        self.activity = "idle"


async def run_picks(
    worker: ArmWorker, targets: list[Target], attempt: int, on_result: Any
) -> list[PickResult]:
    """Pick ``targets`` in order; ``on_result(result)`` is awaited after each (records, punnet)."""
    results: list[PickResult] = []
    for target in targets:
        result = await worker.pick(target, attempt)
        results.append(result)
        await on_result(result)
        await asyncio.sleep(0)
    return results
