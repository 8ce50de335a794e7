"""``harvestbot eval``: the paper's field evaluation (Tables 2-4) in the simulator.

Prints the three tables beside the paper's figures and the checks of issue 9; ``--json OUT``
writes the same numbers, ``--report OUT.html`` a self-contained page with the plots. Progress goes
to stderr. The trials run in this process, in ``--workers N`` local processes or on a Dask cluster
(``--scheduler``), through the results cache (``--cache``, ``--no-cache``); ``add_run_options``
and ``open_cache`` serve ``harvestbot sweep`` too. ``--world-baseline`` runs the calibration
baseline instead
(:mod:`harvestbot.eval.baseline`). docs/evaluation.md explains the protocol and the two
configurations.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path
from typing import Any

from harvestbot.cli._common import output_path
from harvestbot.config import load_config
from harvestbot.config.models import RobotConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.eval import protocol
from harvestbot.eval.baseline import baseline_text, world_baseline
from harvestbot.eval.cache import CACHE_ENV, ResultCache, default_cache_path
from harvestbot.eval.cluster import parse_scheduler
from harvestbot.eval.configs import configs_named
from harvestbot.eval.evaluate import EvalOptions, evaluate
from harvestbot.eval.protocol import paper_targets
from harvestbot.eval.report import render_report
from harvestbot.eval.runner import RunProgress
from harvestbot.eval.text import summary_text

#: The Table 4 test list (4 areas per arm count) is run this many times, each round on new areas:
#: single areas are noisy (one failed pick in a 2-berry area doubles its time per berry) and with
#: two rounds (8 areas per arm count) the two-arm speedup of one configuration moved between
#: 1.45x and 1.55x with unrelated code changes; six rounds (24 areas) still fit the 5 minutes.
DEFAULT_CYCLE_REPEATS = 6
#: ``--seeds`` pools at most this many protocol draws (each takes about a minute on 2 CPUs).
MAX_SEEDS = 100
#: Progress lines at most this often on long runs (s), and always at the end.
PROGRESS_EVERY_S = 5.0


def register(sub: Any) -> None:
    """Add the ``eval`` command."""
    p = sub.add_parser(
        "eval",
        help="the paper's field evaluation (Tables 2-4) in the simulator",
        description=(
            "Run the paper's field protocol (34/44/37/40/20 targets of growth types A-E, two "
            "attempts at most, and the Table 4 cycle-time test areas) in the simulator for one "
            "or both configurations and print Tables 2-4 beside the paper's figures."
        ),
    )
    p.add_argument(
        "--config",
        choices=["paper", "harvestbot", "both"],
        default="both",
        help="which configuration(s) to run (default both)",
    )
    p.add_argument("--seed", type=int, default=1, help="evaluation seed (default 1)")
    p.add_argument(
        "--seeds",
        metavar="LIST",
        help=(
            "pool the protocol of several seeds, e.g. 1-8 or 1,3,5 (one draw of 37 targets "
            "knows a rate to about +-15 points; eight to about +-5)"
        ),
    )
    add_run_options(p)
    p.add_argument("--json", metavar="OUT", help="write the result document (JSON) here")
    p.add_argument("--report", metavar="OUT.html", help="write the HTML report here")
    p.add_argument(
        "--robot",
        metavar="FILE",
        default=None,
        help="robot configuration TOML (default: the simulated robot)",
    )
    p.add_argument(
        "--scale",
        type=float,
        default=1.0,
        help="fraction of the paper's targets per type (default 1: 34, 44, 37, 40, 20)",
    )
    p.add_argument(
        "--cycle-repeats",
        type=int,
        default=DEFAULT_CYCLE_REPEATS,
        help=f"runs of the Table 4 test list (default {DEFAULT_CYCLE_REPEATS}; 0: skip)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument(
        "--world-baseline",
        action="store_true",
        help=(
            "instead of the protocol: pick every target of the seed's scenes by a scripted "
            "straight lift under its true centre and count what the world alone allows"
        ),
    )
    p.set_defaults(handler=_eval)


def add_run_options(p: argparse.ArgumentParser) -> None:
    """``--workers``, ``--scheduler``, ``--cache`` and ``--no-cache`` (eval and sweep)."""
    p.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help=(
            "run the trials on a Dask cluster instead: tcp://host:8786 (a running `dask "
            "scheduler` with workers) or local:N (N worker processes on this machine)"
        ),
    )
    p.add_argument(
        "--cache",
        metavar="FILE",
        help=f"results cache (SQLite; default ${CACHE_ENV} or {default_cache_path()})",
    )
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="run every trial, neither reading nor writing the results cache",
    )


def check_run_options(args: argparse.Namespace) -> None:
    """ConfigurationError for a bad ``--workers`` / ``--scheduler`` / ``--cache`` choice."""
    if args.workers < 1:
        raise ConfigurationError(f"must be at least 1, got {args.workers}", key="--workers")
    if args.scheduler is not None:
        if args.workers != 1:
            raise ConfigurationError(
                "give --workers or --scheduler, not both (the cluster has its own workers)",
                key="--scheduler",
            )
        parse_scheduler(args.scheduler)
    if args.no_cache and args.cache:
        raise ConfigurationError("give --cache FILE or --no-cache, not both", key="--no-cache")


def open_cache(args: argparse.Namespace) -> ResultCache | None:
    """The results cache the options ask for (None with ``--no-cache``)."""
    if args.no_cache:
        return None
    cache = ResultCache(args.cache or default_cache_path())
    if not args.quiet:
        print(f"results cache: {cache.path} ({len(cache)} trials stored)", file=sys.stderr)
    return cache


def _eval(args: argparse.Namespace) -> int:
    if not 0.0 < args.scale <= 10.0:
        raise ConfigurationError("must be in (0, 10]", key="--scale")
    if args.cycle_repeats < 0:
        raise ConfigurationError("must be 0 or more", key="--cycle-repeats")
    check_run_options(args)
    seeds = parse_seeds(args.seeds) if args.seeds is not None else [args.seed]
    if args.seeds is not None and args.world_baseline:
        raise ConfigurationError("the world baseline runs one seed: use --seed", key="--seeds")
    robot = load_config(args.robot)
    configs = [c.name for c in configs_named(args.config)]
    json_out = output_path(args.json, "JSON result") if args.json else None
    report_out = output_path(args.report, "HTML report") if args.report else None
    if args.world_baseline:
        return _world_baseline(args, robot, json_out)
    progress = None if args.quiet else ProgressLine("eval")
    with contextlib.ExitStack() as stack:
        cache = open_cache(args)
        if cache is not None:
            stack.enter_context(cache)
        options = EvalOptions(
            configs=configs,
            seeds=seeds,
            workers=args.workers,
            targets=paper_targets(args.scale),
            cycle_repeats=args.cycle_repeats,
            scheduler=args.scheduler,
            cache=cache,
        )
        doc = evaluate(robot, options, progress)
    print(summary_text(doc))
    if json_out is not None:
        _write_json(json_out, doc)
    if report_out is not None:
        report_out.write_text(render_report(doc), encoding="utf-8")
        print(f"wrote {report_out}", file=sys.stderr)
    return 0


def parse_seeds(text: str) -> list[int]:
    """``1-8`` or ``1,3,5`` (or a mix, ``1-3,7``) as a list of distinct seeds in that order."""
    return protocol.parse_seeds(text, "--seeds", MAX_SEEDS)


def _world_baseline(args: argparse.Namespace, robot: RobotConfig, json_out: Path | None) -> int:
    doc = world_baseline(robot, args.seed, paper_targets(args.scale))
    print(baseline_text(doc))
    if json_out is not None:
        _write_json(json_out, doc)
    return 0


def _write_json(path: Path, doc: dict[str, Any]) -> None:
    path.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {path}", file=sys.stderr)


class ProgressLine:
    """One line on stderr every PROGRESS_EVERY_S and at the end, with the time left at the rate
    of the trials run so far (trials from the cache take no time)."""

    def __init__(self, command: str) -> None:
        self.command = command
        self.last_s = -PROGRESS_EVERY_S

    def __call__(self, p: RunProgress) -> None:
        if p.done < p.total and p.elapsed_s - self.last_s < PROGRESS_EVERY_S:
            return
        self.last_s = p.elapsed_s
        eta = p.eta_s
        left = "" if eta is None else f", about {eta:.0f} s left"
        cached = f" ({p.cached} from the cache)" if p.cached else ""
        print(
            f"{self.command}: {p.done}/{p.total} trials{cached}, {p.elapsed_s:.0f} s{left} "
            f"(last: {p.result.spec.label}, {p.result.run_state})",
            file=sys.stderr,
            flush=True,
        )
