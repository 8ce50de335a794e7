"""The whole evaluation: build the trials, run them, tally the tables, in one document."""

from __future__ import annotations

import itertools
import os
import platform
import time
from dataclasses import asdict, dataclass, field

from harvestbot.config.models import RobotConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import GrowthType
from harvestbot.eval.cache import ResultCache
from harvestbot.eval.configs import CONFIGS
from harvestbot.eval.protocol import paper_targets, type_trials
from harvestbot.eval.runner import Progress, RunReport, run_trials
from harvestbot.eval.tally import FORMAT, checks, paper_tables, tables_for
from harvestbot.eval.testareas import cycle_trials
from harvestbot.eval.trial import TrialResult


@dataclass
class EvalOptions:
    """What to evaluate. ``targets`` overrides the paper's counts per type (tests, quick runs);
    ``cycle_repeats`` runs the Table 4 test list that many times (0: no cycle-time tests).
    ``seeds``: the protocol of each of these seeds, pooled (one seed: the plain protocol)."""

    configs: list[str] = field(default_factory=lambda: ["paper", "harvestbot"])
    seeds: list[int] = field(default_factory=lambda: [1])
    workers: int = 1
    targets: dict[GrowthType, int] | None = None
    cycle_repeats: int = 1
    cycle_list: list[tuple[int, int]] | None = None  # (arms, ripe) tests instead of the paper's
    scheduler: str | None = None  # a Dask cluster (tcp://host:port or local:N) instead of workers
    cache: ResultCache | None = None  # finished trials are taken from and stored here


def evaluate(
    robot: RobotConfig, options: EvalOptions, progress: Progress | None = None
) -> dict[str, object]:
    """Run the protocol for every configuration; the result document (format harvestbot-eval/1)."""
    targets = options.targets or paper_targets()
    seeds = options.seeds
    if not seeds:
        raise ConfigurationError("at least one seed is needed", key="seeds")
    specs = []
    for seed in seeds:
        specs += type_trials(options.configs, seed, targets)
        if options.cycle_repeats > 0 or options.cycle_list:
            specs += cycle_trials(
                options.configs, seed, robot, options.cycle_repeats, options.cycle_list
            )
    cpu0 = time.process_time()
    run = run_trials(
        specs,
        robot,
        options.workers,
        progress,
        scheduler=options.scheduler,
        cache=options.cache,
    )
    results = run.results
    tables = {name: tables_for(name, results) for name in options.configs}
    return {
        "format": FORMAT,
        "seed": seeds[0],
        "seeds": seeds,
        "workers": run.workers,
        "configs": [CONFIGS[c].as_dict() for c in options.configs],
        "targets_per_type": {t.value: n for t, n in targets.items()},
        "cycle_repeats": options.cycle_repeats,
        "trials": len(results),
        "timing": run_timing(run, cpu0),
        "results": {name: t.as_dict() for name, t in tables.items()},
        "paper": paper_tables(),
        "checks": [asdict(c) for c in checks(tables)],
        "trial_list": [
            {
                "label": r.spec.label,
                "config": r.spec.config,
                "kind": r.spec.kind,
                "growth": r.spec.growth,
                "scene_seed": r.spec.scene_seed,
                "arms": r.spec.arms,
                "run_state": r.run_state,
                "message": r.message,
                "first_ok": [x.first_ok for x in r.targets],
                "picked": r.picked,
                "sim_time_s": r.sim_time_s,
                "cpu_s": round(r.cpu_s, 2),
            }
            for r in results
        ],
    }


def run_timing(run: RunReport, parent_cpu0: float) -> dict[str, object]:
    """The ``timing`` block of a result document: wall and CPU time, where the trials ran,
    how many came from the cache, and the machine's load."""
    ran = run.ran
    load = os.getloadavg() if hasattr(os, "getloadavg") else (0.0, 0.0, 0.0)
    busy = sum(r.wall_s for r in ran)
    n = len(ran)
    return {
        "wall_s": round(run.wall_s, 1),
        "startup_s": round(run.startup_s, 2),
        "compute_s": round(run.compute_s, 2),
        "trial_cpu_s": round(sum(r.cpu_s for r in ran), 1),
        "parent_cpu_s": round(time.process_time() - parent_cpu0, 1),
        "where": run.where,
        "cached_trials": run.cached,
        "trials_run": n,
        "trials_per_s": round(n / run.compute_s, 3) if n and run.compute_s > 0 else None,
        # The workers' time beyond the trials' own after the start-up, per trial run: the gaps
        # between, the idle ends, and the cache's time on the client.
        "idle_ms_per_trial": (
            round(1000 * (run.compute_s * run.workers - busy) / n, 1) if n else None
        ),
        "overhead_ms_per_trial": overhead_ms(ran, run.cache_s),
        "cache_ms_per_trial": round(1000 * run.cache_s / n, 2) if n else None,
        "cpus": os.cpu_count(),
        "load_avg_1min_at_end": round(load[0], 2),
        "python": platform.python_version(),
    }


def overhead_ms(ran: list[TrialResult], cache_s: float) -> float | None:
    """Per trial, what running it cost beyond the trial itself: the gaps between one worker's
    consecutive trials (scheduling, transfer of the spec and the result), plus the results
    cache's time on the client. The gap before a worker's first trial (its start-up) and after
    its last (the run's end) are not per-trial costs."""
    gaps, count = 0.0, 0
    by_worker: dict[str, list[TrialResult]] = {}
    for r in ran:
        by_worker.setdefault(r.worker, []).append(r)
    for trials in by_worker.values():
        trials.sort(key=lambda r: r.started_at)
        for a, b in itertools.pairwise(trials):
            gaps += max(0.0, b.started_at - (a.started_at + a.wall_s))
            count += 1
    if not ran:
        return None
    return round(1000 * (gaps / max(1, count) + cache_s / len(ran)), 1)


def deterministic_part(document: dict[str, object]) -> dict[str, object]:
    """The document without what depends on the machine (timings, worker count): equal for
    equal seeds whatever ``--workers``."""
    out = {k: v for k, v in document.items() if k not in ("timing", "workers")}
    results = out.get("results")
    if isinstance(results, dict):
        out["results"] = {
            name: {k: v for k, v in t.items() if k != "cpu_s"} for name, t in results.items()
        }
    trials = out.get("trial_list")
    if isinstance(trials, list):
        out["trial_list"] = [{k: v for k, v in t.items() if k != "cpu_s"} for t in trials]
    return out
