"""The ``harvestbot`` command line: the composition root's entry point.

Each command group lives in its own module exposing ``register(subparsers)``; the list below is
the only place that knows them all. Any ``HarvestbotError`` becomes one line on stderr and exit
status 2 (argparse uses 2 for usage errors too); other exceptions are bugs and keep their traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from harvestbot import __version__
from harvestbot.core.errors import HarvestbotError

#: Command-group modules under harvestbot.cli, in the order ``--help`` lists them.
COMMAND_MODULES = (
    "run_cmd",
    "config_cmd",
    "scene_cmd",
    "detect_cmd",
    "records_cmd",
    "calibrate_cmd",
    "hw_cmd",
    "bench_cmd",
    "map_cmd",
    "separation_cmd",
    "plan_cmd",
    "console_cmd",
    "eval_cmd",
)

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every command group registered."""
    parser = argparse.ArgumentParser(
        prog="harvestbot",
        description="Autonomous strawberry harvesting: controller, simulator and tools.",
    )
    parser.add_argument("--version", action="version", version=f"harvestbot {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        module = importlib.import_module(f"harvestbot.cli.{name}")
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = args.handler(args)
    except HarvestbotError as e:
        print(f"harvestbot: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("harvestbot: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader (e.g. ``| head``) went away; that is not an error of ours.
        sys.stderr.close()
        return EXIT_OK
    return EXIT_OK if result is None else int(result)
