"""The Platform contract, run on every implementation: the simulated base, and the rosbridge
driver against the rosbridge emulator (velocity commands and goal mode).

Time is a ScaledClock (20x) because the rosbridge rig moves real frames over a real websocket;
tolerances allow for the few milliseconds that odometry lags behind.
"""

import asyncio
import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import pytest

from harvestbot.config import RobotConfig
from harvestbot.config.models import PlatformConfig
from harvestbot.control.navigator import Navigator
from harvestbot.core.clock import ScaledClock
from harvestbot.core.errors import DeviceError
from harvestbot.core.types import BasePose
from harvestbot.devices import Platform
from harvestbot.drivers.platform import LinkState, RosbridgePlatform
from harvestbot.drivers.platform import messages as m
from harvestbot.navigation import load_map
from harvestbot.sim.base import SimBase
from harvestbot.sim.rosbridge_emulator import RosbridgeEmulator

PAPER_MAP = load_map(
    Path(__file__).resolve().parents[2] / "fixtures" / "maps" / "paper_tunnel.yaml"
)
#: Simulated seconds per real second in these tests.
SPEED_UP = 20.0
#: Position tolerance at the goal: the goal tolerance plus odometry lag over the wire.
ARRIVE_TOL_M = 0.08
NORTH = math.pi / 2


@dataclass
class Rig:
    platform: Platform
    world: SimBase  # the simulated vehicle: true pose, obstacles
    clock: ScaledClock
    config: PlatformConfig
    emulator: RosbridgeEmulator | None = None


def config(**kw) -> PlatformConfig:
    # A watchdog generous enough for a loaded 2-core machine at 20x (2 s sim = 100 ms real).
    return PlatformConfig(watchdog_s=2.0, **kw)


@pytest.fixture(params=["sim", "rosbridge-cmd_vel", "rosbridge-goal"])
async def rig(request):
    clock = ScaledClock(SPEED_UP)
    start = BasePose(0.0, 0.0, NORTH)
    if request.param == "sim":
        cfg = config()
        base = SimBase(cfg, clock, start)
        yield Rig(base, base, clock, cfg)
        return
    cfg = config(drive_mode=request.param.split("-")[1])
    emulator = RosbridgeEmulator(cfg, clock, start)
    await emulator.start()
    driver = RosbridgePlatform(cfg, clock, url=emulator.url)
    try:
        await driver.connect()
        yield Rig(driver, emulator.base, clock, cfg, emulator)
    finally:
        await driver.close()
        await emulator.close()


async def sim_sleep(rig: Rig, seconds: float) -> None:
    await rig.clock.sleep(seconds)


def near(p: BasePose, x: float, y: float, tol: float = ARRIVE_TOL_M) -> bool:
    return math.hypot(p.x_m - x, p.y_m - y) <= tol


async def test_the_base_implements_the_protocol(rig):
    assert isinstance(rig.platform, Platform)
    p = rig.platform.pose()
    assert near(p, 0.0, 0.0) and rig.platform.obstacle is False


@pytest.mark.parametrize(
    ("action", "goal"),
    [("forward", (0.0, 2.0)), ("sideways", (1.6, 0.0)), ("reverse", (0.0, -1.5))],
)
async def test_drive_to_reaches_the_goal_with_each_action(rig, action, goal):
    await asyncio.wait_for(
        rig.platform.drive_to(BasePose(goal[0], goal[1], NORTH), action, 0.4), 30 / SPEED_UP * 10
    )
    await sim_sleep(rig, 0.3)  # let the last odometry arrive
    assert near(rig.platform.pose(), *goal)
    assert near(rig.world.pose(), *goal)
    assert abs(rig.world.speed_m_s) < 1e-9
    if action != "free":
        # Forward/sideways/reverse keep the body along the row (heading north, within a few deg).
        heading_err = math.atan2(math.sin(rig.world.pose().yaw_rad - NORTH), 1.0)
        assert abs(heading_err) < math.radians(5) or action == "sideways"


async def test_odometry_follows_the_drive(rig):
    task = asyncio.create_task(rig.platform.drive_to(BasePose(0.0, 3.0, NORTH), "forward", 0.5))
    ys = []
    while not task.done():
        ys.append(rig.platform.pose().y_m)
        await sim_sleep(rig, 0.5)
    await task
    assert len(ys) >= 5
    assert all(b >= a - 0.01 for a, b in itertools.pairwise(ys))


async def test_an_obstacle_ahead_stops_and_waits_on_a_waypoint_edge(rig):
    oid = rig.world.inject_obstacle(0.0, 2.2)
    task = asyncio.create_task(rig.platform.drive_to(BasePose(0.0, 3.0, NORTH), "forward", 0.5))
    await sim_sleep(rig, 8.0)
    assert not task.done()
    assert rig.platform.obstacle is True
    assert rig.world.pose().y_m < 2.2 - 0.3  # stopped short, did not go round
    assert abs(rig.world.pose().x_m) < 0.05
    rig.world.remove_obstacle(oid)
    await asyncio.wait_for(task, 10.0)
    await sim_sleep(rig, 0.3)
    assert near(rig.platform.pose(), 0.0, 3.0)
    assert rig.platform.obstacle is False


async def test_cancelling_a_drive_halts_the_base(rig):
    task = asyncio.create_task(rig.platform.drive_to(BasePose(0.0, 20.0, NORTH), "forward", 0.5))
    await sim_sleep(rig, 4.0)
    assert rig.world.pose().y_m > 0.3
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    await sim_sleep(rig, 0.5)
    before = rig.world.pose()
    await sim_sleep(rig, 3.0)
    after = rig.world.pose()
    assert math.hypot(after.x_m - before.x_m, after.y_m - before.y_m) < 0.02


async def test_stop_halts_a_drive_in_progress(rig):
    task = asyncio.create_task(rig.platform.drive_to(BasePose(0.0, 20.0, NORTH), "forward", 0.5))
    await sim_sleep(rig, 4.0)
    await rig.platform.stop()
    with pytest.raises(DeviceError, match="stopped while driving"):
        await asyncio.wait_for(task, 5.0)
    await sim_sleep(rig, 0.5)
    before = rig.world.pose()
    await sim_sleep(rig, 3.0)
    assert abs(rig.world.pose().y_m - before.y_m) < 0.02


async def test_bad_requests_are_refused(rig):
    with pytest.raises(DeviceError, match="unknown action 'fly'"):
        await rig.platform.drive_to(BasePose(1, 1, 0), "fly", 0.5)
    with pytest.raises(DeviceError, match="speed"):
        await rig.platform.drive_to(BasePose(1, 1, 0), "forward", 0.0)


# -- rosbridge only ---------------------------------------------------------------------------


@pytest.fixture
async def link():
    clock = ScaledClock(SPEED_UP)
    cfg = config(
        cmd_vel_topic="/thorvald/cmd_vel",
        odom_topic="/thorvald/odom",
        obstacle_topic="/scanner/stop",
    )
    emulator = RosbridgeEmulator(cfg, clock, BasePose(0.0, 0.0, NORTH))
    await emulator.start()
    driver = RosbridgePlatform(cfg, clock, url=emulator.url)
    await driver.connect()
    try:
        yield driver, emulator, clock
    finally:
        await driver.close()
        await emulator.close()


async def test_the_driver_uses_the_configured_topics_and_types(link):
    driver, emulator, clock = link
    setup = emulator.received[:4]
    assert {(f["op"], f["topic"], f["type"]) for f in setup} == {
        ("advertise", "/thorvald/cmd_vel", "geometry_msgs/Twist"),
        ("advertise", "/topological_navigation/goal", "geometry_msgs/PoseStamped"),
        ("subscribe", "/thorvald/odom", "nav_msgs/Odometry"),
        ("subscribe", "/scanner/stop", "std_msgs/Bool"),
    }
    await driver.drive_to(BasePose(0.0, 1.0, NORTH), "forward", 0.5)
    await clock.sleep(0.5)  # the last frame reaches the emulator
    twists = [f for f in emulator.received if f["op"] == "publish"]
    assert twists and all(f["topic"] == "/thorvald/cmd_vel" for f in twists)
    assert twists[-1]["msg"] == m.twist(0.0, 0.0, 0.0)  # it ends by halting


async def test_a_dropped_link_halts_the_base_and_fails_the_drive(link):
    driver, emulator, clock = link
    driver.config = driver.config.model_copy(update={"link_outage_s": 0.0})  # no riding out
    task = asyncio.create_task(driver.drive_to(BasePose(0.0, 20.0, NORTH), "forward", 0.5))
    await clock.sleep(3.0)
    assert emulator.base.speed_m_s > 0.1
    await emulator.drop_clients()
    with pytest.raises(DeviceError, match="link to rosbridge lost"):
        await asyncio.wait_for(task, 5.0)
    assert driver.state is LinkState.LOST
    await clock.sleep(0.5)
    assert emulator.base.speed_m_s == 0.0
    with pytest.raises(DeviceError, match="link to rosbridge lost"):
        await driver.drive_to(BasePose(0.0, 0.0, NORTH), "forward", 0.5)


async def test_a_silent_link_trips_the_watchdog_and_the_base_halts(link):
    driver, emulator, clock = link
    driver.config = driver.config.model_copy(update={"link_outage_s": 0.0})  # no riding out
    task = asyncio.create_task(driver.drive_to(BasePose(0.0, 20.0, NORTH), "forward", 0.5))
    await clock.sleep(3.0)
    emulator.pause_odometry()
    t0 = clock.now()
    with pytest.raises(DeviceError, match="no odometry for"):
        await asyncio.wait_for(task, 5.0)
    # Silence counts from the last odometry, one period or so before the pause.
    assert clock.now() - t0 >= driver.config.watchdog_s - 3 * driver.config.control_period_s
    # The driver sent its last Twist (zero); either way the base's cmd_vel timeout stops it.
    await clock.sleep(driver.config.watchdog_s + 0.5)
    assert emulator.base.speed_m_s == 0.0


async def test_a_dropped_link_is_ridden_out_and_the_drive_reaches_its_goal(link):
    driver, emulator, clock = link
    goal = BasePose(0.0, 4.0, NORTH)
    task = asyncio.create_task(driver.drive_to(goal, "forward", 0.5))
    await clock.sleep(2.0)
    await emulator.drop_clients()
    await asyncio.wait_for(task, 30.0)  # reconnected and drove on
    p = driver.pose()
    assert abs(p.y_m - goal.y_m) <= driver.config.goal_tolerance_m
    assert driver.reconnects == 1 and driver.link_losses == 1
    assert driver.fault_counters()[("base", "link_lost")] == 1


async def test_a_link_that_stays_gone_fails_the_drive_after_the_outage_time(link):
    driver, emulator, clock = link
    driver.config = driver.config.model_copy(update={"link_outage_s": 3.0})
    task = asyncio.create_task(driver.drive_to(BasePose(0.0, 20.0, NORTH), "forward", 0.5))
    await clock.sleep(2.0)
    emulator.pause_odometry()  # silent for good: every reconnect waits for odometry in vain
    with pytest.raises(DeviceError, match=r"not back within 3 s \(platform.link_outage_s\)"):
        await asyncio.wait_for(task, 60.0)
    await clock.sleep(driver.config.watchdog_s + 0.5)
    assert emulator.base.speed_m_s == 0.0


async def test_a_type_mismatch_is_refused_at_connect():
    clock = ScaledClock(SPEED_UP)
    emulator = RosbridgeEmulator(config(), clock)
    await emulator.start()
    driver = RosbridgePlatform(config(odom_type="nav_msgs/msg/Odometry"), clock, url=emulator.url)
    try:
        with pytest.raises(DeviceError, match="rosbridge refused the set-up"):
            await driver.connect()
    finally:
        await driver.close()
        await emulator.close()


async def test_no_endpoint_is_a_clear_error():
    clock = ScaledClock(SPEED_UP)
    driver = RosbridgePlatform(config(connect_timeout_s=0.5), clock, url="ws://127.0.0.1:9")
    with pytest.raises(DeviceError, match=r"cannot reach rosbridge at ws://127.0.0.1:9"):
        await driver.connect()


def test_messages_round_trip():
    pose = BasePose(1.5, -2.0, 0.7)
    odom = m.odometry(pose, 0.1, 0.0, 0.0, 12.25)
    back = m.parse_pose(odom)
    assert (back.x_m, back.y_m) == (1.5, -2.0) and back.yaw_rad == pytest.approx(0.7)
    assert odom["header"]["stamp"]["secs"] == 12 and odom["header"]["stamp"]["nanosec"] == 250e6
    assert m.parse_pose(m.pose_stamped(pose, 0.0)).yaw_rad == pytest.approx(0.7)
    assert m.parse_twist(m.twist(0.2, -0.1, 0.3)) == (0.2, -0.1, 0.3)
    assert m.decode(m.encode(m.subscribe("/a", "std_msgs/Bool")))["op"] == "subscribe"
    with pytest.raises(DeviceError, match="not JSON"):
        m.decode("{")
    with pytest.raises(DeviceError, match="malformed Bool"):
        m.parse_bool({"data": "yes"})


async def test_the_navigator_drives_a_route_over_the_real_driver(link):
    """The navigator's stop-and-wait works the same over rosbridge as on the simulated base."""
    driver, emulator, clock = link
    tmap = PAPER_MAP
    config = RobotConfig(platform=driver.config)
    # The emulated base starts at (0, 0) facing north: that is row1_south.
    nav = Navigator(driver, tmap, clock, config)
    assert nav.node == "row1_south"
    oid = emulator.inject_obstacle(0.0, 2.6)  # between row1_ia01 and row1_ia02
    kinds: list[str] = []
    nav.add_listener(lambda e: kinds.append(str(e.data["kind"])))
    task = asyncio.create_task(nav.go_to("row1_ia03"))
    await clock.sleep(10.0)
    assert not task.done() and "obstacle_wait" in kinds
    assert emulator.base.pose().y_m < 2.6 - 0.3
    emulator.remove_obstacle(oid)
    await asyncio.wait_for(task, 10.0)
    target = tmap.node("row1_ia03")
    assert near(emulator.base.pose(), target.x_m, target.y_m)
    assert kinds[-1] == "arrived" and "obstacle_clear" in kinds
