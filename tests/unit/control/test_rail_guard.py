"""The collision lock: the primary/secondary rule of section 6.3 in the two workers' hands."""

import asyncio

import pytest

from harvestbot.control.rail_guard import RailGuard
from harvestbot.core.errors import SafetyError
from harvestbot.core.types import ArmId

LIMITS = {ArmId.ARM1: (0.0, 900.0), ArmId.ARM2: (300.0, 1200.0)}


def guard() -> RailGuard:
    g = RailGuard(300.0, LIMITS, reserve_mm=50.0)
    g.place(ArmId.ARM1, 0.0)
    g.place(ArmId.ARM2, 1200.0)
    return g


async def no_retreat(_x: float) -> None:
    raise AssertionError("should not retreat")


async def test_far_apart_moves_proceed_at_once():
    g = guard()
    await asyncio.wait_for(g.request(ArmId.ARM1, 0, 200, picking=True, retreat=no_retreat), 1)
    await asyncio.wait_for(g.request(ArmId.ARM2, 1200, 800, picking=True, retreat=no_retreat), 1)
    assert g.waits == 0


async def test_primary_waits_for_a_picking_secondary_then_proceeds():
    g = guard()
    await g.request(ArmId.ARM2, 1200, 600, picking=True, retreat=no_retreat)
    primary = asyncio.create_task(g.request(ArmId.ARM1, 0, 450, picking=True, retreat=no_retreat))
    await asyncio.sleep(0.01)
    assert not primary.done()  # the secondary's pick is not interrupted
    await g.arrived(ArmId.ARM2, 1100.0)  # secondary finished and moved away
    await asyncio.wait_for(primary, 1)
    assert g.waits >= 1


async def secondary_makes_way(secondary_x: float, primary_to: float, secondary_to: float):
    """An idle secondary at ``secondary_x`` asks for ``secondary_to`` while the primary waits to
    go to ``primary_to``; returns the retreats the secondary was told to make once the primary
    got its move (the secondary itself then waits until the primary has left)."""
    g = guard()
    await g.arrived(ArmId.ARM2, secondary_x)
    retreats: list[float] = []

    async def retreat(x: float) -> None:
        retreats.append(x)

    primary = asyncio.create_task(
        g.request(ArmId.ARM1, 0, primary_to, picking=True, retreat=no_retreat)
    )
    await asyncio.sleep(0.01)
    assert not primary.done()  # too close to the idle secondary: it waits...
    # ...until the secondary, asking for its next target, is told to retreat first.
    secondary = asyncio.create_task(
        g.request(ArmId.ARM2, secondary_x, secondary_to, picking=True, retreat=retreat)
    )
    await asyncio.wait_for(primary, 1)
    assert not secondary.done()  # it holds at the safe x while the primary picks
    await g.arrived(ArmId.ARM1, 100.0)
    await asyncio.wait_for(secondary, 1)
    return retreats


async def test_idle_secondary_retreats_for_the_primary():
    retreats = await secondary_makes_way(700.0, 500.0, 600.0)
    assert retreats and retreats[0] >= 500 + 300


async def test_a_secondary_retreats_to_the_rails_end_when_the_margin_does_not_fit():
    # The primary claims up to 830 + 50: with both margins the secondary would need x = 1230,
    # past its 1200 mm limit; standing still at 1200 it is 320 mm from the primary's reach.
    assert await secondary_makes_way(1000.0, 830.0, 950.0) == [1200.0]


async def test_a_pick_reserving_only_its_planned_span_is_not_held_up():
    # Picking at 800 and asking for 0 -> 430: with the guard's 50 mm margins the hulls are
    # 280 mm apart (the primary waits); reserving 10 mm each (the planned paths' reach) 360 mm.
    g = guard()
    await g.request(ArmId.ARM2, 800, 800, picking=True, retreat=no_retreat)
    blocked = asyncio.create_task(g.request(ArmId.ARM1, 0, 430, picking=True, retreat=no_retreat))
    await asyncio.sleep(0.01)
    assert not blocked.done()
    blocked.cancel()
    g = guard()
    await g.request(ArmId.ARM2, 800, 800, picking=True, retreat=no_retreat, reserve_mm=10.0)
    await asyncio.wait_for(
        g.request(ArmId.ARM1, 0, 430, picking=True, retreat=no_retreat, reserve_mm=10.0), 1
    )
    assert g.waits == 0


async def test_a_holding_secondary_keeps_the_margin_it_asked_with():
    # An idle secondary safe where it stands holds there; the hold must carry the margin its
    # decision assumed, or the primary would see it too close, wait, wake it, and so on forever.
    g = guard()
    await g.request(ArmId.ARM1, 0, 300, picking=True, retreat=no_retreat)
    await g.arrived(ArmId.ARM2, 670.0, reserve_mm=0.0)
    holding = asyncio.create_task(
        g.request(ArmId.ARM2, 670, 560, picking=True, retreat=no_retreat, reserve_mm=10.0)
    )
    await asyncio.sleep(0.01)
    assert not holding.done()
    lo, hi = g._state[ArmId.ARM2].hull()
    assert (lo, hi) == (660.0, 680.0)
    waits = g.waits
    await asyncio.sleep(0.01)
    assert g.waits == waits  # nothing changed, so nobody was woken to decide again
    await g.arrived(ArmId.ARM1, 0.0, reserve_mm=0.0)
    await asyncio.wait_for(holding, 1)


async def test_move_away_needs_no_permission_but_must_be_away():
    g = guard()
    await g.request(ArmId.ARM1, 0, 500, picking=True, retreat=no_retreat)
    await asyncio.wait_for(g.move_away(ArmId.ARM2, 1000, 1200), 1)
    with pytest.raises(SafetyError, match="not away"):
        await g.move_away(ArmId.ARM2, 1000, 900)


def _status(arm: ArmId, x: float, *, age_s: float = 0.0, stale: bool = False, t: float = 10.0):
    from harvestbot.core.geometry import Vec3
    from harvestbot.core.types import ArmStatus, DeviceHealth

    health = DeviceHealth.STALE if stale else DeviceHealth.NORMAL
    return ArmStatus(arm, Vec3(x, 0, 0), 0.0, True, True, health, None, t, (age_s, 0.0, 0.0))


def test_a_fresh_gap_trips_only_inside_the_tolerance():
    from harvestbot.control.rail_guard import rail_violation

    assert rail_violation(_status(ArmId.ARM1, 100), _status(ArmId.ARM2, 390), 300.0) is None
    assert rail_violation(_status(ArmId.ARM1, 100), _status(ArmId.ARM2, 370), 300.0)


def test_a_stale_carriage_is_anywhere_it_could_have_reached_at_full_speed():
    from harvestbot.control.rail_guard import rail_violation

    one = _status(ArmId.ARM1, 100)
    # Last seen 500 mm away, 0.3 s ago: at 600 mm/s it may be 180 mm closer -> 320 mm: fine.
    assert rail_violation(one, _status(ArmId.ARM2, 600, age_s=0.3, stale=True), 300.0) is None
    # 0.35 s ago: 210 mm -> 290 mm possible: trip, naming the stale axis and its age.
    why = rail_violation(one, _status(ArmId.ARM2, 600, age_s=0.35, stale=True), 300.0)
    assert why is not None and "arm2.x 350 ms old" in why and "possibly 290 mm" in why
    # It keeps ageing after publication: the same status read 50 ms later trips too.
    later = _status(ArmId.ARM1, 100, t=10.05)
    assert rail_violation(later, _status(ArmId.ARM2, 600, age_s=0.3, stale=True), 300.0)
    # Both stale: both envelopes count.
    assert rail_violation(
        _status(ArmId.ARM1, 100, age_s=0.2, stale=True),
        _status(ArmId.ARM2, 600, age_s=0.2, stale=True),
        300.0,
    )


def test_a_stale_carriage_does_not_pass_the_set_point_its_drive_executes():
    from dataclasses import replace

    from harvestbot.control.rail_guard import rail_violation

    one = _status(ArmId.ARM1, 100)
    two = _status(ArmId.ARM2, 600, age_s=0.5, stale=True)
    assert rail_violation(one, two, 300.0)  # 300 mm possible at full speed: trips
    # Its drive was told to stop at 450 mm (a planned pick): it cannot come closer than that.
    assert rail_violation(one, replace(two, x_setpoint_mm=450.0), 300.0) is None
    assert rail_violation(one, replace(two, x_setpoint_mm=380.0), 300.0)
    # A set-point away from the other arm: it can only have gone away.
    assert rail_violation(one, replace(two, x_setpoint_mm=900.0), 300.0) is None
