"""The real robot: the same controller on the real drivers built from the config (CAN arms and
station, serial grippers, RealSense or replay camera, the Thorvald base over rosbridge)."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
from collections.abc import Callable
from contextlib import AbstractAsyncContextManager

from harvestbot.config.models import CameraDriver, RobotConfig
from harvestbot.control.area import HarvestSettings, ObservedJudge
from harvestbot.control.coordinator import Coordinator, HarvestDevices, RunOptions
from harvestbot.control.events import EventLog
from harvestbot.control.navigator import Navigator, farm_tour
from harvestbot.core.clock import Clock, SystemClock
from harvestbot.core.errors import ConfigurationError
from harvestbot.navigation.mapfile import load_map
from harvestbot.navigation.model import TopoMap
from harvestbot.records import AsyncHarvestStore, HarvestStore, format_summary, summarise
from harvestbot.vision.pipeline import Perception


async def _camera(config: RobotConfig, stack: contextlib.AsyncExitStack, clock: SystemClock):  # type: ignore[no-untyped-def]
    cam = config.camera
    if cam.driver is CameraDriver.REPLAY:
        from harvestbot.drivers.camera.replay import ReplayCamera

        if cam.replay_dir is None:
            raise ConfigurationError("a replay camera needs camera.replay_dir", key="camera")
        return ReplayCamera(cam.replay_dir, clock=clock, rate_hz=30.0)
    if cam.driver is CameraDriver.REALSENSE:
        from harvestbot.drivers.camera.realsense import RealSenseSource
        from harvestbot.drivers.camera.streaming import StreamingCamera

        source = RealSenseSource(
            width=cam.width, height=cam.height, serial_number=cam.serial_number
        )
        camera = await StreamingCamera(
            source, clock=clock, frame_timeout_s=cam.frame_timeout_s
        ).start()
        stack.push_async_callback(camera.close)
        return camera
    raise ConfigurationError(
        "the real robot needs camera.driver = realsense or replay", key="camera.driver"
    )


#: Serves the operator console on a controller: (coordinator, clock, map, scene source) to an
#: async context; None for a headless run.
ConsoleServer = Callable[[Coordinator, Clock, TopoMap, None], AbstractAsyncContextManager[None]]


async def run_real(
    config: RobotConfig, args: argparse.Namespace, serve: ConsoleServer | None = None
) -> int:
    """Run the harvest on the real hardware named by the config: headless (the run starts at
    once and the process ends with it) or, with ``serve``, under the operator console (the
    operator starts, stops, resets; the process ends on Ctrl-C or SIGTERM)."""
    from harvestbot.drivers.can.robot import CanRobot
    from harvestbot.drivers.gripper.driver import SerialGripper
    from harvestbot.drivers.platform.rosbridge import RosbridgePlatform

    clock = SystemClock()
    events = EventLog(clock)
    tmap = load_map(config.navigation.map_file, robot_type=config.platform.robot_type)
    tour = farm_tour(tmap, config.platform.robot_type, events)
    db = args.db or config.records.db_path
    sync_store = HarvestStore(db)
    resume = sync_store.resume_point() if args.resume else None
    store = AsyncHarvestStore(sync_store)
    async with contextlib.AsyncExitStack() as stack:
        stack.push_async_callback(store.close)
        robot = await stack.enter_async_context(CanRobot.open(config, clock))
        grippers = {}
        for arm in config.arms:
            g = await SerialGripper.connect(
                arm.gripper_port, device=f"gripper{int(arm.id)}", config=config.gripper
            )
            stack.push_async_callback(g.close)
            grippers[arm.id] = g
        camera = await _camera(config, stack, clock)
        platform = RosbridgePlatform(config.platform, clock)
        await stack.enter_async_context(platform)
        perception = Perception(config.vision, config.camera, config.planning)
        tap = None
        if getattr(args, "record", None):  # the recorder sees what the controller does
            from harvestbot.recording.tap import run_recording

            tap = await stack.enter_async_context(run_recording(args.record, clock, config))
            store, perception, grippers = tap.wrap(store, perception, grippers)
        coordinator = Coordinator(
            config,
            HarvestDevices(camera, dict(robot.arms), grippers, robot.station, platform),
            perception,
            tour,
            Navigator(platform, tmap, clock, config, node=tmap.station.name),
            store,
            clock,
            events,
            HarvestSettings.from_config(config, arms=args.arms, order=args.order),
            ObservedJudge(),
            RunOptions(
                source=tmap.name,
                autostart=serve is None,
                resume=resume,
                robot=config.name,
                max_areas=args.max_areas,
            ),
        )
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, coordinator.request_shutdown, f"signal {sig.name}")
        events.add_listener(lambda e: print(f"[{e.time_s:8.1f}] {e.source}: {e.message}"))
        if tap is not None:
            tap.observe(events, dict(robot.arms), platform)
        serving = serve(coordinator, clock, tmap, None) if serve is not None else None
        async with serving or contextlib.nullcontext():
            await coordinator.run()
        run_id = coordinator.run_id
    store2 = HarvestStore(db)
    try:
        print(format_summary(summarise(store2, run_id)))
    finally:
        store2.close()
    return 0 if coordinator.tracker.run_state.value in ("completed", "stopped") else 1
