"""The evaluation protocol (paper sections 10-11) and the paper's own figures (Tables 2-4).

Table 2/3 trials: for each growth type the paper's number of targets (A 34, B 44, C 37, D 40,
E 20; types B and D are pairs of ripe berries, so 22 and 20 scenes), one generated image area
(``generate_type_scene``) per cluster; every configuration sees the same scenes. Table 4 trials:
test areas of one image area with the paper's numbers of ripe berries (one arm: 2, 3, 3, 5; two
arms: 5, 5, 7, 8), generated row segments chosen by their ripe-berry count.

Seeds: scene ``k`` of a type uses scene seed ``seed * SEED_STRIDE + k``; the world's noise seed is
the same number, so a trial's result depends only on (seed, type, k, configuration), never on
which process runs it or in which order.
"""

from __future__ import annotations

from dataclasses import dataclass

from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import GrowthType
from harvestbot.sim.scene import Scene
from harvestbot.sim.scenegen import generate_row, generate_type_scene

#: Scene seeds of one evaluation seed are ``seed * SEED_STRIDE + k`` (k < SEED_STRIDE).
SEED_STRIDE = 10_000
#: Cycle-time test areas search row seeds from here upwards (apart from the type scenes).
CYCLE_SEED_OFFSET = 5_000
#: Length of a Table 4 test area: one image area of the rail.
CYCLE_ROW_MM = 1200.0
#: Give up looking for a row segment with the wanted ripe count after this many seeds.
CYCLE_SEARCH_LIMIT = 4_000

TYPES: tuple[GrowthType, ...] = (
    GrowthType.A,
    GrowthType.B,
    GrowthType.C,
    GrowthType.D,
    GrowthType.E,
)
#: Targets per cluster: types B and D are touching pairs of ripe berries.
TARGETS_PER_SCENE = {
    GrowthType.A: 1,
    GrowthType.B: 2,
    GrowthType.C: 1,
    GrowthType.D: 2,
    GrowthType.E: 1,
}


@dataclass(frozen=True, slots=True)
class PaperRow:
    """One row of the paper's Table 2."""

    targets: int
    first: int
    within_two: int
    unpicked: int

    @property
    def first_rate(self) -> float:
        """Success on the first attempt, %."""
        return 100.0 * self.first / self.targets

    @property
    def two_rate(self) -> float:
        """Success within two attempts, %."""
        return 100.0 * self.within_two / self.targets


#: Table 2 of the paper.
PAPER_TABLE2: dict[GrowthType, PaperRow] = {
    GrowthType.A: PaperRow(34, 33, 34, 0),
    GrowthType.B: PaperRow(44, 32, 40, 4),
    GrowthType.C: PaperRow(37, 28, 31, 6),
    GrowthType.D: PaperRow(40, 20, 30, 10),
    GrowthType.E: PaperRow(20, 1, 4, 16),
}

#: Table 3 of the paper: failure counts over both attempts, by cause (``FailureCause`` values).
PAPER_TABLE3: dict[GrowthType, dict[str, int]] = {
    GrowthType.A: {"too_big_for_gripper": 1},
    GrowthType.B: {
        "localisation_error": 4,
        "not_detected": 4,
        "too_big_for_gripper": 2,
        "peduncle_not_cut": 1,
        "touching_pair_not_segmented": 3,
        "swinging_after_neighbour_pick": 5,
    },
    GrowthType.C: {
        "localisation_error": 2,
        "not_detected": 4,
        "too_big_for_gripper": 2,
        "unreachable": 2,
        "unripe_swallowed_with_target": 3,
        "peduncle_tangled_with_obstacle": 2,
    },
    GrowthType.D: {
        "localisation_error": 7,
        "not_detected": 10,
        "too_big_for_gripper": 2,
        "peduncle_not_cut": 1,
        "touching_pair_not_segmented": 4,
        "swinging_after_neighbour_pick": 3,
        "unripe_swallowed_with_target": 5,
        "peduncle_tangled_with_obstacle": 4,
    },
    GrowthType.E: {
        "localisation_error": 16,
        "not_detected": 22,
        "unripe_swallowed_with_target": 10,
        "peduncle_tangled_with_obstacle": 9,
    },
}

#: The Table 3 categories in the paper's order (common reasons 1-5, then B(2), B(3), C(2), C(3)).
CAUSES: tuple[str, ...] = (
    "localisation_error",
    "not_detected",
    "too_big_for_gripper",
    "peduncle_not_cut",
    "unreachable",
    "touching_pair_not_segmented",
    "swinging_after_neighbour_pick",
    "unripe_swallowed_with_target",
    "peduncle_tangled_with_obstacle",
    "device_fault",
)

CAUSE_LABELS: dict[str, str] = {
    "localisation_error": "(1) localisation error",
    "not_detected": "(2) not detected",
    "too_big_for_gripper": "(3) too big for the gripper",
    "peduncle_not_cut": "(4) peduncle not cut",
    "unreachable": "(5) unreachable",
    "touching_pair_not_segmented": "B(2) touching pair not segmented",
    "swinging_after_neighbour_pick": "B(3) swinging after the neighbour's pick",
    "unripe_swallowed_with_target": "C(2) unripe berry swallowed with the target",
    "peduncle_tangled_with_obstacle": "C(3) peduncle tangled with an obstacle",
    "device_fault": "device fault (not in the paper)",
}

#: Table 4 of the paper: (ripe berries picked, manipulation time per berry s) per test.
PAPER_TABLE4: dict[int, tuple[tuple[int, float], ...]] = {
    1: ((2, 6.8), (3, 6.1), (3, 6.0), (5, 5.4)),
    2: ((5, 4.4), (5, 5.2), (7, 4.6), (8, 4.2)),
}
PAPER_TABLE4_MEAN_S = {1: 6.1, 2: 4.6}


@dataclass(frozen=True, slots=True)
class TrialSpec:
    """One trial: a configuration on one scene.

    ``kind`` is ``"type"`` (a growth-type cluster, Tables 2 and 3) or ``"cycle"`` (a Table 4 test
    area of ``ripe`` berries picked with ``arms`` arms). ``scene_seed`` is the generator's seed.
    """

    config: str
    kind: str
    growth: str | None
    index: int
    scene_seed: int
    arms: int
    ripe: int | None = None

    @property
    def label(self) -> str:
        """Short human name, e.g. ``paper B#3`` or ``harvestbot 2 arms 7 berries #1``."""
        if self.kind == "type":
            return f"{self.config} {self.growth}#{self.index}"
        return f"{self.config} {self.arms} arm(s) {self.ripe} berries #{self.index}"


def scene_seed(seed: int, k: int) -> int:
    """The generator's seed of scene ``k`` of evaluation seed ``seed``."""
    return seed * SEED_STRIDE + k


def scene_for(spec: TrialSpec) -> Scene:
    """The scene a trial runs on."""
    if spec.kind == "type":
        assert spec.growth is not None
        return generate_type_scene(spec.growth, spec.scene_seed)
    return generate_row(CYCLE_ROW_MM, spec.scene_seed)


def scenes_per_type(targets: dict[GrowthType, int]) -> dict[GrowthType, int]:
    """Scenes needed per type for the wanted number of targets (pairs in B and D)."""
    return {t: -(-n // TARGETS_PER_SCENE[t]) for t, n in targets.items()}


def paper_targets(scale: float = 1.0) -> dict[GrowthType, int]:
    """The paper's target counts, optionally scaled (at least one scene per type)."""
    return {t: max(TARGETS_PER_SCENE[t], round(PAPER_TABLE2[t].targets * scale)) for t in TYPES}


def type_trials(
    configs: list[str], seed: int, targets: dict[GrowthType, int] | None = None
) -> list[TrialSpec]:
    """The Table 2/3 trials of every configuration, in a fixed order."""
    counts = scenes_per_type(targets or paper_targets())
    out = []
    for config in configs:
        for t in TYPES:
            for k in range(counts.get(t, 0)):
                out.append(TrialSpec(config, "type", t.value, k, scene_seed(seed, k), 2))
    return out


def cycle_tests(repeats: int = 1) -> list[tuple[int, int]]:
    """(arms, ripe berries) of the Table 4 test areas: the paper's tests, ``repeats`` times."""
    tests = [(arms, n) for arms, rows in PAPER_TABLE4.items() for n, _ in rows]
    return [t for _ in range(repeats) for t in tests]


def parse_seeds(text: str, key: str = "--seeds", limit: int = 100) -> list[int]:
    """``1-8`` or ``1,3,5`` (or a mix, ``1-3,7``) as a list of distinct seeds in that order;
    ConfigurationError naming ``key`` for bad text or more than ``limit`` seeds."""
    seeds: list[int] = []
    for part in text.split(","):
        lo, dash, hi = part.strip().partition("-")
        try:
            first, last = int(lo), int(hi) if dash else int(lo)
        except ValueError:
            raise ConfigurationError(
                f"expected seeds like 1-8 or 1,3,5, got {text!r}", key=key
            ) from None
        if first < 0 or last < first:
            raise ConfigurationError(
                f"a range must go up from 0 or more, got {part.strip()!r}", key=key
            )
        if last - first >= limit:
            raise ConfigurationError(f"at most {limit} seeds, got {part.strip()!r}", key=key)
        seen = set(seeds)
        seeds += [s for s in range(first, last + 1) if s not in seen]
    if len(seeds) > limit:
        raise ConfigurationError(f"at most {limit} seeds, got {len(seeds)}", key=key)
    return seeds
