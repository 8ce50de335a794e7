"""``harvestbot bench NAME [--json]``: the benchmark commands that check speed and memory targets.

Each benchmark is a module ``harvestbot.cli.bench_<name>`` with
- ``HELP``: one line for ``--help`` (the same line as in ``BENCHES`` below);
- ``add_arguments(parser)``: its own options (``--json`` is added here);
- ``run(args) -> dict``: measures and returns the figures (JSON-ready);
- ``report(result) -> str``: the same figures as text for a person.
A benchmark's module is imported only when that benchmark is chosen.
"""

from __future__ import annotations

import argparse
import importlib
from typing import Any

from harvestbot.cli._common import add_json_option, print_json
from harvestbot.cli._lazy import ParserFactory, lazy_subparsers

#: Benchmarks in --help order, with their ``HELP``; add a line here with a ``bench_<name>`` module.
BENCHES: dict[str, str] = {
    "navigation": "route, tour and tmap2 import timings (targets 50 ms, 5 ms, 1 s)",
    "planning": "harvest-order makespans (1 arm, 2 arms paper/optimal), speedups, planning time",
    "gripper": "gripper serial link: round-trip latency and IR stream rate (emulator on a pty)",
    "perception": "perception speed per stage vs a bare cvtColor+inRange pass (and --accuracy)",
    "physics": "physics cost of the simulated world per simulated second (scripted picks)",
    "can": "CAN status latency under perception load, frames lost, pause / quick-stop latency",
    "console": "console: e-stop click-to-halt time and 40 Hz status latency with 0 and 3 browsers",
    "view": "console 3D view: bytes/s the browser receives and its frame rate, idle and in a run",
    "harvest": "the simulated harvest: speed over real time (direct and wire), safety, memory",
}


def register(sub: Any) -> None:
    """Add the ``bench`` command group."""
    p = sub.add_parser("bench", help="measure speed and memory targets")
    group = lazy_subparsers(p, dest="bench_name", required=True, metavar="NAME")
    for name, help_ in BENCHES.items():
        group.add_lazy(name, help_, _bench_parser(name))


def _bench_parser(name: str) -> ParserFactory:
    def factory(prog_prefix: str) -> argparse.ArgumentParser:
        module = importlib.import_module(f"harvestbot.cli.bench_{name}")
        bench = argparse.ArgumentParser(prog=f"{prog_prefix} {name}", description=module.HELP)
        module.add_arguments(bench)
        add_json_option(bench)
        bench.set_defaults(handler=_runner(module))
        return bench

    return factory


def _runner(module: Any) -> Any:
    def handler(args: argparse.Namespace) -> None:
        result = module.run(args)
        if args.json:
            print_json(result)
        else:
            print(module.report(result))

    return handler
