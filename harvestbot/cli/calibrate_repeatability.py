"""``harvestbot calibrate repeatability LOG.csv``: ISO 9283 position repeatability per axis and
overall, with and without homing between trials (paper section 11.1)."""

from __future__ import annotations

import argparse
from typing import Any

from calibration.repeatability import analyse_log
from harvestbot.cli._common import add_json_option, print_json


def register(group: Any) -> None:
    """Add ``calibrate repeatability``."""
    p = group.add_parser(
        "repeatability",
        help="ISO 9283 repeatability (RP) from a log of repeated approaches to one point",
        description="LOG.csv has the header trial,axis,reading_mm or trial,x,y,z and an "
        "optional homing column (yes/no). Writes RP = mean distance + 3 sd per axis and overall.",
    )
    p.add_argument("log", metavar="LOG.csv", help="repeatability log")
    add_json_option(p)
    p.set_defaults(handler=_run)


def _label(homing: bool | None) -> str:
    return {True: "with homing", False: "without homing", None: "all trials"}[homing]


def _run(args: argparse.Namespace) -> None:
    results = analyse_log(args.log)
    if args.json:
        print_json({"log": args.log, "groups": [r.as_dict() for r in results]})
        return
    for r in results:
        print(f"{_label(r.homing)}:")
        for axis, f in r.per_axis.items():
            print(
                f"  {axis}: RP {f.rp_mm:.3f} mm  (mean {f.mean_distance_mm:.3f} + 3 x sd "
                f"{f.sd_mm:.3f}, {f.trials} trials)"
            )
        if r.overall is not None:
            o = r.overall
            print(f"  overall: RP {o.rp_mm:.3f} mm  ({o.trials} trials)")
