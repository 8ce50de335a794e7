"""The simulated base's four-wheel-steering kinematics on a VirtualClock."""

import asyncio
import math

import pytest

from harvestbot.config.models import PlatformConfig
from harvestbot.core.clock import VirtualClock
from harvestbot.core.errors import DeviceError
from harvestbot.core.types import BasePose
from harvestbot.planning.motion import Trapezoid
from harvestbot.sim.base import SimBase

NORTH = math.pi / 2


async def drive(clock, base, goal, action, speed):
    t0 = clock.now()
    task = asyncio.create_task(base.drive_to(goal, action, speed))
    while not task.done():
        await clock.advance(0.05)
    await task
    return clock.now() - t0


def make(**kw):
    clock = VirtualClock()
    cfg = PlatformConfig(**kw)
    return clock, cfg, SimBase(cfg, clock, BasePose(0.0, 0.0, NORTH))


async def test_a_straight_edge_takes_the_trapezoid_time_of_the_shared_motion_model():
    clock, cfg, base = make()
    took = await drive(clock, base, BasePose(0.0, 4.0, NORTH), "forward", 0.5)
    expected = Trapezoid.plan(0.0, 4000.0, 500.0, cfg.acceleration_m_s2 * 1000).duration
    assert took == pytest.approx(expected, abs=3 * cfg.control_period_s + 0.2)
    assert base.odometer_m == pytest.approx(4.0, abs=1e-6)
    assert base.pose() == BasePose(0.0, 4.0, NORTH)


async def test_sideways_needs_the_wheels_swung_through_90_degrees_first():
    clock, cfg, base = make(steer_rate_deg_s=45.0)
    took = await drive(clock, base, BasePose(1.6, 0.0, NORTH), "sideways", 0.3)
    move = Trapezoid.plan(0.0, 1600.0, 300.0, cfg.acceleration_m_s2 * 1000).duration
    assert took == pytest.approx(move + 2.0, abs=0.3)  # 90 deg at 45 deg/s = 2 s of steering
    assert all(abs(abs(a) - math.pi / 2) < 1e-6 for a in base.wheel_angles_rad)
    assert base.pose().yaw_rad == pytest.approx(NORTH)  # crabbed, did not turn


async def test_reverse_backs_up_without_turning_and_forward_turns_in_place_first():
    clock, cfg, base = make()
    await drive(clock, base, BasePose(0.0, -2.0, NORTH), "reverse", 0.2)
    assert base.pose().yaw_rad == pytest.approx(NORTH)
    assert base.wheel_angles_rad == pytest.approx((0.0, 0.0, 0.0, 0.0), abs=1e-9)
    took = await drive(clock, base, BasePose(2.0, -2.0, 0.0), "forward", 0.5)
    turn_s = 90.0 / cfg.turn_rate_deg_s
    assert took > turn_s + 2.0 / 0.5
    assert base.pose().yaw_rad == pytest.approx(0.0, abs=1e-6)


async def test_free_and_dock_end_on_the_goal_heading():
    clock, _, base = make()
    await drive(clock, base, BasePose(1.0, 1.0, math.pi), "dock", 0.1)
    assert base.pose().yaw_rad == pytest.approx(math.pi, abs=1e-6)


async def test_the_scanner_sees_only_what_is_ahead_in_the_travel_direction():
    _, _, base = make()
    ahead = base.inject_obstacle(0.0, 0.8)
    assert base.obstacle
    base.remove_obstacle(ahead)
    base.inject_obstacle(0.0, -0.8)  # behind
    base.inject_obstacle(1.5, 0.5)  # beside, clear of the body
    base.inject_obstacle(0.0, 3.0)  # beyond the range
    assert not base.obstacle
    base.clear_obstacles()
    assert not base.obstacle


async def test_commands_are_checked_and_one_drive_runs_at_a_time():
    clock, _, base = make()
    with pytest.raises(DeviceError, match="unknown action"):
        await base.drive_to(BasePose(1, 1, 0), "hover", 0.5)
    task = asyncio.create_task(base.drive_to(BasePose(0, 5, NORTH), "forward", 0.5))
    await clock.advance(0.5)
    with pytest.raises(DeviceError, match="already driving"):
        await base.drive_to(BasePose(0, 1, NORTH), "forward", 0.5)
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert base.speed_m_s == 0.0
