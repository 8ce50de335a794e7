"""Trials in parallel worker processes or on a Dask cluster, through the results cache.

The results come back in the order of the specs, so an evaluation's numbers are the same
whatever runs them: each trial is deterministic given its spec and its setup (its own scene seed,
its own noise seed, a fresh VirtualClock; ``tests/unit/eval/test_eval_dask.py`` checks that a
trial's result does not depend on what ran before it in the same process).
"""

from __future__ import annotations

import contextlib
import functools
import multiprocessing
import time
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass

from harvestbot.config.models import RobotConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.eval.cache import ResultCache, trial_key
from harvestbot.eval.configs import CONFIGS, EvalConfig
from harvestbot.eval.fingerprint import code_version, config_hash
from harvestbot.eval.protocol import TrialSpec
from harvestbot.eval.trial import TrialResult, run_trial


@dataclass(frozen=True)
class TrialSetup:
    """What the trials of one configuration run with besides their specs."""

    robot: RobotConfig
    config: EvalConfig

    @functools.cached_property
    def hash(self) -> str:
        """The configuration hash of the cache key (:func:`.fingerprint.config_hash`)."""
        return config_hash(self.robot, self.config)


#: Setups by configuration name (``TrialSpec.config``).
Setups = dict[str, TrialSetup]


@dataclass(frozen=True, slots=True)
class RunProgress:
    """Where a run stands after one more finished trial."""

    done: int
    total: int
    cached: int  # of ``done``, taken from the cache
    result: TrialResult
    elapsed_s: float
    startup_s: float = 0.0  # of ``elapsed_s``, before the first trial could start

    @property
    def eta_s(self) -> float | None:
        """Seconds left at the rate of the trials run so far (None before the first one ran)."""
        ran = self.done - self.cached
        if ran <= 0:
            return None
        return max(0.0, self.elapsed_s - self.startup_s) / ran * (self.total - self.done)


#: Called after every finished (or cached) trial.
Progress = Callable[[RunProgress], None]


@dataclass(frozen=True, slots=True)
class RunReport:
    """The results in the specs' order and how they were obtained."""

    results: list[TrialResult]
    cached: int  # results taken from the cache
    wall_s: float
    startup_s: float  # reading the cache, connecting to the cluster, the workers' check
    compute_s: float  # from then to the last result
    workers: int  # processes that ran trials (Dask: the cluster's workers)
    where: str  # "local" or the scheduler's address
    cache_s: float = 0.0  # time spent storing results in the cache

    @property
    def ran(self) -> list[TrialResult]:
        """The results of the trials run now (not from the cache)."""
        return [r for r in self.results if not r.from_cache]


def default_setups(specs: Sequence[TrialSpec], robot: RobotConfig) -> Setups:
    """The built-in configurations the specs name, all on ``robot``."""
    names = sorted({s.config for s in specs})
    unknown = [n for n in names if n not in CONFIGS]
    if unknown:
        raise ConfigurationError(f"unknown configuration(s) {unknown}", key="config")
    return {n: TrialSetup(robot, CONFIGS[n]) for n in names}


def run_trials(
    specs: Sequence[TrialSpec],
    robot: RobotConfig,
    workers: int = 1,
    progress: Progress | None = None,
    *,
    setups: Setups | None = None,
    scheduler: str | None = None,
    cache: ResultCache | None = None,
) -> RunReport:
    """Run every trial not in ``cache``; ``workers`` > 1 uses that many local processes
    (spawned: no state inherited), ``scheduler`` a Dask cluster instead
    (:func:`harvestbot.eval.cluster.run_on_cluster`). Each result is stored in ``cache`` as it
    arrives. ``setups`` gives each configuration name its robot and evaluation configuration
    (default: the built-in configurations on ``robot``)."""
    if workers < 1:
        raise ConfigurationError(f"must be at least 1, got {workers}", key="--workers")
    setups = default_setups(specs, robot) if setups is None else setups
    missing = sorted({s.config for s in specs} - setups.keys())
    if missing:
        raise ConfigurationError(f"no setup for configuration(s) {missing}", key="config")
    t0 = time.monotonic()
    version = code_version()
    keys = [trial_key(setups[s.config].hash, s, version) for s in specs]
    results: list[TrialResult | None] = [None] * len(specs)
    hits = cache.get_many(keys) if cache is not None else {}
    cached = 0
    done = 0
    cache_s = 0.0  # the client's time writing results to the cache
    t_ready = t0

    def finished(index: int, result: TrialResult, from_cache: bool) -> None:
        nonlocal done, cached, cache_s
        results[index] = result
        done += 1
        cached += from_cache
        if cache is not None and not from_cache:
            c0 = time.perf_counter()
            cache.put(keys[index], setups[specs[index].config].hash, version, result)
            cache_s += time.perf_counter() - c0
        if progress is not None:
            now = time.monotonic()
            progress(RunProgress(done, len(specs), cached, result, now - t0, t_ready - t0))

    for i, key in enumerate(keys):
        hit = hits.get(key)
        if hit is not None:
            finished(i, hit.marked_cached(), True)
    pending = [(i, specs[i]) for i in range(len(specs)) if results[i] is None]
    used, where = workers, "local"
    if not pending:
        stream, used, where = _run_local([], setups, 1), 0, "cache"
    elif scheduler is not None:
        from harvestbot.eval.cluster import run_on_cluster  # Dask is imported only when used

        stream, used = run_on_cluster(scheduler, pending, setups, version)
        where = scheduler
    else:
        stream = _run_local(pending, setups, workers)
    t_ready = time.monotonic()
    with contextlib.closing(stream):  # stops the cluster's client even if a trial failed
        for i, result in stream:
            finished(i, result, False)
    t_end = time.monotonic()
    return RunReport(
        [r for r in results if r is not None],
        cached,
        t_end - t0,
        t_ready - t0,
        t_end - t_ready,
        used,
        where,
        cache_s,
    )


def _run_local(
    pending: list[tuple[int, TrialSpec]], setups: Setups, workers: int
) -> Generator[tuple[int, TrialResult]]:
    if workers == 1 or len(pending) <= 1:
        for i, spec in pending:
            setup = setups[spec.config]
            yield i, run_trial(spec, setup.robot, setup.config)
        return
    # Longest trials first (cycle areas, then clusters with more berries) keeps both
    # workers busy to the end; the results still land in their spec's slot.
    order = sorted(pending, key=lambda item: -weight(item[1]))
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(min(workers, len(pending)), initializer=_init, initargs=(setups,)) as pool:
        yield from pool.imap_unordered(_work, order, chunksize=1)


_SETUPS: Setups = {}


def _init(setups: Setups) -> None:
    one_thread_per_worker()
    _SETUPS.update(setups)


def one_thread_per_worker() -> None:
    """Keep a worker process's trial on one core. OpenCV's own thread pool would spread a
    trial over every core, so N workers on N cores would fight for them (and one worker would
    seem faster than it is)."""
    import cv2

    cv2.setNumThreads(1)


def _work(item: tuple[int, TrialSpec]) -> tuple[int, TrialResult]:
    index, spec = item
    setup = _SETUPS[spec.config]
    return index, run_trial(spec, setup.robot, setup.config)


def weight(spec: TrialSpec) -> float:
    """A trial's expected length, relatively (longest first keeps every worker busy)."""
    if spec.kind == "cycle":
        return 10.0 + (spec.ripe or 0) / spec.arms
    return {"A": 1.0, "B": 2.0, "C": 2.0, "D": 3.0, "E": 3.0}.get(spec.growth or "", 1.0)
