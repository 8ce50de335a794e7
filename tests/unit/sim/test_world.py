"""The world: segments, frames, grippers and time, punnets and the station, renderer inputs."""

from __future__ import annotations

import pytest
from worldkit import A1, LOW_Z_MM, berry, lift_and_cut, move, retreat, scene

from harvestbot.core.clock import VirtualClock
from harvestbot.core.errors import ConfigurationError, HarvestbotError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId
from harvestbot.sim.scene import TableSpec
from harvestbot.sim.scenegen import generate_row, generate_type_scene
from harvestbot.sim.world import World, WorldError

A2 = ArmId.ARM2


def test_segments_are_laid_end_to_end_and_ids_are_qualified() -> None:
    s1 = scene([berry("b1", 600.0)], name="one")
    s2 = scene([berry("b1", 300.0)], name="two")
    w = World([[s1, s2]])
    assert w.berry_ids() == ["r0s0/b1", "r0s1/b1"]
    assert w.row_length_mm() == 2400.0
    assert w.berry_center_mm("r0s1/b1").x == pytest.approx(1200.0 + 300.0)
    truth = w.ground_truth_berry("r0s1/b1")
    assert truth.scene_id == "b1" and truth.segment == 1
    # One scene alone keeps the scene's own ids.
    assert World.from_scene(s1).berry_ids() == ["b1"]


def test_row_frame_and_arm_frame_differ_by_the_base_offset() -> None:
    w = World.from_scene(generate_row(3000.0, 2), seed=2)
    bid = w.berry_ids()[0]
    row_c = w.ground_truth_berry(bid).center_mm
    w.set_base(800.0)
    truth = w.ground_truth_berry(bid)
    assert truth.center_arm_mm.x == pytest.approx(row_c.x - 800.0)
    assert w.arm_to_row(Vec3(10.0, 0.0, 0.0)).x == 810.0
    assert w.nearest_berry(truth.center_arm_mm) == bid


def test_render_inputs_follow_the_segment_in_front_of_the_camera() -> None:
    s1 = scene([berry("a", 600.0)], name="one")
    s2 = scene([berry("b", 500.0)], name="two")
    w = World([[s1, s2]])
    w.give_punnet(A1)
    inputs = w.render_inputs()
    assert inputs.scene is s1 and inputs.base_x_mm == 0.0
    assert set(inputs.berry_positions) == {"a"}
    assert inputs.berry_positions["a"].x == pytest.approx(600.0)
    assert len(inputs.occluders) == 4  # two boxes per arm
    lift_and_cut(w, A1, 600.0, 300.0, 290.0, 361.0)
    assert w.render_inputs().hidden == frozenset({"a"})
    w.set_base(1200.0)  # the camera (arm x 600) now looks at the second segment
    inputs = w.render_inputs()
    assert inputs.scene is s2 and inputs.base_x_mm == pytest.approx(0.0)
    assert inputs.berry_positions["b"].x == pytest.approx(500.0)


def test_occluders_follow_the_grippers() -> None:
    w = World.from_scene(scene([berry("a", 600.0)]))
    w.set_gripper(A2, Vec3(900.0, 200.0, 250.0))
    w.step(0.1)
    box = next(b for b in w.occluders() if b.label == "arm2-gripper")
    assert box.min_mm.x < 900.0 < box.max_mm.x
    assert box.max_mm.z == pytest.approx(250.0)


def test_a_gripper_moves_linearly_between_samples_or_follows_a_source() -> None:
    w = World.from_scene(scene([berry("a", 600.0)]))
    w.set_gripper(A1, Vec3(100.0, 0.0, 0.0))
    w.step(0.4)
    assert w.gripper_position(A1) == Vec3(100.0, 0.0, 0.0)
    w.set_gripper_source(A1, lambda t: Vec3(50.0 * t, 0.0, 0.0))
    w.advance_to(2.0)
    assert w.gripper_position(A1).x == pytest.approx(100.0)
    assert w.time_s == pytest.approx(2.0)


async def test_time_is_whole_fixed_steps_and_a_clock_drives_the_world() -> None:
    w = World.from_scene(scene([berry("a", 600.0)]))
    w.advance_to(0.0251)
    assert w.stats()["steps"] == 2  # 10 ms steps: 20 ms done, the rest waits
    clock = VirtualClock()
    cw = World.from_scene(scene([berry("a", 600.0)]), clock=clock)
    await clock.advance(1.5)
    cw.sunlight(A1)  # reading a sensor brings the world up to the clock
    assert cw.time_s == pytest.approx(1.5)


def test_two_arms_pick_in_one_world() -> None:
    w = World.from_scene(scene([berry("a", 400.0), berry("b", 800.0)]))
    w.give_punnet(A1)
    w.give_punnet(A2)
    ra = lift_and_cut(w, A1, 400.0, 300.0, 290.0, 361.0)
    retreat(w, A1)
    rb = lift_and_cut(w, A2, 800.0, 300.0, 290.0, 361.0)
    assert ra.severed == ("a",) and rb.severed == ("b",)
    assert w.punnet(A1).berries == ["a"]  # type: ignore[union-attr]
    assert w.punnet(A2).berries == ["b"]  # type: ignore[union-attr]
    assert [c.arm for c in w.cuts] == [A1, A2]


def test_punnets_come_from_and_go_back_to_the_station() -> None:
    w = World.from_scene(scene([berry("a", 600.0)]))
    gw = w.gripper_world(A1)
    pick = w.station_pick_point(A1)
    gw.on_clamps(True)
    gw.on_clamps(False)  # at the station but it is down: nothing to grip
    assert not gw.punnet_attached()
    w.set_station_up(True)
    move(w, A1, pick + Vec3(200.0, 0.0, 0.0), 300.0)
    gw.on_clamps(True)
    gw.on_clamps(False)  # away from the station
    assert not gw.punnet_attached()
    move(w, A1, pick, 300.0)
    gw.on_clamps(True)
    gw.on_clamps(False)
    assert gw.punnet_attached()
    assert w.station_empty == w.config.punnet_station.capacity_punnets - 1
    gw.on_clamps(True)  # released at the station: it keeps the (full) punnet
    assert not gw.punnet_attached() and len(w.station_full) == 1


def test_a_berry_cut_without_a_punnet_falls_to_the_ground() -> None:
    w = World.from_scene(scene([berry("a", 600.0)]))
    rec = lift_and_cut(w, A1, 600.0, 300.0, 290.0, 361.0)
    assert rec.severed == ("a",) and not rec.into_punnet
    assert w.ground == ["a"] and not w.ground_truth_berry("a").in_punnet


def test_ground_truth_and_targets_of_a_type_scene() -> None:
    sc = generate_type_scene("B", 5)
    w = World.from_scene(sc, seed=5)
    assert w.target_ids() == [b.id for b in sc.targets()]
    t = w.ground_truth_berry(w.target_ids()[0])
    assert t.ripe and t.target and not t.picked and t.in_mouth_of is None
    assert t.center_mm == Vec3(*sc.berry(t.id).center_mm)
    snap = w.snapshot_positions()
    assert set(snap) == set(w.berry_ids())


def test_bad_requests_name_what_is_wrong() -> None:
    w = World.from_scene(scene([berry("a", 600.0)]))
    with pytest.raises(WorldError, match="no berry 'zz'"):
        w.ground_truth_berry("zz")
    with pytest.raises(WorldError, match="no row 3"):
        w.set_base(0.0, row=3)
    with pytest.raises(ConfigurationError):
        World([])
    assert issubclass(WorldError, HarvestbotError)
    wide = scene([berry("a", 600.0)]).model_copy(update={"table": TableSpec(x_end_mm=900.0)})
    assert World.from_scene(wide).row_length_mm() == 900.0


def test_rows_are_built_when_first_used_and_each_has_its_own_frame() -> None:
    w = World([[scene([berry("a", 600.0)], name="r0")], [scene([berry("a", 300.0)], name="r1")]])
    assert w.rows == 2 and w.berry_ids(row=1) == ["r1s0/a"]
    assert w.berry_ids() == ["r0s0/a", "r1s0/a"]
    w.set_base(100.0, row=1)
    assert w.ground_truth_berry("r1s0/a").center_arm_mm.x == pytest.approx(200.0)
    w.give_punnet(A1)
    rec = lift_and_cut(w, A1, 200.0, 300.0, 290.0, 361.0)
    assert rec.severed == ("r1s0/a",)
    assert not w.ground_truth_berry("r0s0/a").picked


def test_a_source_of_now_is_swept_between_syncs_not_jumped() -> None:
    w = World.from_scene(scene([berry("a", 600.0)]))
    move(w, A1, Vec3(500.0, 300.0, LOW_Z_MM), 600.0)
    move(w, A1, Vec3(500.0, 300.0, 335.0), 600.0)
    now = {"p": Vec3(500.0, 300.0, 335.0)}
    w.set_gripper_source(A1, lambda _t: now["p"])  # knows only where the arm is now
    now["p"] = Vec3(700.0, 300.0, 335.0)
    w.advance_to(w.time_s + 1.0)  # one sync after the whole move
    assert w.gripper_position(A1).x == pytest.approx(700.0)
    # The fingers swept through the berry: it was pushed, and it still swings.
    assert w.ground_truth_berry("a").displacement_mm > 5.0
