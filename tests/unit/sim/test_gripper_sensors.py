"""The simulated gripper's sensors and the cut model, from the world's geometry."""

from __future__ import annotations

import statistics

import numpy as np
import pytest
from worldkit import A1, berry, come_under, lift_and_cut, move, retreat, scene

from harvestbot.core.geometry import Vec3
from harvestbot.core.ir_section import MouthGeometry, estimate_section
from harvestbot.sim.cutter import (
    CutParams,
    CutVerdict,
    calyx_position,
    crossing_point,
    cut_draw,
    judge_cut,
)
from harvestbot.sim.gripper_sensors import (
    NO_PUNNET_FILL_MM,
    Capsule,
    SensorParams,
    berry_section,
    fill_distances,
    ir_clean_distances,
    ir_distances,
    ir_noisy,
)
from harvestbot.sim.gripper_world import GripperWorld
from harvestbot.sim.scene import berry_radius_at
from harvestbot.sim.world import World

GEOM = MouthGeometry(45.0, (90.0, 210.0, 330.0), 45.0)


def _quiet_world(*berries, sunlight=150.0):  # type: ignore[no-untyped-def]
    w = World.from_scene(scene(berries, sunlight=sunlight), sensors=SensorParams(ir_noise_mm=0.0))
    w.give_punnet(A1)
    return w


def test_berry_section_follows_the_tilted_axis() -> None:
    upright = berry("u", 600.0, diameter=30.0)
    x, y, r = berry_section(upright, (600.0, 300.0, 330.0), 330.0) or (0, 0, 0)
    assert (x, y, r) == pytest.approx((600.0, 300.0, 15.0))
    assert berry_section(upright, (600.0, 300.0, 330.0), 400.0) is None
    assert berry_section(upright, (600.0, 300.0, 330.0), 250.0) is None
    tilted = berry("t", 600.0, diameter=30.0, tilt_deg=30.0, tilt_azimuth_deg=0.0)
    low = berry_section(tilted, (600.0, 300.0, 330.0), 320.0)
    high = berry_section(tilted, (600.0, 300.0, 330.0), 340.0)
    assert low is not None and high is not None
    assert low[0] < 600.0 < high[0]  # the sections drift towards the tilt as the plane climbs


def test_ir_distances_of_a_centred_section_and_of_a_leaf() -> None:
    rng = np.random.default_rng(0)
    d = ir_distances([(0.0, 0.0, 15.0)], [], GEOM, rng, 0.0)
    assert d == pytest.approx((7.5, 7.5, 7.5))
    assert ir_distances([], [], GEOM, rng, 0.0) == (None, None, None)
    # A leaf across the mouth along x: the sensor at 90 deg (on +y) sees it 22.5 - 1 mm away.
    leaf = Capsule(-40.0, 0.0, 40.0, 0.0, 1.0)
    d0, _, _ = ir_distances([], [leaf], GEOM, rng, 0.0)
    assert d0 == pytest.approx(21.5, abs=0.5)
    noisy = [ir_distances([(0.0, 0.0, 15.0)], [], GEOM, rng, 0.5)[0] for _ in range(400)]
    assert statistics.pstdev([v for v in noisy if v is not None]) == pytest.approx(0.5, rel=0.2)


def test_ir_distances_are_the_noisy_reading_of_the_clean_ones() -> None:
    sections, leaves = [(5.0, 0.0, 12.0)], [Capsule(-40.0, 20.0, 40.0, 20.0, 1.0)]
    clean = ir_clean_distances(sections, leaves, GEOM)
    assert clean == ir_distances(sections, leaves, GEOM, np.random.default_rng(0), 0.0)
    noisy = ir_distances(sections, leaves, GEOM, np.random.default_rng(7), 0.5)
    assert noisy == ir_noisy(clean, GEOM, np.random.default_rng(7), 0.5) != clean


def test_the_ir_sensors_see_the_berry_only_while_the_mouth_passes_it() -> None:
    b = berry("b1", 600.0, diameter=32.0)
    w = _quiet_world(b)
    come_under(w, A1, 603.0, 300.0, 280.0)
    assert w.ir_distances_mm(A1) == (None, None, None)  # below the tip
    move(w, A1, Vec3(603.0, 300.0, 330.0), 60.0)
    est = estimate_section(w.ir_distances_mm(A1), w.mouth)
    assert est is not None
    assert est.diameter_mm == pytest.approx(32.0, abs=0.5)
    truth = w.ground_truth_berry("b1").center_arm_mm
    gx, gy = truth.x - 603.0, truth.y - 300.0
    assert est.centroid_mm == pytest.approx((gx, gy), abs=0.5)
    z_lower = 330.0 - 10.0
    move(w, A1, Vec3(603.0, 300.0, z_lower), 60.0)
    low = estimate_section(w.ir_distances_mm(A1), w.mouth)
    assert low is not None
    assert low.diameter_mm == pytest.approx(2 * berry_radius_at(b, -10.0), abs=0.5)
    move(w, A1, Vec3(603.0, 300.0, 330.0 + 0.4 * b.length_mm + 1.0), 60.0)
    assert w.ir_distances_mm(A1) == (None, None, None)  # above the calyx: only the stalk


def test_repeated_ir_readings_between_steps_are_what_the_geometry_says() -> None:
    """The world keeps what the IR sensors see until it steps or loses a berry: a first reading
    and a repeat at the same instant are both the reading of the mouth's current sections."""
    w = _quiet_world(berry("b1", 600.0, diameter=32.0))

    def from_sections() -> tuple[float | None, float | None, float | None]:
        sections = [(x, y, r) for _, x, y, r in w.mouth_sections(A1)]
        rng = np.random.default_rng(0)
        return ir_distances(sections, [], w.mouth, rng, 0.0, w.sensors.ir_min_radius_mm)

    come_under(w, A1, 603.0, 300.0, 300.0)
    seen = []
    for z in range(300, 352, 3):
        move(w, A1, Vec3(603.0, 300.0, float(z)), 60.0)
        first = w.ir_distances_mm(A1)
        assert w.ir_distances_mm(A1) == first == from_sections()
        seen.append(first != (None, None, None))
    assert any(seen) and not all(seen)  # the sections changed from step to step
    move(w, A1, Vec3(603.0, 300.0, 361.0), 60.0)
    assert w.on_cut(A1).severed == ("b1",)
    assert w.ir_distances_mm(A1) == from_sections() == (None, None, None)


def test_repeated_noisy_ir_readings_draw_fresh_noise() -> None:
    """The world keeps the noise-free distances between steps, not the readings: each read of
    the same instant draws its own noise around them."""
    w = World.from_scene(scene([berry("b1", 600.0, diameter=32.0)]))
    w.give_punnet(A1)
    come_under(w, A1, 603.0, 300.0, 300.0)
    move(w, A1, Vec3(603.0, 300.0, 330.0), 60.0)
    first, second = w.ir_distances_mm(A1), w.ir_distances_mm(A1)
    assert all(d is not None for d in first) and first != second
    assert w.ir_distances_mm(A1, noise=False) == w.ir_distances_mm(A1, noise=False)


def test_fill_sensors_follow_the_punnet() -> None:
    rng = np.random.default_rng(1)
    kw = {"empty_mm": 90.0, "full_mm": 30.0, "capacity_g": 250.0, "rng": rng, "noise_mm": 0.0}
    assert fill_distances(0.0, attached=True, **kw) == (90.0, 90.0)  # type: ignore[arg-type]
    assert fill_distances(125.0, attached=True, **kw) == (60.0, 60.0)  # type: ignore[arg-type]
    no = fill_distances(0.0, attached=False, **kw)  # type: ignore[arg-type]
    assert no == (NO_PUNNET_FILL_MM, NO_PUNNET_FILL_MM)
    w = World.from_scene(scene([berry("b1", 600.0)]), sensors=SensorParams(fill_noise_mm=0.0))
    assert w.fill_distances_mm(A1) == (NO_PUNNET_FILL_MM, NO_PUNNET_FILL_MM)
    w.give_punnet(A1)
    assert w.fill_distances_mm(A1) == (90.0, 90.0)
    lift_and_cut(w, A1, 600.0, 300.0, 290.0, 361.0)
    fill_g = w.punnet(A1).fill_g  # type: ignore[union-attr]
    left, right = w.fill_distances_mm(A1)
    assert left == right == pytest.approx(90.0 - 60.0 * fill_g / 250.0)


def test_sunlight_reading_follows_the_scene_light() -> None:
    for level in (20.0, 300.0):
        w = World.from_scene(scene([berry("b1", 600.0)], sunlight=level), seed=3)
        readings = [w.sunlight(A1) for _ in range(300)]
        assert statistics.fmean(readings) == pytest.approx(level, rel=0.02, abs=0.5)
        assert statistics.pstdev(readings) > 0.0


def test_world_gripper_is_a_gripper_world() -> None:
    w = _quiet_world(berry("b1", 600.0))
    gw = w.gripper_world(A1)
    assert isinstance(gw, GripperWorld)
    assert gw.punnet_attached()
    come_under(w, A1, 600.0, 300.0, 290.0)
    move(w, A1, Vec3(600.0, 300.0, 330.0), 60.0)
    assert all(d is not None for d in gw.ir_distances_mm())
    move(w, A1, Vec3(600.0, 300.0, 361.0), 60.0)
    gw.on_fingers(False)
    assert not w.fingers_open(A1)
    assert gw.on_cut() is True
    assert gw.last_cut is not None and gw.last_cut.severed == ("b1",)
    assert gw.ir_distances_mm() == (None, None, None)  # verification: the mouth is empty
    assert gw.on_cut() is False  # nothing left to cut
    retreat(w, A1)


def test_cut_model_verdicts() -> None:
    p = CutParams()
    path = [(0.0, 0.0, 100.0), (0.0, 60.0, 220.0)]
    assert crossing_point(path, 160.0) == pytest.approx((0.0, 30.0))
    assert crossing_point(path, 90.0) is None
    assert judge_cut(path, (0.0, 0.0), 90.0, 0.5, p) == (CutVerdict.CALYX_ABOVE_CUTTER, None)
    v, off = judge_cut(path, (0.0, 0.0), 120.0, 0.5, p)
    assert v is CutVerdict.SEVERED and off == pytest.approx(10.0)
    v, off = judge_cut(path, (0.0, 0.0), 145.0, 0.5, p)  # 22.5 mm back: beyond the blade
    assert v is CutVerdict.PEDUNCLE_OUTSIDE_BLADE and off == pytest.approx(22.5)
    assert judge_cut(path, (0.0, 0.0), 120.0, 0.001, p)[0] is CutVerdict.PHYSICAL_FAILURE
    spec = berry("b", 600.0, tilt_deg=0.0)
    assert calyx_position(spec, (600.0, 300.0, 330.0)) == pytest.approx(
        (600.0, 300.0, 330.0 + 0.4 * spec.length_mm)
    )


def test_cut_draws_are_reproducible_and_rare() -> None:
    assert cut_draw(7, "p1-b1", 0) == cut_draw(7, "p1-b1", 0)
    assert cut_draw(7, "p1-b1", 0) != cut_draw(7, "p1-b1", 1)
    draws = [cut_draw(7, f"b{i}", 0) for i in range(4000)]
    failures = sum(d < CutParams().failure_rate for d in draws) / len(draws)
    assert failures == pytest.approx(0.01, abs=0.005)


def test_sections_narrower_than_the_ir_spot_are_not_seen() -> None:
    rng = np.random.default_rng(0)
    assert ir_distances([(0.0, 0.0, 1.5)], [], GEOM, rng, 0.0, 2.0) == (None, None, None)
    assert ir_distances([(0.0, 0.0, 2.5)], [], GEOM, rng, 0.0, 2.0) == pytest.approx(
        (20.0, 20.0, 20.0)
    )
