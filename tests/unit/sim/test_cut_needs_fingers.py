"""The simulated cut depends on the fingers holding the berry: cut with the fingers open, the
peduncle is severed but the berry falls past them to the ground, not into the punnet, and the
referee counts the attempt failed (so a driver that cuts after a reset opened the fingers is
caught in simulation)."""

from __future__ import annotations

from worldkit import A1, berry, come_under, lift_and_cut, move, scene

from harvestbot.core.geometry import Vec3
from harvestbot.sim.world import World

Z_BELOW = 290.0
Z_CUT = 361.0


def _world() -> World:
    w = World.from_scene(scene([berry("b1", 600.0)], ()), seed=0)
    w.give_punnet(A1)
    return w


def test_a_cut_with_closed_fingers_puts_the_berry_in_the_punnet() -> None:
    w = _world()
    rec = lift_and_cut(w, A1, 600.0, 300.0, Z_BELOW, Z_CUT)
    assert rec.severed == ("b1",) and rec.into_punnet and not rec.fingers_open
    assert w.ground_truth_berry("b1").in_punnet and w.ground == []


def test_a_cut_with_open_fingers_drops_the_berry_on_the_ground() -> None:
    w = _world()
    come_under(w, A1, 600.0, 300.0, Z_BELOW)
    move(w, A1, Vec3(600.0, 300.0, Z_CUT), 60.0)
    assert w.fingers_open(A1)
    rec = w.on_cut(A1)
    assert rec.severed == ("b1",) and rec.fingers_open and not rec.into_punnet
    truth = w.ground_truth_berry("b1")
    assert truth.picked and not truth.in_punnet  # off the plant, but not harvested
    assert w.ground == ["b1"]
