"""The pushing physics: swallowing, pushing, too-big berries, swinging, tangles, determinism."""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from worldkit import A1, berry, come_under, lift_and_cut, move, retreat, scene

from harvestbot.core.geometry import Vec3
from harvestbot.core.types import FailureCause
from harvestbot.sim.cutter import CutVerdict
from harvestbot.sim.physics import (
    PhysicsParams,
    berry_volume_mm3,
    block_height,
    contact_distance,
    footprint_radius,
)
from harvestbot.sim.scene import LeafSpec, berry_radius_at
from harvestbot.sim.scenegen import generate_type_scene
from harvestbot.sim.world import World

# A berry at z 330 mm, 1.2 x 32 mm long: calyx at ~345 mm; cutting 15 mm above it.
Z_BELOW = 290.0
Z_CUT = 361.0


def _world(*berries, leaves=(), seed=0):  # type: ignore[no-untyped-def]
    w = World.from_scene(scene(berries, leaves), seed=seed)
    w.give_punnet(A1)
    return w


def test_section_helpers_follow_the_fruit_shape() -> None:
    b = berry("b", 600.0, diameter=40.0)
    assert footprint_radius(b, 5.0) == 20.0  # rim above the centre: the whole width
    assert footprint_radius(b, -10.0) == pytest.approx(berry_radius_at(b, -10.0))
    assert footprint_radius(b, -0.6 * b.length_mm - 1) == 0.0
    dz = block_height(b, 18.0)
    assert dz is not None and berry_radius_at(b, dz) == pytest.approx(18.0, abs=0.01)
    assert block_height(berry("s", 600.0, diameter=30.0), 22.5) is None
    # A 32 mm berry weighs about 17 g at 0.95 g/cm^3 (typical strawberries: 10-30 g).
    assert 12.0 < 0.95e-3 * berry_volume_mm3(berry("m", 600.0)) < 25.0
    # Two berries side by side at one height touch at the sum of their radii.
    a, c = berry("a", 600.0, diameter=30.0), berry("c", 630.0, diameter=20.0)
    assert contact_distance(a, 330.0, c, 330.0) == pytest.approx(25.0, abs=0.1)
    assert contact_distance(a, 330.0, c, 480.0) == 0.0


def test_a_berry_over_the_mouth_is_swallowed_and_fills_the_punnet() -> None:
    w = _world(berry("b1", 600.0))
    rec = lift_and_cut(w, A1, 603.0, 302.0, Z_BELOW, Z_CUT)
    assert rec.in_mouth == ("b1",)
    assert rec.severed == ("b1",) and rec.ripe_swallowed == ("b1",)
    assert rec.peduncles[0].verdict is CutVerdict.SEVERED
    assert rec.into_punnet
    truth = w.ground_truth_berry("b1")
    assert truth.picked and truth.in_punnet and truth.swallowed_by is A1
    punnet = w.punnet(A1)
    assert punnet is not None and punnet.berries == ["b1"] and punnet.fill_g > 10.0
    assert "b1" in w.render_inputs().hidden


def test_an_off_centre_berry_is_pushed_aside_not_swallowed() -> None:
    w = _world(berry("b1", 600.0))
    # Mouth centre 30 mm to the side: the berry's centre is outside the 22.5 mm mouth radius.
    rec = lift_and_cut(w, A1, 630.0, 300.0, Z_BELOW, Z_CUT)
    assert rec.in_mouth == () and rec.severed == ()
    truth = w.ground_truth_berry("b1")
    assert not truth.picked
    assert truth.center_mm.x < 600.0 - 5.0  # pushed away from the gripper (to -x)
    assert rec.pushed_mm["b1"] > 5.0


@pytest.mark.parametrize("offset_mm", [23.5, 26.0, 28.0])
def test_a_berry_whose_centre_is_just_outside_the_mouth_is_pushed_out(offset_mm: float) -> None:
    # The centre lies between the mouth's edge (22.5 mm) and the middle of the finger wall
    # (28.5 mm): the thin fingertips' outer faces deflect it outwards, whatever the wall's width.
    w = _world(berry("b1", 600.0, diameter=24.0))
    rec = lift_and_cut(w, A1, 600.0 + offset_mm, 300.0, Z_BELOW, Z_CUT)
    assert rec.in_mouth == () and rec.severed == ()
    truth = w.ground_truth_berry("b1")
    assert not truth.picked
    assert truth.center_mm.x < 600.0 - 5.0  # away from the gripper (to -x)


def test_a_berry_whose_centre_is_just_inside_the_mouth_is_drawn_in() -> None:
    w = _world(berry("b1", 600.0, diameter=24.0))
    rec = lift_and_cut(w, A1, 621.0, 300.0, Z_BELOW, Z_CUT)
    assert rec.in_mouth == ("b1",)


def test_a_berry_too_big_for_the_mouth_rides_on_the_rim_and_is_not_cut() -> None:
    w = _world(berry("big", 600.0, diameter=50.0))
    come_under(w, A1, 600.0, 300.0, 270.0)
    move(w, A1, Vec3(600.0, 300.0, 380.0), 60.0)
    truth = w.ground_truth_berry("big")
    assert truth.lift_mm > 20.0  # lifted with the gripper instead of entering the mouth
    assert truth.center_mm.z > 330.0 + 20.0
    rec = w.on_cut(A1)
    assert rec.too_big == ("big",)
    assert rec.severed == ()
    assert rec.peduncles[0].verdict is CutVerdict.CALYX_ABOVE_CUTTER
    retreat(w, A1)
    w.step(2.0)
    assert w.ground_truth_berry("big").center_mm.z == pytest.approx(330.0, abs=1.0)


def test_an_unripe_berry_inside_the_mouth_is_swallowed_with_the_target() -> None:
    target = berry("ripe", 600.0, diameter=28.0)
    green = berry("green", 608.0, 300.0, 312.0, diameter=14.0, ripeness=0.1, peduncle_mm=160.0)
    w = _world(target, green)
    rec = lift_and_cut(w, A1, 604.0, 302.0, 270.0, 352.0)
    assert set(rec.in_mouth) == {"ripe", "green"}
    assert set(rec.severed) == {"ripe", "green"}
    assert rec.unripe_swallowed == ("green",)
    assert w.ground_truth_berry("green").in_punnet


def test_the_neighbour_of_a_picked_berry_moves_swings_and_settles() -> None:
    a = berry("a", 600.0, diameter=32.0)
    b = berry("b", 633.0, diameter=32.0)  # touching (gap 1 mm): they lean on each other
    w = _world(a, b)
    w.step(1.0)
    before = w.ground_truth_berry("b").center_mm
    assert before.distance_to(Vec3(633.0, 300.0, 330.0)) < 1.0  # the scene is an equilibrium
    rec = lift_and_cut(w, A1, 600.0, 300.0, Z_BELOW, Z_CUT)
    assert rec.severed == ("a",)
    assert rec.pushed_mm["b"] > 3.0  # the fingers pushed the neighbour aside
    retreat(w, A1)
    speeds = []
    for _ in range(10):
        w.step(0.1)
        speeds.append(w.ground_truth_berry("b").speed_mm_s)
    assert max(speeds) > 5.0  # still swinging after the pick
    w.step(25.0)
    after = w.ground_truth_berry("b")
    assert after.speed_mm_s < 1.0
    # Released from its neighbour it settles where it hangs freely: closer to where a was.
    assert after.center_mm.x < before.x - 1.0
    assert after.displacement_mm > 1.5


def test_a_tangled_peduncle_drags_the_neighbour_along() -> None:
    def neighbour_shift(tangled: bool) -> float:
        target = berry("t", 600.0, tangled_with=("n",) if tangled else ())
        n = berry("n", 660.0, diameter=24.0, ripeness=0.1)
        w = _world(target, n)
        come_under(w, A1, 600.0, 300.0, 340.0)
        # Carry the berry 25 mm away from the neighbour (a localisation error being corrected).
        move(w, A1, Vec3(575.0, 300.0, 340.0), 40.0)
        shift = w.ground_truth_berry("n").center_mm.distance_to(Vec3(660.0, 300.0, 330.0))
        if tangled:
            assert w.episode(A1).ties_taut == {("t", "n")}
        return shift

    assert neighbour_shift(False) < 1.0
    assert neighbour_shift(True) > 15.0


def test_a_tangled_peduncle_pulled_aside_escapes_the_cutter() -> None:
    # The target's stalk runs to the neighbour's calyx 45 mm to the side before going up.
    target = berry("t", 600.0, tangled_with=("n",))
    n = berry("n", 645.0, 300.0, 352.0, diameter=24.0, ripeness=0.1)
    w = _world(target, n)
    rec = lift_and_cut(w, A1, 600.0, 300.0, Z_BELOW, Z_CUT)
    assert rec.in_mouth == ("t",)
    assert rec.peduncles[0].verdict is CutVerdict.PEDUNCLE_OUTSIDE_BLADE
    assert rec.severed == ()


def test_a_leaf_across_the_mouth_shelters_it_until_it_slips_off() -> None:
    leaf = LeafSpec(id="l1", center_mm=(600.0, 300.0, 295.0), size_mm=(60.0, 110.0))
    w = _world(berry("b1", 600.0), leaves=(leaf,))
    come_under(w, A1, 600.0, 300.0, 285.0)
    move(w, A1, Vec3(600.0, 300.0, 318.0), 60.0)  # the berry's tip is at about 311 mm
    ep = w.episode(A1)
    assert ep.sheltering_leaves == {"l1"}
    assert "b1" in ep.leaf_blocked
    assert w.ground_truth_berry("b1").lift_mm > 5.0  # resting on the leaf over the mouth
    assert any(d is not None for d in w.ir_distances_mm(A1))  # the IR sensors see the leaf
    # Bent 25 mm the leaf slides off the fingers; the berry drops back and enters the mouth.
    move(w, A1, Vec3(600.0, 300.0, 345.0), 60.0)
    truth = w.ground_truth_berry("b1")
    assert truth.lift_mm == 0.0 and truth.in_mouth_of is A1


def test_the_swing_period_is_the_pendulum_period() -> None:
    b = berry("b", 600.0, peduncle_mm=130.0)
    w = _world(b)
    come_under(w, A1, 640.0, 300.0, 345.0)  # fingers' outer wall beside the berry
    move(w, A1, Vec3(625.0, 300.0, 345.0), 50.0)  # push it 10 mm or so towards -x
    retreat(w, A1)
    xs, ts = [], []
    dt = w.physics.dt_s
    for _ in range(int(3.0 / dt)):
        w.step(dt)
        xs.append(w.ground_truth_berry("b").center_mm.x - 600.0)
        ts.append(w.time_s)
    ups = [ts[i] for i in range(1, len(xs)) if xs[i - 1] < 0.0 <= xs[i]]
    assert len(ups) >= 3
    period = (ups[-1] - ups[0]) / (len(ups) - 1)
    length_mm = 130.0 + 0.4 * b.length_mm
    assert period == pytest.approx(2 * math.pi * math.sqrt(length_mm / 9810.0), rel=0.05)


def _scripted_run(seed: int) -> list[tuple[float, float, float]]:
    w = World.from_scene(generate_type_scene("D", seed), seed=seed)
    w.give_punnet(A1)
    for tid in w.target_ids():
        c = w.ground_truth_berry(tid).center_arm_mm
        lift_and_cut(w, A1, c.x + 2.0, c.y - 1.0, c.z - 40.0, c.z + 40.0)
        retreat(w, A1)
    w.step(0.5)
    return [w.berry_center_mm(b).as_tuple() for b in w.berry_ids()]


def test_physics_is_deterministic_for_a_seed() -> None:
    assert _scripted_run(4) == _scripted_run(4)


def test_a_settled_plant_is_not_stepped() -> None:
    w = World.from_scene(generate_type_scene("C", 1), seed=1)
    w.step(3.0)
    before = w.stats()["slice_steps"]
    w.step(10.0)
    assert w.stats()["slice_steps"] == before  # nothing moves, no gripper near: frozen
    assert PhysicsParams().dt_s == pytest.approx(0.01)


def test_mechanism_causes_name_the_table_3_categories() -> None:
    w = _world(berry("big", 600.0, diameter=50.0), berry("ok", 800.0))
    rec = lift_and_cut(w, A1, 600.0, 300.0, 270.0, 380.0)
    assert w.mechanism_causes(rec, "big") == (FailureCause.TOO_BIG,)
    retreat(w, A1)
    rec = lift_and_cut(w, A1, 800.0, 300.0, Z_BELOW, Z_CUT)
    assert w.mechanism_causes(rec, "ok") == ()
    retreat(w, A1)
    rec = lift_and_cut(w, A1, 700.0, 300.0, Z_BELOW, Z_CUT)  # nothing there
    assert w.mechanism_causes(rec, "big") == (FailureCause.LOCALISATION,)
    snap = {"big": Vec3(600.0, 300.0, 330.0)}
    assert w.displacement_since(snap, "big") < 1.0


def _sourced_run(chunk_s: float) -> list[tuple[float, float, float]]:
    """A pick driven by a source callable, the world advanced in chunks of ``chunk_s``."""
    w = World.from_scene(generate_type_scene("B", 2), seed=2)
    c = w.ground_truth_berry(w.target_ids()[0]).center_arm_mm

    def path(t: float) -> Vec3:  # under the berry, up through it, back down
        z = c.z - 60.0 + 60.0 * min(t, 2.0) - 60.0 * max(0.0, t - 2.0)
        return Vec3(c.x + 3.0, c.y, z)

    w.set_gripper_source(A1, path)
    k = 0
    while k * chunk_s < 4.0:
        k += 1
        w.advance_to(min(4.0, k * chunk_s))
    assert w.time_s == pytest.approx(4.0)
    return [w.berry_center_mm(b).as_tuple() for b in w.berry_ids()]


def test_results_do_not_depend_on_how_often_the_world_is_advanced() -> None:
    assert _sourced_run(0.01) == _sourced_run(0.37) == _sourced_run(4.0)


def test_an_episode_collects_until_the_cut_and_can_be_reset() -> None:
    w = _world(berry("b1", 600.0))
    come_under(w, A1, 600.0, 300.0, 300.0)
    move(w, A1, Vec3(600.0, 300.0, 335.0), 60.0)
    assert w.episode(A1).entered == {"b1"}
    w.reset_episode(A1)
    assert w.episode(A1).entered == set()
    move(w, A1, Vec3(600.0, 300.0, Z_CUT), 60.0)
    rec = w.on_cut(A1)
    assert rec.entered == ("b1",) and rec.episode_started_s > 0.0
    assert w.episode(A1).entered == set()  # a new episode began at the cut


_RUN_IN_CHILD = """
import sys
sys.path.insert(0, {here!r})
import test_physics
print(repr(test_physics._scripted_run(4)))
"""


def test_physics_is_identical_across_processes_and_hash_seeds() -> None:
    here = str(Path(__file__).parent)
    outs = []
    for hash_seed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": hash_seed}
        code = _RUN_IN_CHILD.format(here=here)
        done = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=50
        )
        assert done.returncode == 0, done.stderr
        outs.append(done.stdout)
    assert outs[0] == outs[1] == repr(_scripted_run(4)) + "\n"


def test_a_peduncle_tangled_with_a_leaf_or_a_stem_is_held_by_it() -> None:
    leaf = LeafSpec(id="l1", center_mm=(640.0, 330.0, 420.0), size_mm=(50.0, 80.0))
    w = _world(berry("t", 600.0, tangled_with=("l1",)), leaves=(leaf,))
    come_under(w, A1, 600.0, 300.0, 340.0)
    move(w, A1, Vec3(570.0, 300.0, 340.0), 40.0)
    assert w.episode(A1).ties_taut == {("t", "l1")}
    # The leaf was dragged along by the stalk (it hangs higher than the gripper's rim).
    centre, _ = w.leaf_pose("l1")
    assert centre.x < 640.0 - 3.0
    stem = _world(berry("s", 600.0, tangled_with=("p1",)))
    rec = lift_and_cut(stem, A1, 600.0, 300.0, Z_BELOW, Z_CUT + 12.0)
    # The stalk runs taut to the plant's crown behind: it leaves the mouth below the cutter.
    assert rec.peduncles[0].verdict is CutVerdict.PEDUNCLE_OUTSIDE_BLADE


def test_bench_physics_reports_cost_per_simulated_second() -> None:
    from harvestbot.cli import bench_physics

    result = bench_physics.run(argparse.Namespace(seeds=1, row_mm=1200.0))
    for name in ("one_arm_types", "two_arm_row"):
        r = result[name]
        assert r["simulated_s"] > 10.0 and r["physics_ms_per_simulated_s"] > 0.0
        assert r["physics_speedup"] == pytest.approx(1000.0 / r["physics_ms_per_simulated_s"], 0.1)
    assert result["one_arm_types"]["targets"] == 7  # one scene of each type: B and D are pairs
    assert "real time" in bench_physics.report(result)
