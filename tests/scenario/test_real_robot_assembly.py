"""The real robot's own assembly (``harvestbot.hardware.run_real``: the drivers built from the
config, not the simulator's composition root) against the device emulators on their real wires:
the CiA 402 drives on python-can's virtual bus, the gripper firmware on ptys, the base behind the
rosbridge emulator, a replay camera; real time (SystemClock), as on the robot.

Under the operator console the run waits for the operator's Start (it used to start by itself,
with no console at all); Start homes, picks punnets and runs; a shutdown stops it safely and the
records say so. The console itself is the serve hook's business (browser tests cover it); here the
hook is a test double that keeps the coordinator, as the console's link does."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import itertools
import os
from pathlib import Path

from scenario_kit import db_rows, row_farm, sim_config

from harvestbot.cli.hw_camera import make_sim_camera
from harvestbot.config.models import CameraDriver
from harvestbot.core.clock import ScaledClock, SystemClock
from harvestbot.core.types import BasePose
from harvestbot.drivers.camera.replay import ReplayWriter
from harvestbot.hardware import run_real
from harvestbot.sim.can_emulator.hardware import EmulatedCanHardware, WorldHooks
from harvestbot.sim.gripper_fw import FirmwareTiming, GripperFirmware, PtyLink
from harvestbot.sim.rosbridge_emulator import RosbridgeEmulator
from harvestbot.sim.world import World
from harvestbot.state import Command, CommandKind, RunState

MAP = Path(__file__).resolve().parents[2] / "fixtures" / "maps" / "paper_tunnel.yaml"
#: Real seconds the robot may take to home, fetch its punnets and start running.
RUNNING_WITHIN_S = 40.0
_channels = itertools.count()
#: How far from its home switch each drive powers up (mm).
POWER_UP_OFF_HOME_MM = 15.0
#: How near its upper position the station's drive counts as up (mm).
STATION_UP_TOLERANCE_MM = 2.0


async def _replay_folder(config, folder: Path) -> Path:
    """A few rendered frames of the simulated row, written as a replay camera's folder."""
    camera = await make_sim_camera(config, scene=None, seed=1, clock=SystemClock())
    writer = ReplayWriter(folder)
    try:
        for _ in range(3):
            writer.write(await camera.capture())
    finally:
        writer.close()
        await camera.close()
    return folder


@contextlib.asynccontextmanager
async def _emulated_robot(tmp_path: Path):
    """Every device emulator on its wire, and the robot config that names those wires."""
    base = sim_config()
    farm = row_farm(base, 1200.0, 3)
    # The emulators' own time, as separate hardware has: real time from their power-up.
    physical = ScaledClock(1.0)
    world = World([list(r) for r in farm.rows], config=base, seed=1, clock=physical)
    channel = f"hb-real-{os.getpid()}-{next(_channels)}"
    async with contextlib.AsyncExitStack() as stack:
        hw = await stack.enter_async_context(
            EmulatedCanHardware.start(
                base.model_copy(update={"can": base.can.model_copy(update={"channel": channel})}),
                physical,
                WorldHooks(),
                initial_mm=_near_home(base),
            )
        )
        for arm in base.arms:
            world.set_gripper_source(arm.id, lambda _t, a=arm.id: hw.gripper_position(a))
        lift = asyncio.create_task(_station_in_world(world, hw, base.punnet_station.up_mm))
        stack.callback(lift.cancel)
        ports = {}
        for arm in base.arms:
            firmware = GripperFirmware(
                world.gripper_world(arm.id),
                timing=FirmwareTiming.from_config(base.gripper, base.motion),
                seed=int(arm.id),
                clock=physical,
            )
            link = await PtyLink(firmware).start()
            stack.push_async_callback(link.close)
            ports[arm.id] = link.url
        start = farm.map.node("station")
        rosbridge = RosbridgeEmulator(
            base.platform, physical, BasePose(start.x_m, start.y_m, start.yaw_rad)
        )
        await rosbridge.start()
        stack.push_async_callback(rosbridge.close)
        replay = await _replay_folder(base, tmp_path / "frames")
        config = base.model_copy(
            update={
                "can": base.can.model_copy(update={"interface": "virtual", "channel": channel}),
                "arms": tuple(
                    a.model_copy(update={"gripper_port": ports[a.id]}) for a in base.arms
                ),
                "camera": base.camera.model_copy(
                    update={"driver": CameraDriver.REPLAY, "replay_dir": str(replay)}
                ),
                "platform": base.platform.model_copy(update={"rosbridge_url": rosbridge.url}),
                "navigation": base.navigation.model_copy(update={"map_file": str(MAP)}),
            }
        )
        yield config


def _near_home(config) -> dict[str, float]:
    """Where the drives stand at power-up: a little way off their home switches, so homing at
    the real robot's speeds takes seconds, not the half minute of a run from mid-travel."""

    def near(axis) -> float:
        inward = 1.0 if axis.home_mm <= (axis.min_mm + axis.max_mm) / 2 else -1.0
        return axis.home_mm + inward * POWER_UP_OFF_HOME_MM

    out = {"station": near(config.punnet_station.axis)}
    for arm in config.arms:
        out |= {f"arm{int(arm.id)}.{n}": near(getattr(arm, n)) for n in ("x", "y", "z")}
    return out


async def _station_in_world(world: World, hw: EmulatedCanHardware, up_mm: float) -> None:
    """The station's lift, as the drive emulator moves it, carries punnets up to the grippers
    (on the robot this is mechanics, not software)."""
    while True:
        world.set_station_up(hw.station_position_mm() >= up_mm - STATION_UP_TOLERANCE_MM)
        await asyncio.sleep(0.02)


def _args(db: Path) -> argparse.Namespace:
    return argparse.Namespace(
        db=str(db), resume=False, record=None, arms=None, order=None, max_areas=None
    )


async def test_under_the_console_the_real_robot_waits_for_start_and_stops_safely(tmp_path):
    db = tmp_path / "real.sqlite"
    served: list = []
    seen: list[RunState] = []

    async def operator(coordinator) -> None:
        await asyncio.sleep(1.0)  # an operator looks before pressing Start
        seen.append(coordinator.tracker.run_state)
        coordinator.submit(Command(CommandKind.START, source="console:test"))
        deadline = asyncio.get_running_loop().time() + RUNNING_WITHIN_S
        while coordinator.tracker.run_state is not RunState.RUNNING:
            state = coordinator.tracker.run_state
            if state not in (RunState.IDLE, RunState.STARTING) or (
                asyncio.get_running_loop().time() > deadline
            ):
                seen.append(f"{state}: {coordinator.tracker.message}")
                break
            await asyncio.sleep(0.1)
        else:
            seen.append(RunState.RUNNING)
        coordinator.request_shutdown("stopped by the test")

    @contextlib.asynccontextmanager
    async def serve(coordinator, clock, tmap, scene_source):
        """The console's part: it serves while the controller runs, the operator commands."""
        served.append((tmap.name, scene_source))
        task = asyncio.create_task(operator(coordinator))
        try:
            yield
        finally:
            await task

    async with _emulated_robot(tmp_path) as config:
        code = await asyncio.wait_for(run_real(config, _args(db), serve), 120.0)
    assert served == [("paper_tunnel", None)]
    assert seen == [RunState.IDLE, RunState.RUNNING]  # nothing moved before Start
    assert code == 0
    (run,) = db_rows(db, "SELECT status, stop_reason FROM runs")
    assert (run["status"], run["stop_reason"]) == ("stopped", "stopped by the test")
