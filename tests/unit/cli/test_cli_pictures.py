"""Pictures that explain themselves (issue 19.4): the shared figure furniture places labels without
collisions, picks round ticks, and every drawing has room for its title, axes and legend."""

import itertools
from pathlib import Path

import numpy as np
import pytest

from harvestbot.core import figure
from harvestbot.navigation import load_map
from harvestbot.navigation.draw import TOP_PX, draw_map
from harvestbot.sim.draw import draw_scene
from harvestbot.sim.scene import load_scene

ROOT = Path(__file__).resolve().parents[3]
SCENE = ROOT / "fixtures/scenes/type_A_seed1.yaml"
MAP = ROOT / "fixtures/maps/paper_tunnel.yaml"


@pytest.mark.parametrize(("span", "step"), [(1200.0, 200.0), (18.0, 5.0), (8.6, 2.0), (0.3, 0.05)])
def test_ticks_are_round(span, step):
    assert figure.nice_step(span) == pytest.approx(step)


def test_labels_never_overlap_and_those_without_room_are_counted():
    img = figure.canvas(400, 120)
    placer = figure.LabelPlacer(img)
    # The paper tunnel's row-end names at 40 px/m: 64 px apart, each ~70 px wide.
    anchors = [(40 + 64 * i, 60) for i in range(5)] * 3
    placed = [placer.place(f"row{i % 5 + 1}_north", a) for i, a in enumerate(anchors)]
    assert sum(placed) == len(placer.taken) and placer.left_out == len(anchors) - sum(placed)
    assert sum(placed) >= 5  # every row's name found a place once
    for a, b in itertools.combinations(placer.taken, 2):
        assert not (a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3])


def _ink_rows(img: np.ndarray, y0: int, y1: int) -> int:
    return int((img[y0:y1].min(axis=2) < 128).any(axis=1).sum())


def test_map_drawing_has_a_title_above_the_plot():
    img = draw_map(load_map(MAP))
    assert _ink_rows(img, 0, TOP_PX - 20) >= 10  # title and subtitle lines


def test_scene_drawing_puts_the_legend_beside_both_views():
    scene = load_scene(SCENE)
    img = draw_scene(scene)
    plot_right = 70 + round((scene.table.x_end_mm - scene.table.x_start_mm + 80) * 0.6)
    assert img.shape[1] > plot_right + 150  # a legend column
    assert _ink_rows(img[:, plot_right + 20 :], 60, 260) > 60
