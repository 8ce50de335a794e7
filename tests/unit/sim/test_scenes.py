import math
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import GrowthType
from harvestbot.sim.scene import (
    BerrySpec,
    berry_radius_at,
    dump_scene,
    load_scene,
    parse_scene,
    save_scene,
    scene_to_dict,
)
from harvestbot.sim.scenegen import flattened, generate_row, generate_type_scene


@pytest.mark.parametrize("growth", list(GrowthType))
def test_generation_is_deterministic_per_seed(growth):
    assert dump_scene(generate_type_scene(growth, 7)) == dump_scene(generate_type_scene(growth, 7))
    assert dump_scene(generate_type_scene(growth, 7)) != dump_scene(generate_type_scene(growth, 8))


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(list(GrowthType)), st.integers(0, 10_000))
def test_every_generated_scene_passes_check_after_a_file_round_trip(tmp_path_factory, growth, seed):
    scene = generate_type_scene(growth, seed)
    path = tmp_path_factory.mktemp("s") / "scene.yaml"
    save_scene(scene, path)
    again = load_scene(path)
    assert again.name == scene.name
    assert len(again.berries()) == len(scene.berries())


@pytest.mark.parametrize("seed", range(30))
def test_growth_types_have_their_shape(seed):
    a = generate_type_scene("A", seed)
    assert len(a.targets()) == 1
    t = a.targets()[0]
    assert all(t.center.distance_to(b.center) > 80 for b in a.berries() if b is not t)

    b = generate_type_scene("B", seed)
    t1, t2 = b.targets()
    gap = t1.center.distance_to(t2.center) - (t1.diameter_mm + t2.diameter_mm) / 2
    assert gap < 0.6 * max(t1.length_mm, t2.length_mm) + 3

    for kind, least in (("C", 2), ("E", 6)):
        s = generate_type_scene(kind, seed)
        target = s.targets()[0]
        near = [x for x in s.berries() if not x.ripe and x.center.distance_to(target.center) < 60]
        assert len(near) >= least - 1

    d = generate_type_scene("D", seed)
    assert len(d.targets()) == 2


def _hangs_under(b: BerrySpec, t: BerrySpec) -> bool:
    """``b`` hangs directly under ``t``: its centre within ``t``'s radius of its axis, its top
    below ``t``'s tip."""
    horizontal = math.dist(b.center_mm[:2], t.center_mm[:2])
    top = b.center_mm[2] + 0.4 * b.length_mm
    return horizontal < t.diameter_mm / 2 and top <= t.center_mm[2] - 0.6 * t.length_mm


@pytest.mark.parametrize("growth", ["C", "E"])
def test_cluster_neighbours_hang_beside_the_target_not_under_it(growth):
    # Each berry hangs on its own peduncle: neighbours meet the target at their widest sections,
    # at its height or lower, so no unripe centre lies closer to its axis than the two radii.
    # The one exception is the berry at the bottom of a fully surrounded bunch (type E).
    for seed in range(40):
        s = generate_type_scene(growth, seed)
        (t,) = s.targets()
        cluster = [b for b in s.plants[0].berries if not b.ripe and b.tangled_with == ()]
        if growth == "E":
            cluster = [b for b in cluster if not _hangs_under(b, t)]
        for b in cluster:
            horizontal = math.dist(b.center_mm[:2], t.center_mm[:2])
            assert horizontal >= (b.diameter_mm + t.diameter_mm) / 2 - 0.5, (seed, b.id)
            assert b.center_mm[2] <= t.center_mm[2] + 0.25 * (t.diameter_mm + b.diameter_mm)


def test_some_fully_surrounded_targets_have_a_berry_hanging_under_them():
    # UNDER_BERRY_PROBABILITY: the bottom of the bunch closes the entrance from below in about
    # 60 % of type E clusters, never in C; its calyx is 0-4 mm under the target's tip.
    n = 200
    with_under = 0
    for seed in range(n):
        s = generate_type_scene("E", seed)
        (t,) = s.targets()
        under = [b for b in s.plants[0].berries if not b.ripe and _hangs_under(b, t)]
        assert len(under) <= 1, seed
        for b in under:
            gap = (t.center_mm[2] - 0.6 * t.length_mm) - (b.center_mm[2] + 0.4 * b.length_mm)
            assert 0.0 <= gap <= 4.0 + 0.4 * 0.3 * b.diameter_mm, (seed, gap)
            with_under += 1
        c = generate_type_scene("C", seed)
        (tc,) = c.targets()
        assert not any(_hangs_under(b, tc) for b in c.plants[0].berries if not b.ripe), seed
    assert 0.45 <= with_under / n <= 0.7, with_under


def _depth_share(growth: str, seeds: int) -> float:
    """Share of a type's unripe cluster neighbours that sit in front of or behind the target
    (within 45 degrees of the camera's axis) rather than beside it."""
    across = total = 0
    for seed in range(seeds):
        s = generate_type_scene(growth, seed)
        t = s.targets()[0]
        for b in s.plants[0].berries:
            if b.ripe or math.dist(b.center_mm[:2], t.center_mm[:2]) > 60:
                continue
            dx, dy = b.center_mm[0] - t.center_mm[0], b.center_mm[1] - t.center_mm[1]
            across += abs(dy) > abs(dx)
            total += 1
    return across / total


def test_partly_surrounding_clusters_are_wider_along_the_row_than_deep():
    # CLUSTER_DEPTH_RATIO 0.5: a round cluster would put half its neighbours in front or behind.
    assert _depth_share("C", 150) < 0.4
    assert 0.35 < _depth_share("E", 60) < 0.65  # the fully surrounding ring stays round
    assert flattened([0.0, math.pi / 2, math.pi / 4], 0.5) == pytest.approx(
        [0.0, math.pi / 2, math.atan(0.5)]
    )


def test_tangles_are_as_frequent_as_in_table_3():
    # Table 3 C(3) halved over the targets: C 2.7 %, D 5 %, E 22.5 % of targets tangled.
    for growth, n, low, high in (("C", 400, 0.01, 0.06), ("E", 200, 0.15, 0.31)):
        tangled = sum(
            bool(t.tangled_with) for k in range(n) for t in generate_type_scene(growth, k).targets()
        )
        assert low <= tangled / n <= high, (growth, tangled)


def test_size_distribution_is_lusa_like():
    diameters = [t.diameter_mm for s in range(300) for t in generate_type_scene("A", s).targets()]
    big = sum(d > 45 for d in diameters) / len(diameters)
    mid = sum(25 <= d <= 45 for d in diameters) / len(diameters)
    assert 0.01 <= big <= 0.10
    assert mid >= 0.8


def test_row_segments():
    row = generate_row(6000, 3)
    assert 18 <= len(row.plants) <= 28
    assert sum(b.ripe for b in row.berries()) >= 10
    xs = [p.crown_mm[0] for p in row.plants]
    assert xs == sorted(xs)
    with pytest.raises(ValueError, match="at least 300"):
        generate_row(100, 1)


def test_berry_section_radius_narrows_to_tip_and_calyx():
    b = generate_type_scene("A", 1).targets()[0]
    assert berry_radius_at(b, 0) == pytest.approx(b.diameter_mm / 2)
    assert berry_radius_at(b, b.length_mm) == 0
    assert berry_radius_at(b, -b.length_mm) == 0
    assert 0 < berry_radius_at(b, -0.3 * b.length_mm) < b.diameter_mm / 2


def _good() -> dict:
    return scene_to_dict(generate_type_scene("C", 2))


def _bad(mutate) -> dict:
    data = _good()
    mutate(data)
    return data


@pytest.mark.parametrize(
    ("mutate", "expect"),
    [
        (lambda d: d.pop("sunlight"), r"sunlight: required key is missing"),
        (lambda d: d.update(extra=1), r"extra: unknown key"),
        (lambda d: d.update(sunlight=-5), r"sunlight: .*greater than or equal to 0"),
        (lambda d: d.update(growth_type="Z"), r"growth_type: "),
        (
            lambda d: d["plants"][0]["berries"][0].update(diameter_mm="big"),
            r"plants\.0\.berries\.0\.diameter_mm",
        ),
        (
            lambda d: d["plants"][0]["berries"][0].update(ripeness=1.5),
            r"plants\.0\.berries\.0\.ripeness",
        ),
        (
            lambda d: d["plants"][0]["berries"][0]["peduncle"].update(length_mm=6),
            r"peduncle: berry centre is",
        ),
        (
            lambda d: d["plants"][0]["berries"][1].update(id=d["plants"][0]["berries"][0]["id"]),
            r"duplicate id",
        ),
        (
            lambda d: d["plants"][0]["berries"][0].update(tangled_with=["ghost"]),
            r"unknown id 'ghost'",
        ),
        (
            lambda d: d["plants"][0]["berries"][1].update(
                center_mm=d["plants"][0]["berries"][0]["center_mm"]
            ),
            r"overlap",
        ),
        (lambda d: d["table"].update(x_end_mm=-10), r"x_end_mm must be greater"),
    ],
)
def test_bad_scenes_name_the_key(mutate, expect):
    with pytest.raises(ConfigurationError, match=expect):
        parse_scene(_bad(mutate), "scene.yaml")


@pytest.mark.parametrize(
    ("content", "expect"),
    [
        ("", "file is empty"),
        ("plants: [\n", "not valid YAML at line"),
        ("- 1\n- 2\n", "expected a table"),
    ],
)
def test_bad_scene_files(tmp_path: Path, content, expect):
    p = tmp_path / "s.yaml"
    p.write_text(content)
    with pytest.raises(ConfigurationError, match=expect):
        load_scene(p)
    with pytest.raises(ConfigurationError, match="file not found"):
        load_scene(tmp_path / "missing.yaml")


def test_shipped_scene_fixtures_are_valid():
    root = Path(__file__).resolve().parents[3] / "fixtures" / "scenes"
    files = sorted(root.glob("*.yaml"))
    assert files, "fixtures/scenes should ship example scenes"
    for f in files:
        load_scene(f)
        assert yaml.safe_load(f.read_text())["format"] == "harvestbot-scene/1"
