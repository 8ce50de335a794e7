"""The arm server of section 6.2 on three CiA 402 axes: modes home, pause, continue, position
control, unblock and reset; targets and speeds in mm and mm/s in the arm frame; the workspace
limits of Table 1 (config); the arm's status published at 40 Hz, one per SYNC cycle.

Status publication runs in the network's reader task the moment the last of the three axes has
reported for the current SYNC cycle, so it never waits behind anything else on the loop.
"""

from __future__ import annotations

import asyncio
import math
from collections import deque
from collections.abc import AsyncIterator, Coroutine
from typing import Any

from harvestbot.config.models import ArmConfig, CanConfig, MotionConfig
from harvestbot.core.errors import DeviceError, SafetyError
from harvestbot.core.fanout import Fanout
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId, ArmStatus, Axis, DeviceHealth
from harvestbot.drivers.can.axis import Cia402Axis
from harvestbot.drivers.can.network import CanNetwork
from harvestbot.planning.motion import plan_move

#: A move may take this much longer than the motion model predicts before it is a timeout
#: (the set-point handshakes and 40 Hz status add up to ~0.1 s; the rest is headroom).
MOVE_TIMEOUT_MARGIN_S = 1.0
MOVE_TIMEOUT_FACTOR = 1.5
#: ``unblock`` backs off this far from the obstacle, at this speed.
UNBLOCK_BACKOFF_MM = 10.0
UNBLOCK_SPEED_MM_S = 20.0
#: Tolerance on workspace limits for float round-off of targets computed by planners.
LIMIT_EPSILON_MM = 1e-6
#: An axis value older than one status period plus this fraction of it is stale: its TPDOs of
#: the last cycle did not arrive. Half a period (12.5 ms at 40 Hz) covers the bus and reader
#: latency of a status that is on time; a status published when a cycle closes without the
#: axis' frames shows it two periods old.
STALE_JITTER_FRACTION = 0.5

AXES = (Axis.X, Axis.Y, Axis.Z)


async def all_or_none(coros: dict[str, Coroutine[Any, Any, None]]) -> None:
    """Run the named coroutines together; on the first failure cancel the rest (no task is
    left behind) and raise that failure itself (not an ExceptionGroup)."""
    tasks = [asyncio.create_task(c, name=name) for name, c in coros.items()]
    try:
        _done, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_EXCEPTION)
    except BaseException:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        raise
    for t in pending:
        t.cancel()
    await asyncio.gather(*pending, return_exceptions=True)
    failures = [t.exception() for t in tasks if not t.cancelled()]  # retrieves every one
    for failure in failures:
        if failure is not None:
            raise failure


class CanArm:
    """A 3-axis Cartesian arm on the CAN bus (implements ``harvestbot.devices.Arm``)."""

    def __init__(
        self, network: CanNetwork, config: ArmConfig, motion: MotionConfig, can_config: CanConfig
    ) -> None:
        self.network = network
        self.clock = network.clock
        self.config = config
        self.motion = motion
        self.device = config.id.label
        self.axes: dict[Axis, Cia402Axis] = {
            axis: Cia402Axis(
                network, self.device, axis.value, getattr(config, axis.value), motion, can_config
            )
            for axis in AXES
        }
        self._fanout: Fanout[ArmStatus] = Fanout()
        self._paused = False
        self._hold = False  # halted after a cancelled or failed move: resume does not restart it
        self._pause_started_s: float | None = None
        self._paused_total_s = 0.0
        self._published_cycle = -1
        self._status = ArmStatus(
            config.id,
            Vec3(0.0, 0.0, 0.0),
            0.0,
            False,
            False,
            DeviceHealth.OFFLINE,
            "no status yet",
            0.0,
        )
        self._frame_times: deque[tuple[ArmStatus, float, float]] = deque(maxlen=32)
        self.published = 0
        self.published_incomplete = 0
        self.stale_after_s = can_config.sync_period_s * (1.0 + STALE_JITTER_FRACTION)
        self.published_stale = 0
        for ax in self.axes.values():
            ax.listeners.append(self._on_axis_update)
            ax.fault_listeners.append(self._on_axis_fault)
        network.on_sync(self._on_sync)

    # --- Arm protocol: status --------------------------------------------------------------------
    @property
    def arm_id(self) -> ArmId:
        """Which arm this is."""
        return self.config.id

    def status(self) -> ArmStatus:
        """The latest published status (never blocks)."""
        return self._status

    def subscribe(self) -> AsyncIterator[ArmStatus]:
        """Every status published from now on (40 Hz)."""
        return self._fanout.subscribe()

    def frame_wall_time(self, status: ArmStatus) -> float | None:
        """Bus timestamp (``time.time``) of the newest frame behind ``status`` (bench probe)."""
        times = self.frame_times(status)
        return None if times is None else times[0]

    def frame_times(self, status: ArmStatus) -> tuple[float, float] | None:
        """(bus timestamp of the newest frame, time our reader task took it) behind ``status``,
        both ``time.time`` (bench probe)."""
        for s, wall, dispatched in reversed(self._frame_times):
            if s is status:
                return wall, dispatched
        return None

    def fault_counters(self) -> dict[tuple[str, str], int]:
        """What this arm rode out, for the controller's incidents (``control.fault_watch``):
        status frames that missed their cycle, cycles published without every axis, and the
        bus's error-frame bursts and refused sends."""
        late = sum(a.link.tpdo_late for a in self.axes.values())
        net = self.network
        return {
            (self.device, "late_status_frames"): late,
            (self.device, "incomplete_status"): self.published_incomplete,
            # The bus is shared: every arm (and the station) reports the same totals, which the
            # watch counts once.
            ("can", "error_frame_bursts"): net.error_frame_bursts,
            ("can", "send_retries"): net.stats.tx_errors,
        }

    def _on_axis_update(self, _axis: Cia402Axis) -> None:
        cycle = self.network.cycle
        if self._published_cycle != cycle and all(
            a.status_cycle == cycle and a.complete_cycle == cycle for a in self.axes.values()
        ):
            self._publish(cycle)

    def _on_axis_fault(self, _axis: Cia402Axis) -> None:
        # A fault must not wait for the next cycle's status: publish it now (same cycle).
        self._publish(self._published_cycle)

    def _on_sync(self, cycle: int) -> None:
        # The previous cycle closes: publish what we have if some axis did not report.
        previous = cycle - 1
        if previous > 0 and self._published_cycle < previous:
            self.published_incomplete += 1
            self._publish(previous)

    def _publish(self, cycle: int) -> None:
        self._published_cycle = cycle
        axes = [self.axes[a] for a in AXES]
        x = axes[0]
        position = Vec3(*(a.position_mm for a in axes))
        speed = math.sqrt(sum(a.velocity_mm_s**2 for a in axes))
        now = self.clock.now()
        x_age, y_age, z_age = (a.age_s(now) for a in axes)
        health, reason = self._health((x_age, y_age, z_age))
        if health is DeviceHealth.STALE:
            self.published_stale += 1
        status = ArmStatus(
            arm=self.config.id,
            position=position,
            speed_mm_s=speed,
            target_reached=all(a.at_target() for a in axes),
            homed=all(a.homed for a in axes),
            health=health,
            fault_reason=reason,
            timestamp_s=now,
            axis_age_s=(x_age, y_age, z_age),
            x_setpoint_mm=None if x.target_counts is None else x.counts_to_mm(x.target_counts),
        )
        self._status = status
        wall = max(a.status_wall_s for a in axes)
        self._frame_times.append((status, wall, self.network.dispatch_wall_s))
        self.published += 1
        self._fanout.publish(status)

    def _health(self, ages: tuple[float, float, float]) -> tuple[DeviceHealth, str | None]:
        for axis in AXES:
            a = self.axes[axis]
            if a.offline:
                return DeviceHealth.OFFLINE, f"{axis.value}: {a.fault_reason}"
        for axis in AXES:
            a = self.axes[axis]
            if a.faulted:
                return DeviceHealth.FAULTED, f"{axis.value}: {a.fault_reason}"
            if a.stopped_reason is not None:
                return DeviceHealth.FAULTED, f"{axis.value}: {a.stopped_reason}; reset needed"
        for axis, age in zip(AXES, ages, strict=True):
            if age > self.stale_after_s:
                ms = "never" if math.isinf(age) else f"{age * 1000:.0f} ms old"
                return DeviceHealth.STALE, f"{axis.value}: no status for this cycle ({ms})"
        if self._paused:
            return DeviceHealth.PAUSED, None
        return DeviceHealth.NORMAL, None

    # --- commands --------------------------------------------------------------------------------
    def _check_no_fault(self) -> None:
        for axis in AXES:
            a = self.axes[axis]
            if a.faulted:
                raise a.error(f"{a.fault_reason}; reset first")
            if a.stopped_reason is not None:
                raise a.error(f"{a.stopped_reason}; reset first")

    async def home(self) -> None:
        """Home z first (the gripper leaves the plants), then y, then x."""
        self._check_no_fault()
        self._paused = False
        self._hold = False
        for axis in (Axis.Z, Axis.Y, Axis.X):
            self.axes[axis].halted = False
            try:
                await self.axes[axis].home()
            except BaseException:
                self._halt_all()
                raise

    def check_target(self, target: Vec3) -> None:
        """SafetyError when ``target`` lies outside the configured workspace (Table 1)."""
        for axis in AXES:
            cfg = getattr(self.config, axis.value)
            value = getattr(target, axis.value)
            if not math.isfinite(value) or not (
                cfg.min_mm - LIMIT_EPSILON_MM <= value <= cfg.max_mm + LIMIT_EPSILON_MM
            ):
                raise SafetyError(
                    f"{self.device}: target {axis.value}={value:.1f} mm is outside the workspace "
                    f"[{cfg.min_mm:.0f}, {cfg.max_mm:.0f}] mm"
                )

    async def move_to(self, target: Vec3, speed_mm_s: float) -> None:
        """Synchronised profile-position move; returns when every axis has reached the target."""
        self.check_target(target)
        if not math.isfinite(speed_mm_s) or speed_mm_s <= 0:
            raise SafetyError(f"{self.device}: speed {speed_mm_s} mm/s must be positive")
        speed = min(speed_mm_s, self.motion.max_velocity_mm_s)
        self._check_no_fault()
        if not all(a.homed for a in self.axes.values()):
            raise DeviceError(self.device, "not homed: home() first")
        start = Vec3(*(self.axes[a].position_mm for a in AXES))
        plan = plan_move(start, target, speed, self.motion.acceleration_mm_s2)
        profiles = {Axis.X: plan.x, Axis.Y: plan.y, Axis.Z: plan.z}
        self._hold = False
        try:
            for a in self.axes.values():
                a.halted = self._paused
            await all_or_none(
                {
                    f"{self.device}-{axis.value}-set-point": self.axes[axis].start_move(
                        getattr(target, axis.value), max(profiles[axis].v_peak, 1.0)
                    )
                    for axis in AXES
                }
            )
            paused_before = self._paused_time()
            limit = plan.duration * MOVE_TIMEOUT_FACTOR + MOVE_TIMEOUT_MARGIN_S
            await all_or_none(
                {
                    f"{self.device}-{axis.value}-arrive": self.axes[axis].wait_arrived(
                        lambda: limit + self._paused_time() - paused_before
                    )
                    for axis in AXES
                }
            )
        except BaseException:
            # Cancelled or failed: halt what still moves, and keep it held until the next move.
            self._halt_all()
            raise

    def _halt_all(self) -> None:
        self._hold = True
        for a in self.axes.values():
            if not a.faulted and a.stopped_reason is None:
                a.set_halt(True)

    def _paused_time(self) -> float:
        total = self._paused_total_s
        if self._pause_started_s is not None:
            total += self.clock.now() - self._pause_started_s
        return total

    async def pause(self) -> None:
        """Halt every axis (halt bit, quick-stop ramp); a running move waits for resume."""
        if not self._paused:
            self._paused = True
            self._pause_started_s = self.clock.now()
        for a in self.axes.values():
            a.set_halt(True)

    async def resume(self) -> None:
        """Continue after pause (the halt bit cleared; the drives resume their set-points)."""
        if self._paused and self._pause_started_s is not None:
            self._paused_total_s += self.clock.now() - self._pause_started_s
        self._paused = False
        self._pause_started_s = None
        if not self._hold:
            for a in self.axes.values():
                a.set_halt(False)

    async def quick_stop(self) -> None:
        """CiA 402 quick stop on every axis; reset() is needed afterwards."""
        for a in self.axes.values():
            a.quick_stop()

    async def unblock(self) -> None:
        """Clear an end-stop trip or a stall (fault reset, re-enable) and back off 10 mm."""
        blocked = [a for a in self.axes.values() if a.blocked]
        others = [a for a in self.axes.values() if a.faulted and not a.blocked]
        if others:
            a = others[0]
            raise a.error(f"{a.fault_reason} is not a blockage: reset instead")
        for a in blocked:
            direction = -a.last_direction if a.last_direction else -1
            await a.fault_reset()
            await a.enable()
            back_mm = a.counts_to_mm(
                a.position_counts + direction * UNBLOCK_BACKOFF_MM * a.counts_per_mm
            )
            cfg = a.config
            back_mm = min(max(back_mm, cfg.min_mm), cfg.max_mm)
            await a.start_move(back_mm, UNBLOCK_SPEED_MM_S)
            await a.wait_arrived(lambda: UNBLOCK_BACKOFF_MM / UNBLOCK_SPEED_MM_S * 3 + 1.0)
        self._hold = False

    async def reset(self) -> None:
        """Fault reset and re-enable every axis; homing is required again."""
        self._paused = False
        self._pause_started_s = None
        self._hold = False
        for a in self.axes.values():
            await a.recover()
            a.homed = False
