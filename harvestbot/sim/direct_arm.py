"""Direct simulated arms and punnet station (no wire) for the fast evaluation path.

Same motion model as the emulated drives (``harvestbot.planning.motion``), same rules as the CAN
arm server (workspace limits, homing required, faults refuse every command but reset, unblock
only for end-stop trips and stalls, the collision frame on arm 2 tripping arm 1's end-stop), and
the same contract tests (tests/contract). Differences, by design: pause and quick stop stop at
once (the drives take <= 20 ms on their quick-stop ramp), and there is no wire to fail.

``async with DirectRobot.start(config, clock, hooks) as robot`` gives ``robot.arms[ArmId]`` and
``robot.station``; one task publishes every arm's status at 40 Hz of clock time.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import AsyncIterator, Callable

from harvestbot.config.models import ArmConfig, AxisConfig, MotionConfig, RobotConfig
from harvestbot.core.clock import Clock
from harvestbot.core.errors import DeviceError, SafetyError
from harvestbot.core.fanout import Fanout
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId, ArmStatus, Axis, DeviceHealth
from harvestbot.planning.motion import CartesianMove, plan_move

#: Status period (40 Hz, section 6.2).
STATUS_PERIOD_S = 0.025
#: Back-off of ``unblock`` (as the CAN arm server).
UNBLOCK_BACKOFF_MM = 10.0
UNBLOCK_SPEED_MM_S = 20.0
STATION_SPEED_MM_S = 100.0
END_STOP = "end-stop tripped"
STALL = "motor blocked (stall)"
BLOCKAGES = (END_STOP, STALL)
#: A move this close to its end counts as ended: a clock sleep of the remaining time can wake an
#: ulp short of ``t0 + duration``, and a remaining wait of 0 s would re-sleep for nothing.
END_TOLERANCE_S = 1e-9

Blocked = Callable[[str, str | None], bool]


class _Mover:
    """Position along a CartesianMove on the clock, with stop-anywhere."""

    def __init__(self, clock: Clock, start: Vec3) -> None:
        self.clock = clock
        self.rest = start
        self.move: CartesianMove | None = None
        self.t0 = 0.0
        self.duration = 0.0  # of ``move`` (asked for at every status and world step)
        self.target: Vec3 | None = None

    def _elapsed(self) -> float | None:
        """Seconds into the running move, or None when there is none (it has ended)."""
        if self.move is None:
            return None
        t = self.clock.now() - self.t0
        if t >= self.duration - END_TOLERANCE_S:
            self.rest, self.move = self.move.position(self.duration), None
            return None
        return t

    def position(self) -> Vec3:
        t = self._elapsed()
        return self.rest if t is None or self.move is None else self.move.position(t)

    def speed(self) -> float:
        t = self._elapsed()
        return 0.0 if t is None or self.move is None else self.move.speed(t)

    def start(self, target: Vec3, speed: float, accel: float) -> float:
        here = self.position()
        self.move = plan_move(here, target, speed, accel)
        self.duration = self.move.duration
        self.t0 = self.clock.now()
        self.rest = here
        self.target = target
        return self.duration

    def stop(self) -> None:
        self.rest = self.position()
        self.move = None

    @property
    def moving(self) -> bool:
        return self._elapsed() is not None

    @property
    def end_s(self) -> float:
        """Clock time the running move ends (meaningless without one)."""
        return self.t0 + self.duration


class DirectArm:
    """A simulated arm without a wire (implements ``harvestbot.devices.Arm``)."""

    def __init__(
        self, config: ArmConfig, motion: MotionConfig, clock: Clock, blocked: Blocked | None = None
    ) -> None:
        self.config = config
        self.motion = motion
        self.clock = clock
        self.device = config.id.label
        self._blocked = blocked
        self.mover = _Mover(clock, Vec3(*(self._mid(getattr(config, a.value)) for a in _AXES)))
        self.fault_reason: str | None = None
        self.fault_axis: str | None = None
        self.stopped = False
        self.homed = False
        self.paused = False
        self._waiters: set[asyncio.Future[None]] = set()  # moves waiting for a change
        self._fanout: Fanout[ArmStatus] = Fanout()
        self._status = self._make_status(self.mover.position(), self.mover.moving)
        self.last_direction = dict.fromkeys(_AXES, 0)
        self.frame_active = False  # the collision frame is on arm 1's sensor

    @staticmethod
    def _mid(cfg: AxisConfig) -> float:
        sign = 1 if cfg.home_mm <= (cfg.min_mm + cfg.max_mm) / 2 else -1
        return cfg.home_mm + sign * 20.0

    @property
    def arm_id(self) -> ArmId:
        """Which arm this is."""
        return self.config.id

    # --- status ----------------------------------------------------------------------------------
    def status(self) -> ArmStatus:
        """The latest published status."""
        return self._status

    def subscribe(self) -> AsyncIterator[ArmStatus]:
        """Every status published from now on (40 Hz)."""
        return self._fanout.subscribe()

    def _make_status(self, pos: Vec3, moving: bool) -> ArmStatus:
        if self.fault_reason is not None:
            health, reason = DeviceHealth.FAULTED, f"{self.fault_axis}: {self.fault_reason}"
        elif self.stopped:
            health, reason = DeviceHealth.FAULTED, "quick stop; reset needed"
        elif self.paused:
            health, reason = DeviceHealth.PAUSED, None
        else:
            health, reason = DeviceHealth.NORMAL, None
        target = self.mover.target
        reached = (
            not moving and not self.paused and target is not None and pos.distance_to(target) < 0.5
        )
        return ArmStatus(
            self.config.id,
            pos,
            self.mover.speed() if moving else 0.0,
            reached,
            self.homed,
            health,
            reason,
            self.clock.now(),
        )

    def publish(self, position: Vec3) -> None:
        """Check the world (stalls) and publish one status (called by the 40 Hz task);
        ``position``: the mover's position now."""
        moving = self.mover.moving
        if self._blocked is not None and moving and self.fault_reason is None:
            for axis in _AXES:
                if self._blocked(self.device, axis.value):
                    self.trip(axis.value, STALL)  # stops the mover where it is
                    moving = False
                    break
        self._status = self._make_status(position, moving)
        self._fanout.publish(self._status)

    def trip(self, axis: str, reason: str) -> None:
        """Fault the arm (stall or end-stop): it stops where it is."""
        if self.fault_reason is None:
            self.mover.stop()
            self.fault_reason = reason
            self.fault_axis = axis
            self._notify()

    # --- commands --------------------------------------------------------------------------------
    def _check(self) -> None:
        if self.fault_reason is not None:
            raise DeviceError(
                self.device, f"{self.fault_reason}; reset first", axis=self.fault_axis
            )
        if self.stopped:
            raise DeviceError(self.device, "quick stop; reset first")

    async def _run(self, target: Vec3, speed: float) -> None:
        """Move to ``target``, honouring pause (replanned on resume), raising on a fault.

        The move's end is known from its profile, so this sleeps until then and is woken early
        only by a change of state (fault, pause, resume, quick stop, reset): no periodic ticks.
        """
        accel = self.motion.acceleration_mm_s2
        self.mover.start(target, speed, accel)
        try:
            while True:
                self._check()
                wait: float | None = None  # paused: until something changes
                if not self.paused:
                    if not self.mover.moving:
                        if self.mover.position().distance_to(target) <= 1e-6:
                            return
                        self.mover.start(target, speed, accel)
                    if self.mover.move is not None:
                        wait = max(0.0, self.mover.end_s - self.clock.now())
                await self._wait_changed(wait)
        except BaseException:
            self.mover.stop()
            raise

    def _notify(self) -> None:
        """Wake every waiting move: the arm's state changed."""
        for waiter in self._waiters:
            if not waiter.done():
                waiter.set_result(None)

    async def _wait_changed(self, seconds: float | None) -> None:
        """Until ``_notify`` or, unless None, ``seconds`` of clock time have passed."""
        woken: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._waiters.add(woken)
        timer: asyncio.Future[None] | None = None
        if seconds is not None:

            def timed_out(_timer: object) -> None:
                if not woken.done():
                    woken.set_result(None)

            timer = asyncio.ensure_future(self.clock.sleep(seconds))
            timer.add_done_callback(timed_out)
        try:
            await woken
        finally:
            self._waiters.discard(woken)
            if timer is not None:
                timer.cancel()

    async def home(self) -> None:
        """Home z, y, x to their home positions."""
        self._check()
        self.paused = False
        for axis in (Axis.Z, Axis.Y, Axis.X):
            cfg: AxisConfig = getattr(self.config, axis.value)
            here = self.mover.position()
            target = Vec3(**{**_as_dict(here), axis.value: cfg.home_mm})
            await self._run(target, cfg.homing_speed_mm_s)
        self.homed = True

    def check_target(self, target: Vec3) -> None:
        """SafetyError when ``target`` lies outside the workspace."""
        for axis in _AXES:
            cfg = getattr(self.config, axis.value)
            v = getattr(target, axis.value)
            if not math.isfinite(v) or not cfg.min_mm - 1e-6 <= v <= cfg.max_mm + 1e-6:
                raise SafetyError(
                    f"{self.device}: target {axis.value}={v:.1f} mm is outside the workspace "
                    f"[{cfg.min_mm:.0f}, {cfg.max_mm:.0f}] mm"
                )

    async def move_to(self, target: Vec3, speed_mm_s: float) -> None:
        """Synchronised move; returns at the target."""
        self.check_target(target)
        if not math.isfinite(speed_mm_s) or speed_mm_s <= 0:
            raise SafetyError(f"{self.device}: speed {speed_mm_s} mm/s must be positive")
        self._check()
        if not self.homed:
            raise DeviceError(self.device, "not homed: home() first")
        here = self.mover.position()
        for axis in _AXES:
            d = getattr(target, axis.value) - getattr(here, axis.value)
            self.last_direction[axis] = (d > 0) - (d < 0)
        await self._run(target, min(speed_mm_s, self.motion.max_velocity_mm_s))

    async def pause(self) -> None:
        """Stop where it is; a running move waits for resume."""
        self.paused = True
        self.mover.stop()
        self._notify()

    async def resume(self) -> None:
        """Continue after pause."""
        self.paused = False
        self._notify()

    async def quick_stop(self) -> None:
        """Stop now; reset needed."""
        self.stopped = True
        self.mover.stop()
        self._notify()

    async def unblock(self) -> None:
        """Clear an end-stop trip or stall and back off 10 mm."""
        if self.fault_reason is None:
            return
        if self.fault_reason not in BLOCKAGES:
            raise DeviceError(
                self.device,
                f"{self.fault_reason} is not a blockage: reset instead",
                axis=self.fault_axis,
            )
        axis = Axis(self.fault_axis or "x")
        self.fault_reason = self.fault_axis = None
        direction = -self.last_direction[axis] or -1
        cfg = getattr(self.config, axis.value)
        here = self.mover.position()
        back = getattr(here, axis.value) + direction * UNBLOCK_BACKOFF_MM
        back = min(max(back, cfg.min_mm), cfg.max_mm)
        await self._run(Vec3(**{**_as_dict(here), axis.value: back}), UNBLOCK_SPEED_MM_S)

    async def reset(self) -> None:
        """Clear faults; homing required again."""
        self.fault_reason = self.fault_axis = None
        self.stopped = False
        self.paused = False
        self.homed = False
        self._notify()


_AXES = (Axis.X, Axis.Y, Axis.Z)


def _as_dict(v: Vec3) -> dict[str, float]:
    return {"x": v.x, "y": v.y, "z": v.z}


class DirectStation:
    """The punnet station without a wire (implements ``harvestbot.devices.PunnetStation``)."""

    def __init__(self, robot: RobotConfig, clock: Clock) -> None:
        self.config = robot.punnet_station
        self.motion = robot.motion
        self.clock = clock
        cfg = self.config.axis
        self.mover = _Mover(clock, Vec3(0.0, 0.0, cfg.home_mm + 20.0))
        self.homed = False
        self.faulted = False

    @property
    def health(self) -> DeviceHealth:
        """Normal or faulted."""
        return DeviceHealth.FAULTED if self.faulted else DeviceHealth.NORMAL

    @property
    def position_mm(self) -> float:
        """Current height."""
        return self.mover.position().z

    async def _go(self, z: float, speed: float) -> None:
        if self.faulted:
            raise DeviceError("station", "faulted; reset first")
        duration = self.mover.start(Vec3(0.0, 0.0, z), speed, self.motion.acceleration_mm_s2)
        try:
            await self.clock.sleep(duration)
        finally:
            self.mover.stop()

    async def home(self) -> None:
        """Home to the end-stop."""
        await self._go(self.config.axis.home_mm, self.config.axis.homing_speed_mm_s)
        self.homed = True

    async def up(self) -> None:
        """Lift to the pick/release height."""
        if not self.homed:
            raise DeviceError("station", "not homed: home() first")
        await self._go(self.config.up_mm, STATION_SPEED_MM_S)

    async def down(self) -> None:
        """Return to the lower position."""
        if not self.homed:
            raise DeviceError("station", "not homed: home() first")
        await self._go(self.config.down_mm, STATION_SPEED_MM_S)

    async def quick_stop(self) -> None:
        """Stop the lift now; homing needed again."""
        self.mover.stop()
        self.homed = False

    async def reset(self) -> None:
        """Clear a fault; homing needed again."""
        self.faulted = False
        self.homed = False


class DirectRobot:
    """Both arms and the station, with the collision frame and the 40 Hz status task."""

    def __init__(self, config: RobotConfig, clock: Clock, blocked: Blocked | None = None) -> None:
        self.config = config
        self.clock = clock
        self.arms = {a.id: DirectArm(a, config.motion, clock, blocked) for a in config.arms}
        self.station = DirectStation(config, clock)
        self._task: asyncio.Task[None] | None = None
        #: Called after every status tick, in the tick (instruments that must see each status
        #: without a task of their own waking 40 times a second).
        self.tick_observers: list[Callable[[], None]] = []

    @classmethod
    @contextlib.asynccontextmanager
    async def start(
        cls, config: RobotConfig, clock: Clock, blocked: Blocked | None = None
    ) -> AsyncIterator[DirectRobot]:
        """Run the status task while the block is open."""
        robot = cls(config, clock, blocked)
        robot._task = asyncio.create_task(robot._status_loop(), name="direct-arm-status")
        try:
            yield robot
        finally:
            robot._task.cancel()
            await asyncio.gather(robot._task, return_exceptions=True)

    def step(self) -> None:
        """One status tick: the collision frame, then every arm publishes."""
        # Stopping a mover (a trip) keeps it where it is now, so one position per arm serves.
        where = {arm_id: arm.mover.position() for arm_id, arm in self.arms.items()}
        one, two = self.arms.get(ArmId.ARM1), self.arms.get(ArmId.ARM2)
        if one is not None and two is not None:
            gap = where[ArmId.ARM2].x - where[ArmId.ARM1].x
            active = gap < self.config.rail.collision_frame_mm
            if active and not one.frame_active:
                one.trip("x", END_STOP)
            one.frame_active = active
        for arm_id, arm in self.arms.items():
            arm.publish(where[arm_id])
        for observer in self.tick_observers:
            observer()

    async def _status_loop(self) -> None:
        deadline = self.clock.now()
        while True:
            deadline += STATUS_PERIOD_S
            await self.clock.sleep(max(0.0, deadline - self.clock.now()))
            self.step()
