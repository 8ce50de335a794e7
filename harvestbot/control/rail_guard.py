"""The rail guard: the shared collision lock of the two arm workers (paper section 6.3).

Before every move an arm worker asks ``request(arm, target_x, picking)``. The guard applies the
planning layer's primary/secondary rule (``planning.rail.decide``) against the other arm's
reservation: it returns once the move may go ahead, after waiting for the other arm or after
telling the caller to retreat first. A reservation is the x interval between where an arm is and
where its current move ends, widened by ``reserve_mm`` for pushes and scanning corrections.

Independently, ``watch`` follows both arms' 40 Hz status and quick-stops both when their carriages
ever come closer than the safety distance: the last line of defence behind the lock (the
collision frame on arm 2 tripping arm 1's end-stop is the mechanical one). A stale status (an
axis whose drive did not report this cycle) is not trusted: that carriage may be anywhere it
could have reached since its last sample at full speed, and the check uses that envelope.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

from harvestbot.core.errors import SafetyError
from harvestbot.core.types import ArmId, ArmStatus, DeviceHealth
from harvestbot.devices import Arm
from harvestbot.planning.rail import (
    ArmRailState,
    RailAction,
    decide,
    stale_reach_mm,
    worst_case_gap_mm,
)

#: Half-width reserved around a gripper for pushes (r = 50 mm) and scanning corrections.
DEFAULT_RESERVE_MM = 75.0
#: The live check trips this much inside the safety distance (status jitter, scanning moves).
LIVE_TOLERANCE_MM = 25.0
#: A stale carriage may have moved at this speed since its last sample when no speed is given:
#: the default ``motion.max_velocity_mm_s`` (the drives' profile velocity never exceeds it).
DEFAULT_MAX_SPEED_MM_S = 600.0

Retreat = Callable[[float], Awaitable[None]]


@dataclass(frozen=True, slots=True)
class _Bounded(ArmRailState):
    """A reservation that ends at the arm's own x limits: the carriage can never be outside
    them (every waypoint is checked against the workspace), so pushes cannot reach beyond."""

    x_limits_mm: tuple[float, float] = (float("-inf"), float("inf"))

    def hull(self) -> tuple[float, float]:
        """The x interval this arm occupies until its current move ends, within its limits."""
        lo, hi = ArmRailState.hull(self)
        return max(lo, self.x_limits_mm[0]), min(hi, self.x_limits_mm[1])


class RailGuard:
    """Keeps the two carriages at least ``safety_distance_mm`` apart."""

    def __init__(
        self,
        safety_distance_mm: float,
        x_limits_mm: dict[ArmId, tuple[float, float]],
        *,
        reserve_mm: float = DEFAULT_RESERVE_MM,
    ) -> None:
        self.safety_distance_mm = safety_distance_mm
        self.reserve_mm = reserve_mm
        self._limits = dict(x_limits_mm)
        self._state: dict[ArmId, ArmRailState] = {}
        self._changed = asyncio.Condition()
        self.waits = 0
        self.retreats = 0

    def _st(
        self,
        arm: ArmId,
        x_mm: float,
        target_x_mm: float | None,
        picking: bool,
        reserve_mm: float | None = None,
    ) -> ArmRailState:
        reserve = self.reserve_mm if reserve_mm is None else reserve_mm
        return _Bounded(arm, x_mm, target_x_mm, picking, reserve, self._limits[arm])

    def place(self, arm: ArmId, x_mm: float) -> None:
        """Tell the guard where an arm stands (at start-up, after homing): standing still at
        home it pushes nothing, so it reserves no margin (else a secondary could never come
        closer than the safety distance plus two margins to an idle primary: a deadlock)."""
        self._state[arm] = self._st(arm, x_mm, None, False, 0.0)

    def _other(self, arm: ArmId) -> ArmRailState | None:
        for other, state in self._state.items():
            if other != arm:
                return state
        return None

    async def request(
        self,
        arm: ArmId,
        x_mm: float,
        target_x_mm: float,
        *,
        picking: bool,
        retreat: Retreat,
        reserve_mm: float | None = None,
    ) -> None:
        """Wait until ``arm`` may move from ``x_mm`` to ``target_x_mm``, then reserve that span.

        ``retreat(safe_x)`` is called (and awaited) when the rule says this arm must first get out
        of the way; the guard then waits for the other arm before trying again.
        """
        while True:
            async with self._changed:
                # Asking to start a move is not yet "picking" (section 6.3: only an arm already
                # in picking status is never interrupted); the reservation then records it.
                asking = self._st(arm, x_mm, target_x_mm, False, reserve_mm)
                granted = self._st(arm, x_mm, target_x_mm, picking, reserve_mm)
                other = self._other(arm)
                if other is None:
                    self._state[arm] = granted
                    self._changed.notify_all()
                    return
                decision = decide(asking, other, self.safety_distance_mm, self._limits[arm])
                if decision.action is RailAction.PROCEED:
                    self._state[arm] = granted
                    self._changed.notify_all()
                    return
                if decision.action is RailAction.WAIT:
                    self.waits += 1
                    # A waiting primary keeps its claim visible, so the secondary's next request
                    # is told to make way (priority); a waiting secondary only holds where it
                    # stands, so it never blocks the primary. Wake when the other arm changes.
                    claim = target_x_mm if arm == ArmId.ARM1 else None
                    margin = 0.0 if decision.standing_still else reserve_mm
                    holding = self._st(arm, x_mm, claim, False, margin)
                    # Wake the other arm only for news: two arms waking each other over
                    # unchanged states would spin without the clock ever advancing.
                    if self._state.get(arm) != holding:
                        self._state[arm] = holding
                        self._changed.notify_all()
                    await self._changed.wait()
                    continue
                # Retreating moves away from the other arm, so it needs no permission.
                assert decision.safe_x_mm is not None
                self.retreats += 1
                safe_x = decision.safe_x_mm
                self._state[arm] = self._st(arm, x_mm, safe_x, False)
                self._changed.notify_all()
            await retreat(safe_x)
            x_mm = safe_x
            await self.arrived(arm, x_mm)

    async def move_away(self, arm: ArmId, x_mm: float, target_x_mm: float) -> None:
        """Reserve a move towards this arm's own end of the rail (parking, retreating): it only
        widens the gap, so it needs no permission."""
        toward_own_end = target_x_mm <= x_mm if arm == ArmId.ARM1 else target_x_mm >= x_mm
        if not toward_own_end:
            raise SafetyError(f"{arm.label}: a move to x = {target_x_mm:.0f} mm is not away")
        async with self._changed:
            self._state[arm] = self._st(arm, x_mm, target_x_mm, False)
            self._changed.notify_all()

    async def arrived(
        self, arm: ArmId, x_mm: float, *, picking: bool = False, reserve_mm: float | None = None
    ) -> None:
        """The arm finished its move and stands at ``x_mm`` (``reserve_mm``: its margin there,
        default the guard's)."""
        async with self._changed:
            self._state[arm] = self._st(arm, x_mm, None, picking, reserve_mm)
            self._changed.notify_all()

    async def parked(self, arm: ArmId, x_mm: float) -> None:
        """The arm stands parked at ``x_mm`` with nothing to do: no margin (see ``place``)."""
        async with self._changed:
            self._state[arm] = self._st(arm, x_mm, None, False, 0.0)
            self._changed.notify_all()

    async def release(self, arm: ArmId, x_mm: float) -> None:
        """The arm has nothing more to do for now (it still occupies ``x_mm``)."""
        await self.arrived(arm, x_mm, picking=False)


def rail_gap_mm(arms: dict[ArmId, Arm]) -> float | None:
    """x distance between the two carriages from their latest status, or None with one arm."""
    if ArmId.ARM1 not in arms or ArmId.ARM2 not in arms:
        return None
    return arms[ArmId.ARM2].status().position.x - arms[ArmId.ARM1].status().position.x


def _reach_mm(status: ArmStatus, now_s: float, max_speed_mm_s: float) -> float:
    """How far towards the other arm a stale carriage can have gone: full speed since its last
    sample, but not past the set-point its drive is executing (profile position stops there;
    a drive that lost us stops on its own heartbeat timeout)."""
    if status.health is not DeviceHealth.STALE:
        return 0.0
    reach = stale_reach_mm(status.axis_age_at(now_s)[0], max_speed_mm_s)
    target = status.x_setpoint_mm
    if target is None:
        return reach
    towards = target - status.position.x if status.arm == ArmId.ARM1 else status.position.x - target
    return min(reach, max(0.0, towards))


def rail_violation(
    arm1: ArmStatus,
    arm2: ArmStatus,
    safety_distance_mm: float,
    *,
    max_speed_mm_s: float = DEFAULT_MAX_SPEED_MM_S,
    tolerance_mm: float = LIVE_TOLERANCE_MM,
) -> str | None:
    """Why these two statuses break the safety distance (None when they do not). Fresh values
    are compared with ``tolerance_mm`` of status jitter; a stale x is replaced by the envelope
    of where it can be now (``worst_case_gap_mm``), which must keep the whole safety distance."""
    now = max(arm1.timestamp_s, arm2.timestamp_s)
    gap = arm2.position.x - arm1.position.x
    if gap < safety_distance_mm - tolerance_mm:
        return f"arms {gap:.0f} mm apart"
    r1 = _reach_mm(arm1, now, max_speed_mm_s)
    r2 = _reach_mm(arm2, now, max_speed_mm_s)
    if r1 == 0.0 and r2 == 0.0:
        return None
    worst = worst_case_gap_mm(arm1.position.x, r1, arm2.position.x, r2)
    if worst >= safety_distance_mm:
        return None
    stale = " and ".join(
        f"{s.arm.label}.x {s.axis_age_at(now)[0] * 1000:.0f} ms old"
        for s, r in ((arm1, r1), (arm2, r2))
        if r > 0
    )
    return f"arms possibly {worst:.0f} mm apart ({stale}, last seen {gap:.0f} mm apart)"


async def watch(
    arms: dict[ArmId, Arm],
    safety_distance_mm: float,
    on_violation: Callable[[float], Awaitable[None]],
    *,
    tolerance_mm: float = LIVE_TOLERANCE_MM,
    max_speed_mm_s: float = DEFAULT_MAX_SPEED_MM_S,
) -> None:
    """Follow arm 1's 40 Hz status; when ``rail_violation`` finds the carriages (or the envelope
    of a stale one) closer than the safety distance, call ``on_violation(gap)`` (which
    quick-stops both arms) and raise SafetyError."""
    if len(arms) < 2:
        await asyncio.Event().wait()  # nothing to guard with one arm; wait to be cancelled
        return
    stream = arms[ArmId.ARM1].subscribe()
    try:
        async for status in stream:
            other = arms[ArmId.ARM2].status()
            why = rail_violation(
                status,
                other,
                safety_distance_mm,
                max_speed_mm_s=max_speed_mm_s,
                tolerance_mm=tolerance_mm,
            )
            if why is not None:
                await on_violation(other.position.x - status.position.x)
                raise SafetyError(
                    f"rail: {why}, closer than the safety distance "
                    f"{safety_distance_mm:.0f} mm: both arms quick-stopped"
                )
    finally:
        close = getattr(stream, "aclose", None)
        if close is not None:
            with contextlib.suppress(Exception):
                await close()
