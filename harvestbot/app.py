"""The composition root: config -> devices (real or simulated) -> controller, in one asyncio loop.

``simulated_robot`` builds the simulated polytunnel around the same controller that runs the real
robot: one World (plants, physics, grippers, punnets, base offset) feeds every emulator and the
renderer. Two device paths, held equal by the contract tests:

- ``wire=True`` (the default for ``harvestbot run --sim``): the real CiA 402 driver talks to drive
  emulators on python-can's virtual bus and the real serial driver talks to the gripper firmware
  emulator on a pty;
- ``wire=False`` (bulk evaluation): direct simulated arms and grippers.

Either way time is a VirtualClock (``make_clock``) that moves only when the loop, every worker
thread and every wire (CAN frames, pty bytes) are idle, never faster than ``speed`` times real
time (None: as fast as the machine allows). When the machine falls behind, simulated time waits
for it, so a seed's outcomes do not depend on the machine's load; ``core.clock.achieved_speed``
says what speed was reached. The wire drivers' timeouts run on the same clock here (on the robot
they are real time).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from dataclasses import dataclass, field

from harvestbot.config.models import RobotConfig
from harvestbot.control.area import HarvestSettings
from harvestbot.control.coordinator import Coordinator, HarvestDevices, RunOptions
from harvestbot.control.events import EventLog
from harvestbot.control.navigator import Navigator, farm_tour
from harvestbot.core.clock import Clock, VirtualClock, run_free
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import ArmId, BasePose, DeviceHealth
from harvestbot.devices import PunnetStation
from harvestbot.navigation.tour import ImageStop
from harvestbot.records.store import AsyncHarvestStore, HarvestStore
from harvestbot.sim.base import SimBase
from harvestbot.sim.direct_arm import DirectRobot
from harvestbot.sim.direct_gripper import DirectGripper
from harvestbot.sim.farm import SimFarm
from harvestbot.sim.referee import SimReferee
from harvestbot.sim.sim_camera import RenderInputs, SimCamera
from harvestbot.sim.world import World
from harvestbot.state import Command, CommandKind
from harvestbot.vision.pipeline import Perception

#: Simulated seconds the farm hand takes to restock a waiting robot's punnet station (walk over,
#: take the full punnets off, load empty ones).
RESTOCK_DELAY_S = 60.0


@dataclass
class SimOptions:
    """How to run the simulated robot."""

    seed: int = 1
    speed: float | None = 10.0  # cap, times real time; None: as fast as the machine allows
    wire: bool = True
    db_path: str | None = None
    resume: bool = False
    autostart: bool = True
    settings: HarvestSettings = field(default_factory=HarvestSettings)
    segmentation: str | None = None  # vision segmentation mode override ("paper"/"improved")
    threshold_mode: str | None = None
    max_areas: int | None = None  # stop after this many image areas (tests, demos)
    # The simulated farm hand restocks a robot waiting for punnets after this many simulated
    # seconds (None: nobody does; the operator's "Station restocked" must).
    restock_delay_s: float | None = RESTOCK_DELAY_S
    record: str | None = None  # an MCAP file to record the run to (docs/recording.md)


@dataclass
class SimRig:
    """Everything a simulated run is made of (for the CLI, the console and tests)."""

    config: RobotConfig
    farm: SimFarm
    clock: Clock
    world: World
    events: EventLog
    coordinator: Coordinator
    camera: SimCamera
    platform: SimBase
    store: AsyncHarvestStore | None
    extras: dict[str, object] = field(default_factory=dict)


def make_clock(options: SimOptions) -> VirtualClock:
    """The simulation's clock: virtual, paced at ``speed`` times real time (None: unpaced)."""
    return VirtualClock(pace=options.speed)


@contextlib.asynccontextmanager
async def simulated_robot(
    config: RobotConfig, farm: SimFarm, options: SimOptions
) -> AsyncIterator[SimRig]:
    """Build and start the simulated robot; everything is stopped and closed on exit."""
    clock = make_clock(options)
    events = EventLog(clock)
    world = World([list(r) for r in farm.rows], config=config, seed=options.seed, clock=clock)
    camera = SimCamera(lambda: _render_inputs(world), config.camera, clock, seed=options.seed)
    start = farm.map.station  # the base starts at the map's charging station, whatever its name
    tour = farm_tour(farm.map, config.platform.robot_type, events, rows=farm.row_ids)
    platform = SimBase(config.platform, clock, BasePose(start.x_m, start.y_m, start.yaw_rad))
    navigator = Navigator(platform, farm.map, clock, config, node=start.name)
    perception = Perception(
        config.vision,
        config.camera,
        config.planning,
        segmentation=options.segmentation,  # type: ignore[arg-type]
        threshold_mode=options.threshold_mode,  # type: ignore[arg-type]
    )
    store: AsyncHarvestStore | None = None
    resume = None
    if options.db_path is not None:
        sync_store = HarvestStore(options.db_path)
        resume = sync_store.resume_point() if options.resume else None
        if resume is not None and (resume.source, resume.seed) != (farm.name, options.seed):
            sync_store.close()
            # Tour positions of another farm or seed would skip the wrong image areas.
            raise ConfigurationError(
                f"the unfinished run {resume.run_id} harvested {resume.source!r} with seed "
                f"{resume.seed}, not {farm.name!r} with seed {options.seed}: resume it with "
                "the same farm and seed",
                source=options.db_path,
                key="--resume",
            )
        store = AsyncHarvestStore(sync_store, clock)
        if resume is not None:
            # A fresh world hangs every berry again: take off what the runs being resumed cut.
            gone = sync_store.cut_berries(sync_store.run_chain(resume.run_id))
            world.harvested_before(set(gone))
    async with contextlib.AsyncExitStack() as stack:
        if isinstance(clock, VirtualClock):
            free = asyncio.create_task(run_free(clock), name="virtual-clock")
            stack.callback(free.cancel)
        if store is not None:
            stack.push_async_callback(store.close)
        arms, grippers, station, extras = await _devices(stack, config, world, clock, options)
        tap = None
        if options.record is not None:  # the recorder sees what the controller does
            from harvestbot.recording.tap import run_recording

            tap = await stack.enter_async_context(run_recording(options.record, clock, config))
            store, perception, grippers = tap.wrap(store, perception, grippers)
            extras["recording"] = tap

        async def arrive(stop: ImageStop) -> None:
            world.set_base(stop.offset_mm, row=farm.row_index(stop.row))

        coordinator = Coordinator(
            config,
            HarvestDevices(camera, arms, grippers, StationInWorld(station, world), platform),
            perception,
            tour,
            navigator,
            store,
            clock,
            events,
            options.settings,
            SimReferee(world),
            RunOptions(
                source=farm.name,
                seed=options.seed,
                autostart=options.autostart,
                resume=resume,
                robot=config.name,
                hooks=[arrive],
                max_areas=options.max_areas,
                on_restock=world.restock_station,
            ),
        )
        if options.restock_delay_s is not None:
            hand = FarmHand(coordinator, clock, options.restock_delay_s)
            coordinator.options.restock_hooks.append(hand.called)
            stack.push_async_callback(hand.close)
        if tap is not None:
            tap.observe(
                events, arms, platform, getattr(extras.get("robot"), "tick_observers", None)
            )
        yield SimRig(
            config, farm, clock, world, events, coordinator, camera, platform, store, extras
        )


class FarmHand:
    """The simulated farm's runner: restocks the punnet station of a robot that waits for one,
    ``delay_s`` simulated seconds after it asks (docs/simulation.md)."""

    def __init__(self, coordinator: Coordinator, clock: Clock, delay_s: float) -> None:
        self.coordinator = coordinator
        self.clock = clock
        self.delay_s = delay_s
        self._task: asyncio.Task[None] | None = None

    def called(self) -> None:
        """The robot started waiting for a restock."""
        if self._task is None or self._task.done():
            self._task = asyncio.get_running_loop().create_task(self._come(), name="farm-hand")

    async def _come(self) -> None:
        await self.clock.sleep(self.delay_s)
        self.coordinator.submit(Command(CommandKind.RESTOCK, source="the farm hand"))

    async def close(self) -> None:
        """Stop walking over (the simulation ends)."""
        if self._task is not None:
            self._task.cancel()
            await asyncio.wait({self._task})


class StationInWorld:
    """A PunnetStation that tells the world where it is, so punnets can change hands."""

    def __init__(self, station: PunnetStation, world: World) -> None:
        self.station = station
        self.world = world

    @property
    def health(self) -> DeviceHealth:
        """The wrapped station's health."""
        return self.station.health

    async def home(self) -> None:
        """Home the station (it ends low)."""
        await self.station.home()
        self.world.set_station_up(False)

    async def up(self) -> None:
        """Lift to the grippers."""
        await self.station.up()
        self.world.set_station_up(True)

    async def down(self) -> None:
        """Lower away from the grippers."""
        self.world.set_station_up(False)
        await self.station.down()

    async def quick_stop(self) -> None:
        """Stop the lift at once (the emergency stop)."""
        await self.station.quick_stop()

    async def reset(self) -> None:
        """Clear a fault or a quick stop."""
        await self.station.reset()


def _render_inputs(world: World) -> RenderInputs:
    live = world.render_inputs()
    return RenderInputs(
        live.scene, live.base_x_mm, live.berry_positions, live.hidden, live.occluders
    )


async def _devices(
    stack: contextlib.AsyncExitStack,
    config: RobotConfig,
    world: World,
    clock: Clock,
    options: SimOptions,
) -> tuple[dict[ArmId, object], dict[ArmId, object], object, dict[str, object]]:
    """The arms, grippers and station: over the wire to emulators, or direct."""
    if not options.wire:
        robot = await stack.enter_async_context(DirectRobot.start(config, clock))
        grippers: dict[ArmId, object] = {}
        for arm_id, arm in robot.arms.items():
            # The mover knows where the arm is now, not at other times: sampled, interpolated.
            world.set_gripper_source(arm_id, lambda _t, a=arm: a.mover.position(), sampled=True)
            grippers[arm_id] = DirectGripper(
                world.gripper_world(arm_id),
                device=f"gripper{int(arm_id)}",
                config=config.gripper,
                clock=clock,
            )
        return dict(robot.arms), grippers, robot.station, {"robot": robot}
    return await _wire_devices(stack, config, world, clock, options)


async def _wire_devices(
    stack: contextlib.AsyncExitStack,
    config: RobotConfig,
    world: World,
    clock: Clock,
    options: SimOptions,
) -> tuple[dict[ArmId, object], dict[ArmId, object], object, dict[str, object]]:
    from harvestbot.drivers.can.robot import CanRobot
    from harvestbot.drivers.gripper.driver import SerialGripper
    from harvestbot.sim.can_emulator.hardware import EmulatedCanHardware, WorldHooks
    from harvestbot.sim.can_emulator.loop_bus import LoopVirtualBus
    from harvestbot.sim.gripper_fw import FirmwareTiming, GripperFirmware, PtyLink

    # Every timer of the emulators and every wire timeout of the drivers runs on the simulated
    # clock, and both CAN buses are read on the loop: a frame or byte is seen at the simulated
    # instant it was sent, however long the machine takes to move it.
    hw = await stack.enter_async_context(
        EmulatedCanHardware.start(config, clock, WorldHooks(), seed=options.seed, wire_clock=clock)
    )
    for arm_id in (a.id for a in config.arms):
        world.set_gripper_source(arm_id, lambda _t, a=arm_id: hw.gripper_position(a))
    bus = LoopVirtualBus(channel=config.can.channel)
    stack.callback(bus.shutdown)
    robot = await stack.enter_async_context(CanRobot.open(config, clock, bus=bus, wire_clock=clock))
    timing = FirmwareTiming.from_config(config.gripper, config.motion)
    grippers: dict[ArmId, object] = {}
    links = {}
    for arm_cfg in config.arms:
        firmware = GripperFirmware(
            world.gripper_world(arm_cfg.id),
            timing=timing,
            seed=options.seed + int(arm_cfg.id),
            clock=clock,
        )
        link = await PtyLink(firmware).start()
        stack.push_async_callback(link.close)
        links[arm_cfg.id] = link
        gripper = await SerialGripper.connect(
            link.url,
            device=f"gripper{int(arm_cfg.id)}",
            config=config.gripper,
            clock=clock,
            wire_clock=clock,
            wire=link.wire,
        )
        stack.push_async_callback(gripper.close)
        grippers[arm_cfg.id] = gripper
    return dict(robot.arms), grippers, robot.station, {"can": hw, "links": links}
