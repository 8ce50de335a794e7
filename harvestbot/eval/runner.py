"""Trials in parallel worker processes; the results come back in the order of the specs, so an
evaluation's numbers are the same whatever the number of workers (each trial is deterministic
given its spec: its own scene seed, its own noise seed, a fresh VirtualClock)."""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable, Sequence

from harvestbot.config.models import RobotConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.eval.protocol import TrialSpec
from harvestbot.eval.trial import TrialResult, run_trial

#: Called after every finished trial with (finished, total, the trial's result, seconds so far).
Progress = Callable[[int, int, TrialResult, float], None]

_ROBOT: RobotConfig | None = None


def _init(robot: RobotConfig) -> None:
    global _ROBOT
    _ROBOT = robot


def _work(item: tuple[int, TrialSpec]) -> tuple[int, TrialResult]:
    index, spec = item
    assert _ROBOT is not None
    return index, run_trial(spec, _ROBOT)


def run_trials(
    specs: Sequence[TrialSpec],
    robot: RobotConfig,
    workers: int = 1,
    progress: Progress | None = None,
) -> list[TrialResult]:
    """Run every trial; ``workers`` > 1 uses that many processes (spawned: no state inherited)."""
    if workers < 1:
        raise ConfigurationError(f"must be at least 1, got {workers}", key="--workers")
    t0 = time.monotonic()
    results: list[TrialResult | None] = [None] * len(specs)
    done = 0

    def finished(index: int, result: TrialResult) -> None:
        nonlocal done
        results[index] = result
        done += 1
        if progress is not None:
            progress(done, len(specs), result, time.monotonic() - t0)

    if workers == 1 or len(specs) <= 1:
        for i, spec in enumerate(specs):
            finished(i, run_trial(spec, robot))
    else:
        # Longest trials first (cycle areas, then clusters with more berries) keeps both
        # workers busy to the end; the results still land in their spec's slot.
        order = sorted(enumerate(specs), key=lambda item: -_weight(item[1]))
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(min(workers, len(specs)), initializer=_init, initargs=(robot,)) as pool:
            for i, result in pool.imap_unordered(_work, order, chunksize=1):
                finished(i, result)
    return [r for r in results if r is not None]


def _weight(spec: TrialSpec) -> float:
    if spec.kind == "cycle":
        return 10.0 + (spec.ripe or 0) / spec.arms
    return {"A": 1.0, "B": 2.0, "C": 2.0, "D": 3.0, "E": 3.0}.get(spec.growth or "", 1.0)
