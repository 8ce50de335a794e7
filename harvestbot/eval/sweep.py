"""A sweep: every setting of a grid on the same scenes of a seed range, pooled per setting, with
Wilson intervals and paired comparisons against the baseline setting (format harvestbot-sweep/1).
"""

from __future__ import annotations

import time
from typing import Any

from harvestbot.config.models import RobotConfig
from harvestbot.eval.cache import ResultCache
from harvestbot.eval.evaluate import run_timing
from harvestbot.eval.fingerprint import code_version
from harvestbot.eval.paired import compare
from harvestbot.eval.protocol import TrialSpec, type_trials
from harvestbot.eval.runner import Progress, Setups, TrialSetup, run_trials
from harvestbot.eval.sweepspec import Sweep, setting_setup
from harvestbot.eval.tally import tables_for
from harvestbot.eval.testareas import cycle_trials

FORMAT = "harvestbot-sweep/1"


def sweep_trials(sweep: Sweep, robot: RobotConfig) -> tuple[list[TrialSpec], Setups]:
    """Every trial of the sweep (each setting on the same scenes) and each setting's setup."""
    setups: Setups = {}
    for setting in sweep.settings:
        changed, config = setting_setup(sweep, setting, robot)
        setups[setting.name] = TrialSetup(changed, config)
    names = [s.name for s in sweep.settings]
    specs: list[TrialSpec] = []
    for seed in sweep.seeds:
        specs += type_trials(names, seed, sweep.targets)
        if sweep.cycle_tests is not None or sweep.cycle_repeats > 0:
            specs += cycle_trials(names, seed, robot, sweep.cycle_repeats, sweep.cycle_tests)
    return specs, setups


def run_sweep(
    sweep: Sweep,
    robot: RobotConfig,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    cache: ResultCache | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Run the sweep (through the cache) and return its result document."""
    specs, setups = sweep_trials(sweep, robot)
    cpu0 = time.process_time()
    run = run_trials(
        specs, robot, workers, progress, setups=setups, scheduler=scheduler, cache=cache
    )
    results = run.results
    tables = {s.name: tables_for(s.name, results) for s in sweep.settings}
    comparisons = [
        c.as_dict()
        for s in sweep.settings
        if s.name != sweep.baseline
        for c in compare(results, s.name, sweep.baseline)
    ]
    return {
        "format": FORMAT,
        "name": sweep.name,
        "source": sweep.source,
        "base": sweep.base,
        "seeds": sweep.seeds,
        "targets_per_type": {t.value: n for t, n in sweep.targets.items()},
        "cycle_repeats": sweep.cycle_repeats,
        "cycle_tests": sweep.cycle_tests,
        "areas_per_seed": sweep.areas_per_seed(),
        "baseline": sweep.baseline,
        "settings": [
            {
                "name": s.name,
                "values": s.values,
                "label": s.label(),
                "config_hash": setups[s.name].hash,
            }
            for s in sweep.settings
        ],
        "code_version": code_version(),
        "trials": len(results),
        "workers": run.workers,
        "timing": run_timing(run, cpu0),
        "results": {
            name: {
                k: v
                for k, v in t.as_dict().items()
                if k in ("table2", "table3", "table4", "aborted", "faulted")
            }
            for name, t in tables.items()
        },
        "comparisons": comparisons,
    }


def deterministic_part(doc: dict[str, Any]) -> dict[str, Any]:
    """The document without what depends on the machine and the run (timings, workers)."""
    return {k: v for k, v in doc.items() if k not in ("timing", "workers")}
