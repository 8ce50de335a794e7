"""``harvestbot sweep SWEEP.toml``: a grid of ``[planning]`` / ``[vision]`` settings over a seed
range, on the same scenes, through the results cache, locally or on a Dask cluster.

Prints each setting's rates per growth type with 95 % Wilson intervals, its Table 4 times and its
paired comparison with the baseline setting (won / lost targets, exact sign test);
``--report OUT.html`` adds the plots, ``--csv OUT`` one row per setting and type, ``--json``
prints the result document instead of the text. Progress with the time left goes to stderr.
docs/evaluation.md describes the sweep file.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from typing import Any

from harvestbot.cli._common import output_path
from harvestbot.cli.eval_cmd import ProgressLine, add_run_options, check_run_options, open_cache
from harvestbot.config import load_config
from harvestbot.eval.sweep import run_sweep
from harvestbot.eval.sweep_report import render_sweep_report
from harvestbot.eval.sweep_text import sweep_csv, sweep_text
from harvestbot.eval.sweepspec import load_sweep


def register(sub: Any) -> None:
    """Add the ``sweep`` command."""
    p = sub.add_parser(
        "sweep",
        help="[planning]/[vision] settings over seeds, with paired statistics",
        description=(
            "Run the evaluation protocol for every setting of a sweep file's grid on the same "
            "scenes of its seeds and compare each setting with the baseline target by target."
        ),
    )
    p.add_argument("sweep", metavar="SWEEP.toml", help="the sweep file (docs/evaluation.md)")
    p.add_argument(
        "--robot",
        metavar="FILE",
        default=None,
        help="robot configuration TOML (default: the simulated robot)",
    )
    add_run_options(p)
    p.add_argument("--report", metavar="OUT.html", help="write the HTML report here")
    p.add_argument("--csv", metavar="OUT", help="write one row per setting and growth type here")
    p.add_argument(
        "--json", action="store_true", help="print the result document (JSON) instead of text"
    )
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(handler=_sweep)


def _sweep(args: argparse.Namespace) -> int:
    check_run_options(args)
    sweep = load_sweep(args.sweep)
    robot = load_config(args.robot)
    report_out = output_path(args.report, "HTML report") if args.report else None
    csv_out = output_path(args.csv, "CSV table") if args.csv else None
    if not args.quiet:
        print(
            f"sweep {sweep.name!r}: {len(sweep.settings)} setting(s) x {len(sweep.seeds)} "
            f"seed(s) x ({sweep.scenes_per_seed()} scenes + {sweep.areas_per_seed()} Table 4 "
            "areas)",
            file=sys.stderr,
        )
    with contextlib.ExitStack() as stack:
        cache = open_cache(args)
        if cache is not None:
            stack.enter_context(cache)
        doc = run_sweep(
            sweep,
            robot,
            workers=args.workers,
            scheduler=args.scheduler,
            cache=cache,
            progress=None if args.quiet else ProgressLine("sweep"),
        )
    if args.json:
        print(json.dumps(doc, indent=1))
    else:
        print(sweep_text(doc))
    if report_out is not None:
        report_out.write_text(render_sweep_report(doc), encoding="utf-8")
        print(f"wrote {report_out}", file=sys.stderr)
    if csv_out is not None:
        csv_out.write_text(sweep_csv(doc), encoding="utf-8")
        print(f"wrote {csv_out}", file=sys.stderr)
    return 0
