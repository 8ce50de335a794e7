"""The navigator: drives the base along routes of the topological map, one edge at a time.

Over the ``Platform`` Protocol it drives each leg with the edge's action at the configured speed
for that action (capped by the edge's own speed). On an in-row (waypoint-following) edge an
obstacle means stop and wait (paper section 4): the drive is halted, the navigator waits for the
obstacle to clear and then drives on to the same goal. Free-navigation edges leave obstacles to the
base's own planner. A leg that takes longer than ``platform.edge_timeout_s`` of driving, or an
obstacle that stays longer than ``platform.obstacle_wait_timeout_s``, ends with DeviceTimeout.
Cancelling ``go_to``/``follow`` halts the base before the cancellation propagates.

Progress goes out as ``state.Event``s (source ``navigator``) to every listener, and as the
``progress`` snapshot.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from enum import StrEnum

from harvestbot.config.models import RobotConfig
from harvestbot.control.events import EventLog
from harvestbot.core.clock import Clock
from harvestbot.core.errors import DeviceError, DeviceTimeout, PlanningError
from harvestbot.devices import Platform
from harvestbot.navigation import EdgeAction, Leg, Route, TopoMap, route
from harvestbot.navigation.tour import Tour, harvest_tour
from harvestbot.state import Event, EventLevel

#: The base counts as standing on a node within this distance (the navigator's start node).
NODE_SNAP_M = 0.5

Listener = Callable[[Event], None]


class NavState(StrEnum):
    """What the navigator is doing."""

    IDLE = "idle"
    DRIVING = "driving"
    WAITING = "waiting"  # stopped for an obstacle on an in-row edge
    ARRIVED = "arrived"
    FAILED = "failed"
    CANCELLED = "cancelled"


@dataclass(frozen=True, slots=True)
class NavProgress:
    """A snapshot of the navigator: last node reached, the leg under way, time waited."""

    state: NavState
    node: str | None
    edge_id: str | None = None
    target: str | None = None
    waited_s: float = 0.0


class Navigator:
    """Executes routes and tour legs over a Platform. One ``go_to``/``follow`` at a time."""

    def __init__(
        self,
        platform: Platform,
        tmap: TopoMap,
        clock: Clock,
        config: RobotConfig,
        *,
        node: str | None = None,
    ) -> None:
        self.platform = platform
        self.map = tmap
        self.clock = clock
        self.config = config
        self._listeners: list[Listener] = []
        self._busy = False
        self._drive: asyncio.Task[None] | None = None
        self._released = asyncio.Event()
        self._released.set()
        start = node if node is not None else self._nearest_node()
        if start is not None and not tmap.has_node(start):
            raise PlanningError(f"map {tmap.name}: no node {start!r} to start from")
        self._progress = NavProgress(NavState.IDLE, start)

    # -- observing -------------------------------------------------------------------------
    @property
    def progress(self) -> NavProgress:
        """The latest progress snapshot."""
        return self._progress

    @property
    def node(self) -> str | None:
        """The last node reached (None when the base started off the map)."""
        return self._progress.node

    def add_listener(self, listener: Listener) -> Callable[[], None]:
        """Call ``listener`` with every Event from now on; returns a function that removes it."""
        self._listeners.append(listener)
        return lambda: self._listeners.remove(listener)

    # -- driving ---------------------------------------------------------------------------
    def hold(self) -> None:
        """Pause: halt the base now (cancelling its drive halts it); a leg in progress is
        driven on after ``release``."""
        self._released.clear()
        if self._drive is not None and not self._drive.done():
            self._drive.cancel()

    def release(self) -> None:
        """Continue after ``hold``."""
        self._released.set()

    def plan(self, goal: str) -> Route:
        """The route from the last node reached to ``goal`` for the configured robot type."""
        if self.node is None:
            raise PlanningError("the base is not at a node of the map; say where it starts")
        return route(self.map, self.node, goal, self.config.platform.robot_type)

    async def go_to(self, goal: str) -> Route:
        """Drive the shortest route to ``goal``; returns the route driven."""
        planned = self.plan(goal)
        await self.follow(planned.legs)
        return planned

    async def follow(self, legs: Sequence[Leg]) -> None:
        """Drive ``legs`` in order (e.g. a tour segment). The first must start where the base is."""
        if self._busy:
            raise DeviceError("base", "the navigator is already driving")
        if legs and self.node is not None and legs[0].source != self.node:
            raise PlanningError(f"legs start at {legs[0].source} but the base is at {self.node}")
        self._busy = True
        try:
            for leg in legs:
                await self._drive_leg(leg)
            self._set(NavState.ARRIVED, edge_id=None, target=None)
            if legs:
                self._emit(EventLevel.INFO, f"arrived at {self.node}", kind="arrived")
        except asyncio.CancelledError:
            await self.platform.stop()
            self._set(NavState.CANCELLED)
            self._emit(EventLevel.WARNING, "cancelled; base halted", kind="cancelled")
            raise
        except Exception as e:
            await self._stop_quietly()
            self._set(NavState.FAILED)
            self._emit(EventLevel.ERROR, f"failed: {e}", kind="failed")
            raise
        finally:
            self._busy = False

    def speed_for(self, leg: Leg) -> float:
        """The speed for ``leg``: the configured speed of its action, capped by the edge's."""
        p = self.config.platform
        by_action = {
            EdgeAction.FORWARD: p.forward_speed_m_s,
            EdgeAction.SIDEWAYS: p.sideways_speed_m_s,
            EdgeAction.REVERSE: p.reverse_speed_m_s,
            EdgeAction.FREE: p.free_speed_m_s,
            EdgeAction.DOCK: p.dock_speed_m_s,
        }
        speed = by_action[leg.action]
        return min(speed, leg.speed_m_s) if leg.speed_m_s is not None else speed

    # -- internals -------------------------------------------------------------------------
    async def _drive_leg(self, leg: Leg) -> None:
        p = self.config.platform
        poll_s = p.control_period_s
        speed = self.speed_for(leg)
        self._set(NavState.DRIVING, edge_id=leg.edge_id, target=leg.target, waited_s=0.0)
        self._emit(
            EventLevel.INFO,
            f"edge {leg.edge_id}: {leg.action.value} to {leg.target} at {speed:.2f} m/s",
            kind="leg_start",
        )
        driving_s = 0.0
        waited_s = 0.0
        while True:
            await self._released.wait()  # held (the run is paused): drive on when released
            task = asyncio.create_task(
                self.platform.drive_to(leg.goal, leg.action.value, speed),
                name=f"navigator.drive.{leg.edge_id}",
            )
            self._drive = task
            blocked = False
            try:
                while not task.done():
                    if leg.action.follows_waypoints and self.platform.obstacle:
                        blocked = True
                        break
                    if driving_s > p.edge_timeout_s:
                        raise DeviceTimeout(
                            "base",
                            f"edge {leg.edge_id} to {leg.target} not driven within "
                            f"{p.edge_timeout_s:g} s (platform.edge_timeout_s)",
                        )
                    t0 = self.clock.now()
                    await self.clock.sleep(poll_s)
                    driving_s += self.clock.now() - t0
            finally:
                if not task.done():
                    task.cancel()  # cancelling drive_to halts the base
                await asyncio.gather(task, return_exceptions=True)
                self._drive = None
            if not self._released.is_set():
                continue  # held mid-leg: the base stands; the leg goes on after release
            if not blocked:
                task.result()  # a drive error propagates
                break
            waited_s += await self._wait_for_clear(leg, waited_s)
        self._set(NavState.DRIVING, node=leg.target, edge_id=None, waited_s=waited_s)
        self._emit(EventLevel.INFO, f"reached {leg.target}", kind="leg_done")

    async def _wait_for_clear(self, leg: Leg, waited_before_s: float) -> float:
        """Stop and wait for the obstacle to clear; returns the time waited."""
        limit_s = self.config.platform.obstacle_wait_timeout_s
        await self.platform.stop()
        self._set(NavState.WAITING, waited_s=waited_before_s)
        self._emit(
            EventLevel.WARNING,
            f"obstacle on edge {leg.edge_id}: stopped, waiting for it to clear",
            kind="obstacle_wait",
        )
        t0 = self.clock.now()
        while self.platform.obstacle:
            if waited_before_s + self.clock.now() - t0 > limit_s:
                raise DeviceTimeout(
                    "base",
                    f"obstacle on edge {leg.edge_id} did not clear within {limit_s:g} s "
                    "(platform.obstacle_wait_timeout_s)",
                )
            await self.clock.sleep(self.config.platform.control_period_s)
        waited = self.clock.now() - t0
        self._set(NavState.DRIVING, waited_s=waited_before_s + waited)
        self._emit(
            EventLevel.INFO,
            f"obstacle on edge {leg.edge_id} cleared after {waited:.1f} s; driving on",
            kind="obstacle_clear",
        )
        return waited

    async def _stop_quietly(self) -> None:
        # The original error is the one to report.
        with contextlib.suppress(DeviceError):
            await self.platform.stop()

    def _nearest_node(self) -> str | None:
        pose = self.platform.pose()
        best: tuple[float, str] | None = None
        for n in self.map.nodes():
            d = math.hypot(n.x_m - pose.x_m, n.y_m - pose.y_m)
            if best is None or d < best[0]:
                best = (d, n.name)
        return best[1] if best is not None and best[0] <= NODE_SNAP_M else None

    def _set(self, state: NavState | None = None, **changes: str | float | None) -> None:
        """Update the snapshot: ``state`` and any of node, edge_id, target, waited_s."""
        if state is not None:
            changes["state"] = state
        self._progress = replace(self._progress, **changes)  # type: ignore[arg-type]

    def _emit(self, level: EventLevel, message: str, *, kind: str) -> None:
        pr = self._progress
        event = Event(
            time_s=self.clock.now(),
            level=level,
            source="navigator",
            message=message,
            data={
                "kind": kind,
                "state": pr.state.value,
                "node": pr.node,
                "edge": pr.edge_id,
                "target": pr.target,
                "waited_s": pr.waited_s,
            },
        )
        for listener in list(self._listeners):
            listener(event)


def farm_tour(
    tmap: TopoMap,
    robot_type: str | None,
    events: EventLog,
    *,
    rows: Sequence[str] | None = None,
) -> Tour:
    """The harvest tour from the map's station over what ``robot_type`` can drive (a farm's
    map used in part), only ``rows`` when given; each row left out is a warning event."""
    tour = harvest_tour(tmap, robot_type, start=tmap.station.name, partial=True, rows=rows)
    for row_id, why in tour.skipped:
        events.warning("tour", f"row {row_id} left out: {why}")
    return tour
