"""The simulated mobile base: a kinematic Thorvald with four-wheel drive and four-wheel steering.

It implements the ``Platform`` Protocol directly (the fast path) and is also the vehicle inside the
rosbridge emulator. Each control period on the injected Clock it

- turns in place when the heading is off (wheel modules first steer to the turn-in-place angles,
  tangent to the circle through the wheels, at ``steer_rate_deg_s``; then the body yaws at
  ``turn_rate_deg_s``),
- steers all four wheels to the travel direction of the action (0 for forward/reverse/free/dock,
  90 deg for sideways, so switching between forward and sideways costs a 90 deg swing),
- drives straight at the requested speed with ``acceleration_m_s2`` (braking so as to stop on the
  goal), and reports the odometry pose it integrates.

Obstacles are injected as discs in the world frame. One is *ahead* when it lies within
``OBSTACLE_RANGE_M`` in front along the travel direction and within the body's half width plus its
radius sideways. On waypoint-following actions the base brakes and waits until it clears; on
``free`` it detours beside the obstacle (a stand-in for the dynamic-window planner).

Not modelled: wheel slip, odometry drift, localisation error, the steering geometry's effect on
the path while the wheels swing (the body stands still while they steer).
"""

from __future__ import annotations

import asyncio
import itertools
import math
from dataclasses import dataclass

from harvestbot.config.models import PlatformConfig
from harvestbot.core.clock import Clock
from harvestbot.core.errors import DeviceError
from harvestbot.core.types import BasePose
from harvestbot.navigation.kinematics import heading_for, wrap_angle

#: How far ahead the base's scanner stops it for an obstacle (Hokuyo field, stop zone).
OBSTACLE_RANGE_M = 1.0
#: Sideways clearance beyond the body when detouring round an obstacle on a free edge.
DETOUR_CLEARANCE_M = 0.3
#: Heading error above which the base turns in place before driving.
HEADING_TOLERANCE_RAD = math.radians(3.0)
#: Wheel steering angles closer than this to the target count as steered.
STEER_TOLERANCE_RAD = math.radians(0.5)
#: Braking deceleration for an obstacle stop, in multiples of the normal acceleration.
EMERGENCY_DECEL_FACTOR = 3.0
#: The simulated base drives onto the goal to within this (a real one stops within the goal
#: tolerance); it keeps edge times equal to the shared trapezoid model's.
SETTLE_M = 0.001
#: Longest integration step: a stalled loop catches up at most this much at once.
MAX_STEP_S = 0.5
#: Detours on one free edge before the base falls back to waiting (a planner that gives up).
MAX_DETOURS = 5
#: Actions the base knows (EdgeAction values; the Protocol passes strings).
ACTIONS = ("forward", "sideways", "reverse", "free", "dock")


@dataclass(frozen=True, slots=True)
class SimObstacle:
    """A disc that blocks the way (a person, a trolley)."""

    obstacle_id: int
    x_m: float
    y_m: float
    radius_m: float


class SimBase:
    """A kinematic four-wheel-steering base implementing ``harvestbot.devices.Platform``."""

    def __init__(self, config: PlatformConfig, clock: Clock, start: BasePose | None = None) -> None:
        self.config = config
        self.clock = clock
        p = start or BasePose(0.0, 0.0, 0.0)
        self._x, self._y, self._yaw = p.x_m, p.y_m, p.yaw_rad
        self._speed_m_s = 0.0  # along the travel direction (signed: reverse is negative)
        self._yaw_rate = 0.0
        self._travel_rad = 0.0  # travel direction in the base frame (0 forward, pi/2 left)
        self._direction_world = p.yaw_rad  # where the base drives (or last drove) in the world
        # How far ahead an obstacle matters: the scanner range, or less when the goal is nearer.
        self._lookahead_m = OBSTACLE_RANGE_M
        self._wheels_rad = [0.0, 0.0, 0.0, 0.0]  # front-left, front-right, rear-left, rear-right
        self._obstacles: dict[int, SimObstacle] = {}
        self._ids = itertools.count(1)
        self._stop_requested = False
        self._driving = False
        self.odometer_m = 0.0
        self.stops_for_obstacles = 0

    # -- Platform --------------------------------------------------------------------------
    def pose(self) -> BasePose:
        """The odometry pose (world frame, metres)."""
        return BasePose(self._x, self._y, wrap_angle(self._yaw))

    @property
    def obstacle(self) -> bool:
        """True while an obstacle lies ahead of the base in its travel direction."""
        return self._blocking(self._direction_world, self._lookahead_m) is not None

    async def drive_to(self, goal: BasePose, action: str, speed_m_s: float) -> None:
        """Drive straight to ``goal`` with ``action``; see the module docstring."""
        if action not in ACTIONS:
            raise DeviceError("base", f"unknown action {action!r} (expected {', '.join(ACTIONS)})")
        if not 0 < speed_m_s <= 5:
            raise DeviceError("base", f"speed {speed_m_s} m/s out of range (0, 5]")
        if self._driving:
            raise DeviceError("base", "already driving (one drive_to at a time)")
        self._driving = True
        self._stop_requested = False
        try:
            await self._drive(goal, action, speed_m_s)
        finally:
            # Cancellation, a stop or an error: the base halts before anything propagates.
            self._halt()
            self._lookahead_m = OBSTACLE_RANGE_M
            self._driving = False

    async def stop(self) -> None:
        """Halt now; a ``drive_to`` in progress ends with DeviceError."""
        self._stop_requested = True
        self._halt()
        await asyncio.sleep(0)

    # -- test and simulator controls -------------------------------------------------------
    def inject_obstacle(self, x_m: float, y_m: float, radius_m: float = 0.3) -> int:
        """Put an obstacle disc in the world; returns its id."""
        oid = next(self._ids)
        self._obstacles[oid] = SimObstacle(oid, x_m, y_m, radius_m)
        return oid

    def remove_obstacle(self, obstacle_id: int) -> None:
        """Take an injected obstacle away (KeyError if unknown)."""
        del self._obstacles[obstacle_id]

    def clear_obstacles(self) -> None:
        """Remove every obstacle."""
        self._obstacles.clear()

    @property
    def wheel_angles_rad(self) -> tuple[float, float, float, float]:
        """Steering angle of each wheel module (FL, FR, RL, RR) in the base frame."""
        fl, fr, rl, rr = self._wheels_rad
        return fl, fr, rl, rr

    @property
    def speed_m_s(self) -> float:
        """Current signed speed along the travel direction."""
        return self._speed_m_s

    @property
    def moving(self) -> bool:
        """True while the body translates or turns."""
        return self._speed_m_s != 0.0 or self._yaw_rate != 0.0

    def command_velocity(self, vx_m_s: float, vy_m_s: float, wz_rad_s: float) -> None:
        """Set a body velocity directly (the rosbridge emulator's ``cmd_vel``): wheels are put
        at the matching angles at once (a Twist stream steers continuously)."""
        self._yaw_rate = wz_rad_s
        speed = math.hypot(vx_m_s, vy_m_s)
        if speed > 1e-9:
            self._travel_rad = math.atan2(vy_m_s, vx_m_s)
            self._direction_world = self._yaw + self._travel_rad
            self._speed_m_s = speed
            angle = wrap_angle(self._travel_rad)
            if abs(angle) > math.pi / 2:
                angle = wrap_angle(angle + math.pi)
            self._wheels_rad = [angle] * 4
        else:
            self._speed_m_s = 0.0

    def integrate(self, dt_s: float) -> None:
        """Advance the pose by ``dt_s`` at the current body velocity (the emulator's step)."""
        if self.obstacle and self._speed_m_s != 0.0:
            # Bumper-level safety: the emulated base never drives into an obstacle.
            self._speed_m_s = 0.0
        heading = self._yaw + self._travel_rad
        self._direction_world = heading
        step = self._speed_m_s * dt_s
        self._x += step * math.cos(heading)
        self._y += step * math.sin(heading)
        self._yaw = wrap_angle(self._yaw + self._yaw_rate * dt_s)
        self.odometer_m += abs(step)

    # -- internals -------------------------------------------------------------------------
    def _halt(self) -> None:
        self._speed_m_s = 0.0
        self._yaw_rate = 0.0

    def _blocking(self, direction: float, range_m: float) -> SimObstacle | None:
        half_width = self.config.track_m / 2
        ux, uy = math.cos(direction), math.sin(direction)
        for ob in self._obstacles.values():
            dx, dy = ob.x_m - self._x, ob.y_m - self._y
            ahead = dx * ux + dy * uy
            side = abs(-dx * uy + dy * ux)
            if -ob.radius_m <= ahead <= range_m + ob.radius_m and side <= half_width + ob.radius_m:
                return ob
        return None

    def _check_stop(self) -> None:
        if self._stop_requested:
            raise DeviceError("base", "stopped while driving (stop() was called)")

    async def _tick(self) -> float:
        """Sleep one control period; returns the clock time that really passed (a loaded
        machine on a ScaledClock may oversleep), capped at MAX_STEP_S."""
        t0 = self.clock.now()
        await self.clock.sleep(self.config.control_period_s)
        self._check_stop()
        return min(MAX_STEP_S, max(0.0, self.clock.now() - t0))

    async def _steer(self, targets: list[float]) -> None:
        rate = math.radians(self.config.steer_rate_deg_s)
        while True:
            errors = [wrap_angle(t - w) for t, w in zip(targets, self._wheels_rad, strict=True)]
            if all(abs(e) <= STEER_TOLERANCE_RAD for e in errors):
                self._wheels_rad = list(targets)
                return
            dt = await self._tick()
            self._wheels_rad = [
                w + max(-rate * dt, min(rate * dt, e))
                for w, e in zip(self._wheels_rad, errors, strict=True)
            ]

    async def _turn_to(self, heading: float) -> None:
        if abs(wrap_angle(heading - self._yaw)) <= HEADING_TOLERANCE_RAD:
            return
        # Turn in place: each wheel tangent to the circle through the four wheel centres.
        a, b = self.config.wheelbase_m / 2, self.config.track_m / 2
        tangent = math.atan2(a, b)
        await self._steer([-tangent, tangent, tangent, -tangent])
        rate = math.radians(self.config.turn_rate_deg_s)
        while abs(err := wrap_angle(heading - self._yaw)) > 1e-9:
            dt = await self._tick()
            turn = max(-rate * dt, min(rate * dt, err))
            self._yaw_rate = turn / dt if dt > 0 else 0.0
            self._yaw = wrap_angle(self._yaw + turn)
        self._yaw_rate = 0.0

    def _plan(self, goal: BasePose, action: str) -> tuple[float, float]:
        """Heading to hold and travel direction (base frame) for driving to ``goal``."""
        return heading_for(action, self._x, self._y, self._yaw, goal.x_m, goal.y_m)

    async def _drive(self, goal: BasePose, action: str, speed_m_s: float) -> None:
        tolerance = self.config.goal_tolerance_m
        targets = [(goal.x_m, goal.y_m)]
        detours = 0
        while targets:
            tx, ty = targets[0]
            on_detour = len(targets) > 1
            if math.hypot(tx - self._x, ty - self._y) > tolerance:
                if on_detour:
                    # Detour leg: crab beside the obstacle without turning.
                    bearing = math.atan2(ty - self._y, tx - self._x)
                    travel = wrap_angle(bearing - self._yaw)
                else:
                    heading, travel = self._plan(BasePose(tx, ty, 0.0), action)
                    await self._turn_to(heading)
                wheel = wrap_angle(travel if abs(travel) <= math.pi / 2 else travel + math.pi)
                await self._steer([wheel] * 4)
                self._travel_rad = travel
                detour = await self._translate(
                    tx,
                    ty,
                    speed_m_s,
                    reverse=action == "reverse",
                    avoid=action == "free" and detours < MAX_DETOURS,
                    watch=not on_detour,
                )
                if detour is not None:
                    detours += 1
                    targets.insert(0, detour)
                    continue
            targets.pop(0)
        if action in ("free", "dock"):
            await self._turn_to(goal.yaw_rad)

    async def _translate(
        self, tx: float, ty: float, speed_m_s: float, *, reverse: bool, avoid: bool, watch: bool
    ) -> tuple[float, float] | None:
        """Drive straight to (tx, ty). With ``avoid`` an obstacle ahead returns a detour point;
        otherwise the base stops and waits for it. ``watch`` False ignores obstacles (the detour
        leg, which the planner has already cleared)."""
        accel = self.config.acceleration_m_s2
        tolerance = SETTLE_M  # the simulated base can drive onto the goal exactly
        sign = -1.0 if reverse else 1.0
        speed = abs(self._speed_m_s)
        was_blocked = False
        while True:
            dx, dy = tx - self._x, ty - self._y
            remaining = math.hypot(dx, dy)
            if remaining <= tolerance:
                self._speed_m_s = 0.0
                self.odometer_m += remaining
                self._x, self._y = tx, ty  # settle on the goal within tolerance
                return None
            direction = math.atan2(dy, dx)
            self._direction_world = direction
            # An obstacle beyond the goal does not stop the base short of it.
            self._lookahead_m = min(OBSTACLE_RANGE_M, remaining)
            blocker = self._blocking(direction, self._lookahead_m) if watch else None
            if blocker is not None and avoid:
                return self._detour_point(blocker, direction)
            if blocker is not None and not was_blocked:
                self.stops_for_obstacles += 1
            was_blocked = blocker is not None
            dt = await self._tick()
            if blocker is not None:
                # Waypoint following: stop and wait, never go round (paper section 4).
                speed = max(0.0, speed - EMERGENCY_DECEL_FACTOR * accel * dt)
            else:
                brake = math.sqrt(2 * accel * remaining)
                wanted = min(speed_m_s, brake)
                speed = min(wanted, speed + accel * dt) if speed < wanted else wanted
            step = min(speed * dt, remaining)
            self._speed_m_s = sign * speed
            self._x += step * math.cos(direction)
            self._y += step * math.sin(direction)
            self.odometer_m += step

    def _detour_point(self, ob: SimObstacle, direction: float) -> tuple[float, float]:
        offset = ob.radius_m + self.config.track_m / 2 + DETOUR_CLEARANCE_M
        nx_, ny_ = -math.sin(direction), math.cos(direction)
        return ob.x_m + offset * nx_, ob.y_m + offset * ny_
