"""The navigator on the simulated base (VirtualClock): routes, stop-and-wait on in-row obstacles,
detours on free edges, timeouts and halting on cancellation."""

import asyncio
import math
from pathlib import Path

import pytest

from harvestbot.config import RobotConfig
from harvestbot.config.models import PlatformConfig
from harvestbot.control.navigator import Navigator, NavState
from harvestbot.core.clock import VirtualClock
from harvestbot.core.errors import DeviceTimeout, PlanningError
from harvestbot.navigation import harvest_tour, load_map
from harvestbot.sim.base import SimBase
from harvestbot.state import Event

ROOT = Path(__file__).resolve().parents[3]
MAP = load_map(ROOT / "fixtures" / "maps" / "paper_tunnel.yaml")


def make(start="station", **platform):
    config = RobotConfig(platform=PlatformConfig(**platform))
    clock = VirtualClock()
    base = SimBase(config.platform, clock, MAP.node(start).pose)
    nav = Navigator(base, MAP, clock, config)
    events: list[Event] = []
    nav.add_listener(events.append)
    return nav, base, clock, events


async def run(clock: VirtualClock, coro, step_s=0.5, limit_s=3600.0):
    """Drive ``coro`` to completion by advancing the virtual clock."""
    task = coro if isinstance(coro, asyncio.Task) else asyncio.create_task(coro)
    end = clock.now() + limit_s
    while not task.done() and clock.now() < end:
        await clock.advance(step_s)
    return await task


def at(base, name, tol=0.06):
    p, n = base.pose(), MAP.node(name)
    return math.hypot(p.x_m - n.x_m, p.y_m - n.y_m) <= tol


async def test_go_to_drives_the_route_with_each_edges_action():
    nav, base, clock, events = make()
    assert nav.node == "station"
    driven = await run(clock, nav.go_to("row3_ia04"))
    assert at(base, "row3_ia04") and nav.node == "row3_ia04"
    assert nav.progress.state is NavState.ARRIVED
    starts = [e for e in events if e.data["kind"] == "leg_start"]
    assert [e.data["edge"] for e in starts] == [leg.edge_id for leg in driven.legs]
    assert "forward" in starts[0].message and "free" in starts[1].message
    # The time is what the speeds allow: length / speed plus turning and steering.
    lower = sum(leg.length_m / nav.speed_for(leg) for leg in driven.legs)
    assert lower <= clock.now() <= lower + 60


async def test_the_whole_paper_tour_ends_back_in_the_station_reversing_in():
    nav, base, clock, _events = make()
    tour = harvest_tour(MAP, "robot_short")
    reached: list[str] = []
    for segment in tour.segments():
        await run(clock, nav.follow(segment.legs))
        if segment.stop is not None:
            assert at(base, segment.stop.node)
            reached.append(segment.stop.node)
    assert reached == [s.node for s in tour.stops]
    assert at(base, "station") and base.speed_m_s == 0.0
    assert base.odometer_m == pytest.approx(tour.length_m, rel=0.01)
    assert abs(math.sin(base.pose().yaw_rad) - 1.0) < 1e-6  # parked facing out (north)


async def test_an_in_row_obstacle_means_stop_and_wait_then_drive_on():
    nav, base, clock, events = make("row3_south")
    goal = MAP.node("row3_ia03")
    oid = base.inject_obstacle(goal.x_m, 2.0)  # in the row, between ia01 and ia02
    task = asyncio.create_task(nav.go_to("row3_ia03"))
    for _ in range(120):
        await clock.advance(0.5)
    assert not task.done()
    assert nav.progress.state is NavState.WAITING
    assert base.speed_m_s == 0.0 and base.pose().y_m < 2.0 - 0.3  # it did not go round
    x_before = base.pose().x_m
    base.remove_obstacle(oid)
    await run(clock, task)
    assert at(base, "row3_ia03") and base.pose().x_m == pytest.approx(x_before)
    kinds = [e.data["kind"] for e in events]
    assert kinds.count("obstacle_wait") == 1 and kinds.count("obstacle_clear") == 1
    cleared = next(e for e in events if e.data["kind"] == "obstacle_clear")
    assert cleared.data["waited_s"] >= 50.0


async def test_an_obstacle_that_never_clears_times_out_with_a_named_error():
    nav, base, clock, _ = make("row3_south", obstacle_wait_timeout_s=20.0)
    base.inject_obstacle(MAP.node("row3_ia01").x_m, 1.6)
    with pytest.raises(DeviceTimeout, match=r"obstacle on edge row3_ia01_row3_ia02 did not clear"):
        await run(clock, nav.go_to("row3_ia03"))
    assert nav.progress.state is NavState.FAILED and base.speed_m_s == 0.0


async def test_a_slow_edge_times_out():
    nav, base, clock, _ = make(edge_timeout_s=2.0)
    with pytest.raises(DeviceTimeout, match=r"edge station_gw_station to gw_station not driven"):
        await run(clock, nav.go_to("gw_station"))
    assert base.speed_m_s == 0.0


async def test_free_edges_go_round_an_obstacle_without_waiting():
    nav, base, clock, events = make("gw_station")
    base.inject_obstacle(-1.5, -1.5)  # on the free edge between the gateways
    await run(clock, nav.go_to("gw_tunnel"))
    assert at(base, "gw_tunnel")
    assert "obstacle_wait" not in [e.data["kind"] for e in events]
    assert base.odometer_m > 3.0 + 0.1  # the detour is longer than the straight 3 m


async def test_cancelling_halts_the_base():
    nav, base, clock, events = make()
    task = asyncio.create_task(nav.go_to("row4_north"))
    for _ in range(200):
        await clock.advance(0.25)
        if clock.now() > 15.0 and base.speed_m_s > 0.2:
            break
    assert base.speed_m_s > 0.2 and nav.progress.state is NavState.DRIVING
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert base.speed_m_s == 0.0 and not base.moving
    assert nav.progress.state is NavState.CANCELLED
    assert events[-1].data["kind"] == "cancelled"
    pose = base.pose()
    await clock.advance(5.0)
    assert base.pose() == pose


async def test_planning_problems_are_reported_before_driving():
    nav, _, _, _ = make()
    with pytest.raises(PlanningError, match="no node 'nowhere'"):
        await nav.go_to("nowhere")
    legs = harvest_tour(MAP, None).legs
    with pytest.raises(PlanningError, match="legs start at"):
        await nav.follow(legs[3:])
