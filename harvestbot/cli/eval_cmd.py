"""``harvestbot eval``: the paper's field evaluation (Tables 2-4) in the simulator.

Prints the three tables beside the paper's figures and the checks of issue 9; ``--json OUT``
writes the same numbers, ``--report OUT.html`` a self-contained page with the plots. Progress goes
to stderr. ``--world-baseline`` runs the calibration baseline instead
(:mod:`harvestbot.eval.baseline`). docs/evaluation.md explains the protocol and the two
configurations.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from harvestbot.cli._common import output_path
from harvestbot.config import load_config
from harvestbot.config.models import RobotConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.eval.baseline import baseline_text, world_baseline
from harvestbot.eval.configs import configs_named
from harvestbot.eval.evaluate import EvalOptions, evaluate
from harvestbot.eval.protocol import paper_targets
from harvestbot.eval.report import render_report
from harvestbot.eval.text import summary_text
from harvestbot.eval.trial import TrialResult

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
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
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


def _eval(args: argparse.Namespace) -> int:
    if not 0.0 < args.scale <= 10.0:
        raise ConfigurationError("must be in (0, 10]", key="--scale")
    if args.cycle_repeats < 0:
        raise ConfigurationError("must be 0 or more", key="--cycle-repeats")
    if args.workers < 1:
        raise ConfigurationError(f"must be at least 1, got {args.workers}", key="--workers")
    seeds = parse_seeds(args.seeds) if args.seeds is not None else [args.seed]
    if args.seeds is not None and args.world_baseline:
        raise ConfigurationError("the world baseline runs one seed: use --seed", key="--seeds")
    robot = load_config(args.robot)
    configs = [c.name for c in configs_named(args.config)]
    json_out = output_path(args.json, "JSON result") if args.json else None
    report_out = output_path(args.report, "HTML report") if args.report else None
    if args.world_baseline:
        return _world_baseline(args, robot, json_out)
    options = EvalOptions(
        configs=configs,
        seeds=seeds,
        workers=args.workers,
        targets=paper_targets(args.scale),
        cycle_repeats=args.cycle_repeats,
    )
    progress = None if args.quiet else _Progress()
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
    seeds: list[int] = []
    for part in text.split(","):
        lo, dash, hi = part.strip().partition("-")
        try:
            first, last = int(lo), int(hi) if dash else int(lo)
        except ValueError:
            raise ConfigurationError(
                f"expected seeds like 1-8 or 1,3,5, got {text!r}", key="--seeds"
            ) from None
        if first < 0 or last < first:
            raise ConfigurationError(
                f"a range must go up from 0 or more, got {part.strip()!r}", key="--seeds"
            )
        seeds += [s for s in range(first, last + 1) if s not in seeds]
    if len(seeds) > MAX_SEEDS:
        raise ConfigurationError(f"at most {MAX_SEEDS} seeds, got {len(seeds)}", key="--seeds")
    return seeds


def _world_baseline(args: argparse.Namespace, robot: RobotConfig, json_out: Path | None) -> int:
    doc = world_baseline(robot, args.seed, paper_targets(args.scale))
    print(baseline_text(doc))
    if json_out is not None:
        _write_json(json_out, doc)
    return 0


def _write_json(path: Path, doc: dict[str, Any]) -> None:
    path.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {path}", file=sys.stderr)


class _Progress:
    """One line on stderr every PROGRESS_EVERY_S and at the end."""

    def __init__(self) -> None:
        self.last_s = -PROGRESS_EVERY_S

    def __call__(self, done: int, total: int, result: TrialResult, elapsed_s: float) -> None:
        if done < total and elapsed_s - self.last_s < PROGRESS_EVERY_S:
            return
        self.last_s = elapsed_s
        eta = elapsed_s / done * (total - done)
        print(
            f"eval: {done}/{total} trials, {elapsed_s:.0f} s, about {eta:.0f} s left "
            f"(last: {result.spec.label}, {result.run_state})",
            file=sys.stderr,
            flush=True,
        )
