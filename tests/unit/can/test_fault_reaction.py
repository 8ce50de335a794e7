"""Faults acted on where they happen, at the real robot's timings (40 Hz status, 0.1 s heartbeats,
0.5 s heartbeat timeout, 600 mm/s, clock = real time): a silenced axis makes its arm's status
stale within one period, the rail check's envelope or the fault watch halts both arms before
the real gap (read from the emulators) can fall below 300 mm; an EMCY on the idle arm halts both
arms within 50 ms."""

from __future__ import annotations

import asyncio
import contextlib
import itertools

import pytest

from harvestbot.control.events import EventLog
from harvestbot.control.fault_watch import FaultWatch
from harvestbot.control.incidents import IncidentLog
from harvestbot.control.rail_guard import watch
from harvestbot.core.clock import ScaledClock
from harvestbot.core.errors import DeviceError, SafetyError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId, Axis, DeviceHealth
from harvestbot.sim.can_emulator.rig import emulated_can_robot, quick_config

#: The real robot's wire timings (CanConfig defaults), on a clock that runs at real time.
REAL = {"heartbeat_period_s": 0.1, "heartbeat_timeout_s": 0.5}
SYNC_S = 0.025
SAFETY_MM = 300.0
#: Where the two carriages start and where their approach moves end: both travel towards each
#: other at full speed and end 330 mm apart (a pick the reservations allowed).
START = {ArmId.ARM1: Vec3(250.0, 20.0, 20.0), ArmId.ARM2: Vec3(950.0, 20.0, 20.0)}
GOAL = {ArmId.ARM1: Vec3(430.0, 120.0, 120.0), ArmId.ARM2: Vec3(760.0, 120.0, 120.0)}
SPEED = 600.0

_channels = itertools.count()
#: Worst real gap of each silenced-axis case (printed by the last case for the note).
WORST_GAPS: dict[str, float] = {}


@contextlib.asynccontextmanager
async def _two_arms():
    config = quick_config(f"reaction-{next(_channels)}", **REAL)
    clock = ScaledClock(1.0)
    start = {
        f"{arm.label}.{axis}": getattr(START[arm], axis)
        for arm in START
        for axis in ("x", "y", "z")
    }
    start["station"] = 20.0
    async with emulated_can_robot(config, clock, initial_mm=start) as rig:
        arms = rig.robot.arms
        # Homing method 37 is not configured here; home for real (20 mm from each switch).
        await asyncio.gather(*(a.home() for a in arms.values()))
        await asyncio.gather(*(arms[i].move_to(START[i], SPEED) for i in arms))
        yield rig, clock


class Reaction:
    """The coordinator's reactions in miniature: rail violation = quick stop of both arms; a
    device fault = quick stop of the faulted arm, halt of the other."""

    def __init__(self, arms):
        self.arms = arms
        self.halted_s: float | None = None
        self.how: str | None = None

    async def rail(self, _gap: float) -> None:
        self._mark("rail")
        await asyncio.gather(*(a.quick_stop() for a in self.arms.values()))

    async def fault(self, device: str, _reason: str) -> None:
        self._mark("fault")
        await asyncio.gather(
            *(a.quick_stop() if i.label == device else a.pause() for i, a in self.arms.items())
        )

    def _mark(self, how: str) -> None:
        if self.halted_s is None:
            self.halted_s = next(iter(self.arms.values())).clock.now()
            self.how = how


async def _guarded(rig, clock, reaction):
    """The rail watch and the fault watch together, as the coordinator runs them."""
    arms = rig.robot.arms
    events = EventLog(clock)
    fw = FaultWatch(arms, rig.robot.station, clock, IncidentLog(clock, events), reaction.fault)
    async with asyncio.TaskGroup() as tg:
        tg.create_task(watch(arms, SAFETY_MM, reaction.rail, max_speed_mm_s=SPEED))
        tg.create_task(fw.run())


@pytest.mark.parametrize("arm", [ArmId.ARM1, ArmId.ARM2])
@pytest.mark.parametrize("axis", [Axis.X, Axis.Y, Axis.Z])
async def test_a_silenced_axis_goes_stale_at_once_and_both_arms_halt_before_300_mm(arm, axis):
    async with _two_arms() as (rig, clock):
        arms, hw = rig.robot.arms, rig.hw
        reaction = Reaction(arms)
        node = arms[arm].axes[axis].node_id
        stale_at: list[float] = []
        worst = [hw.axis_position_mm(ArmId.ARM2, Axis.X) - hw.axis_position_mm(ArmId.ARM1, Axis.X)]

        async def observe():
            async for s in arms[arm].subscribe():
                if s.health is DeviceHealth.STALE and not stale_at:
                    stale_at.append(clock.now())

        async def sample_gap():
            while True:
                gap = hw.axis_position_mm(ArmId.ARM2, Axis.X) - hw.axis_position_mm(
                    ArmId.ARM1, Axis.X
                )
                worst[0] = min(worst[0], gap)
                await asyncio.sleep(0.002)

        silenced: list[tuple[float, float]] = []
        tasks = [asyncio.create_task(observe()), asyncio.create_task(sample_gap())]
        guard = asyncio.create_task(_guarded(rig, clock, reaction))
        # The approach of a two-arm pick; mid-move, both carriages at full speed, one axis
        # falls silent (no frames out or in: unplugged, or its CAN controller bus-off).
        tasks += [asyncio.create_task(arms[i].move_to(GOAL[i], SPEED)) for i in arms]
        await clock.sleep(0.12)
        hw.faults.silence(node)
        silenced.append((clock.now(), rig.robot.network.sync_s))
        with pytest.raises(ExceptionGroup) as caught:
            async with asyncio.timeout(3.0):
                await guard
        # Let the drive that cannot hear us finish on its own (its move ends or it loses our
        # heartbeat and faults): the gap is sampled until then.
        await clock.sleep(0.7)
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)

    t_silenced, last_sync = silenced[0]
    first_missed_sync = last_sync + SYNC_S
    assert stale_at, "the status never went stale"
    # The first cycle without the axis' frames closes one period after its SYNC: stale then.
    assert stale_at[0] - first_missed_sync <= SYNC_S * 1.5 + 0.01
    assert isinstance(caught.value.exceptions[0], SafetyError | DeviceError)
    assert reaction.halted_s is not None
    # x silent: the envelope trips the rail check (~0.38 s here) about when the heartbeat
    # times out (0.4-0.6 s after the silence, real time): either halts both arms.
    assert reaction.how in ("rail", "fault")
    WORST_GAPS[f"{arm.label}.{axis.value}"] = worst[0]
    print(
        f"\n{arm.label}.{axis.value}: stale {1000 * (stale_at[0] - t_silenced):.0f} ms after "
        f"silence ({1000 * (stale_at[0] - first_missed_sync):.0f} ms after the first missed "
        f"SYNC), halted by {reaction.how} after {1000 * (reaction.halted_s - t_silenced):.0f} ms, "
        f"worst real gap {worst[0]:.1f} mm"
    )
    assert worst[0] >= SAFETY_MM


async def test_an_emcy_on_the_idle_arm_halts_both_arms_within_50_ms():
    async with _two_arms() as (rig, clock):
        arms, hw = rig.robot.arms, rig.hw
        reaction = Reaction(arms)
        guard = asyncio.create_task(_guarded(rig, clock, reaction))
        move = asyncio.create_task(arms[ArmId.ARM1].move_to(GOAL[ArmId.ARM1], SPEED))
        await clock.sleep(0.15)  # arm 1 at full speed; arm 2 stands idle
        drives = [hw.drive(i, a) for i in arms for a in Axis]
        for d in drives:
            d.stop_requested_s = d.stop_done_s = None
        t_emcy = clock.now()
        hw.drive(ArmId.ARM2, Axis.Y).fault(0x1000, t_emcy)
        with pytest.raises(ExceptionGroup) as caught:
            async with asyncio.timeout(2.0):
                await guard
        await clock.sleep(0.1)
        assert not move.done()  # arm 1 is halted (paused), not faulted: it waits
        move.cancel()
        await asyncio.gather(move, return_exceptions=True)
        err = caught.value.exceptions[0]
        assert isinstance(err, DeviceError) and (err.device, err.axis) == ("arm2", "y")
        # Every drive of both arms was told to stop (the faulted one stopped by itself) and
        # its ramp had ended; the moving arm 1 ramps down from 600 mm/s in 20 ms.
        told = [d for d in drives if d is not hw.drive(ArmId.ARM2, Axis.Y)]
        assert all(d.stop_requested_s is not None for d in told)
        halted = max(max(d.stop_done_s or 0.0, d.stop_requested_s or 0.0) for d in told)
        speed = [abs(d.velocity) for d in drives]
    print(
        f"\nEMCY arm2.y -> reaction {1000 * (reaction.halted_s - t_emcy):.1f} ms, every axis of "
        f"both arms halted {1000 * (halted - t_emcy):.1f} ms after the EMCY"
    )
    assert halted - t_emcy <= 0.050
    assert max(speed) == 0.0


async def test_a_fault_on_a_parked_arm_ends_the_watch_naming_it():
    async with _two_arms() as (rig, clock):
        arms, hw = rig.robot.arms, rig.hw
        reaction = Reaction(arms)
        guard = asyncio.create_task(_guarded(rig, clock, reaction))
        await clock.sleep(0.1)
        hw.drive(ArmId.ARM1, Axis.Z).fault(0x7121, clock.now())
        with pytest.raises(ExceptionGroup) as caught:
            async with asyncio.timeout(2.0):
                await guard
    err = caught.value.exceptions[0]
    assert isinstance(err, DeviceError) and str(err).startswith("arm1.z: motor blocked")
    assert reaction.how == "fault"
