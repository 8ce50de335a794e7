"""``harvestbot bench NAME [--json]``: the benchmark commands that check speed and memory targets.

Each benchmark is a module ``harvestbot.cli.bench_<name>`` with
- ``HELP``: one line for ``--help``;
- ``add_arguments(parser)``: its own options (``--json`` is added here);
- ``run(args) -> dict``: measures and returns the figures (JSON-ready);
- ``report(result) -> str``: the same figures as text for a person.
"""

from __future__ import annotations

import argparse
import importlib
from typing import Any

from harvestbot.cli._common import add_json_option, print_json

#: Benchmarks in --help order; add a name here when adding a ``bench_<name>`` module.
BENCHES: tuple[str, ...] = (
    "navigation",
    "planning",
    "gripper",
    "perception",
    "physics",
    "can",
    "console",
    "harvest",
)


def register(sub: Any) -> None:
    """Add the ``bench`` command group."""
    p = sub.add_parser("bench", help="measure speed and memory targets")
    group = p.add_subparsers(dest="bench_name", required=True, metavar="NAME")
    for name in BENCHES:
        module = importlib.import_module(f"harvestbot.cli.bench_{name}")
        bench = group.add_parser(name, help=module.HELP)
        module.add_arguments(bench)
        add_json_option(bench)
        bench.set_defaults(handler=_runner(module))


def _runner(module: Any) -> Any:
    def handler(args: argparse.Namespace) -> None:
        result = module.run(args)
        if args.json:
            print_json(result)
        else:
            print(module.report(result))

    return handler
