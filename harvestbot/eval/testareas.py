"""Table 4 test areas: generated row segments of one image area with a given number of ripe
berries, all within reach of the arms in use (the paper timed areas of 2-8 berries)."""

from __future__ import annotations

from harvestbot.config.models import RobotConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.eval.protocol import (
    CYCLE_ROW_MM,
    CYCLE_SEARCH_LIMIT,
    CYCLE_SEED_OFFSET,
    TrialSpec,
    cycle_tests,
    scene_seed,
)
from harvestbot.sim.scenegen import generate_row

#: Ripe berries closer than this to the end of an arm's x range are left out of test areas (mm):
#: the separation pushes and the scanning corrections need room on both sides.
REACH_MARGIN_MM = 60.0


def reach_x_mm(robot: RobotConfig, arms: int) -> tuple[float, float]:
    """The x band (arm frame = row frame at the area's offset 0) the arms in use can pick in."""
    a1 = robot.arms[0]
    if arms == 1 and len(robot.arms) > 1:
        # The unused arm stays parked; the used one keeps the safety distance from it.
        hi = min(a1.x.max_mm, robot.arms[1].park_x_mm - robot.rail.safety_distance_mm)
        return a1.x.min_mm + REACH_MARGIN_MM, hi - REACH_MARGIN_MM
    lo = min(a.x.min_mm for a in robot.arms)
    hi = max(a.x.max_mm for a in robot.arms)
    return lo + REACH_MARGIN_MM, hi - REACH_MARGIN_MM


def find_area(
    robot: RobotConfig,
    arms: int,
    ripe: int,
    start_seed: int,
    used: set[int],
    ripe_xs: dict[int, list[float]] | None = None,
) -> int:
    """The first row seed from ``start_seed`` whose segment holds exactly ``ripe`` ripe berries,
    all inside the reach band of ``arms`` arms (ConfigurationError if none within the limit).
    ``ripe_xs`` caches each searched seed's ripe-berry x positions across searches: every test
    searches from the same start, so without it the same rows are generated again and again."""
    lo, hi = reach_x_mm(robot, arms)
    cache = {} if ripe_xs is None else ripe_xs
    for seed in range(start_seed, start_seed + CYCLE_SEARCH_LIMIT):
        if seed in used:
            continue
        xs = cache.get(seed)
        if xs is None:
            scene = generate_row(CYCLE_ROW_MM, seed)
            xs = cache[seed] = [b.center_mm[0] for p in scene.plants for b in p.berries if b.ripe]
        if len(xs) == ripe and all(lo <= x <= hi for x in xs):
            return seed
    raise ConfigurationError(
        f"no generated row segment with {ripe} ripe berries in reach of {arms} arm(s) among "
        f"{CYCLE_SEARCH_LIMIT} seeds from {start_seed}",
        key="cycle tests",
    )


def cycle_trials(
    configs: list[str],
    seed: int,
    robot: RobotConfig,
    repeats: int = 1,
    tests: list[tuple[int, int]] | None = None,
) -> list[TrialSpec]:
    """The Table 4 trials: the same test areas for every configuration, in a fixed order.
    ``tests`` overrides the paper's list of (arms, ripe berries) (quick runs, tests)."""
    used: set[int] = set()
    ripe_xs: dict[int, list[float]] = {}
    areas: list[tuple[int, int, int]] = []
    start = scene_seed(seed, CYCLE_SEED_OFFSET)
    for arms, ripe in tests if tests is not None else cycle_tests(repeats):
        found = find_area(robot, arms, ripe, start, used, ripe_xs)
        used.add(found)
        areas.append((arms, ripe, found))
    return [
        TrialSpec(config, "cycle", None, k, found, arms, ripe)
        for config in configs
        for k, (arms, ripe, found) in enumerate(areas)
    ]
