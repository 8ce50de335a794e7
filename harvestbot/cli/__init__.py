"""The ``harvestbot`` command line: the composition root's entry point.

``COMMANDS`` below is the only place that knows every command group: its name, the module under
``harvestbot.cli`` whose ``register(sub)`` adds it, and its line in ``--help``. A module is imported
only when its command is chosen (see ``_lazy``), so ``harvestbot --help`` stays quick. Logging is
set up for every command (``_logging``). Any ``HarvestbotError`` becomes one line on stderr and
exit status 2 (argparse uses 2 for usage errors too); any other exception is a bug: one line and
exit status 1, with the traceback at ``--log-level debug``.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from harvestbot import __version__
from harvestbot.cli._lazy import LazyCommand, LazySubParsers, add_commands, lazy_subparsers
from harvestbot.cli._logging import add_logging_options, cli_logging, level_from_args


def _cmd(name: str, module: str, help: str) -> LazyCommand:
    return LazyCommand(name, f"harvestbot.cli.{module}", help)


#: Command groups in the order ``--help`` lists them. Adding one is one line here; its module
#: ``harvestbot/cli/<module>.py`` exposes ``register(sub)`` calling ``sub.add_parser(name, ...)``.
COMMANDS: tuple[LazyCommand, ...] = (
    _cmd("run", "run_cmd", "run the robot (--sim: the simulated polytunnel)"),
    _cmd("config", "config_cmd", "check robot configuration files"),
    _cmd("scene", "scene_cmd", "generate, check and draw scene files"),
    _cmd("detect", "detect_cmd", "detect ripe strawberries in images (PNG/JPEG)"),
    _cmd("records", "records_cmd", "read harvest record databases"),
    _cmd("replay", "replay_cmd", "today's perception on a recording's frames, compared"),
    _cmd("calibrate", "calibrate_cmd", "fit calibration data (light model, extrinsics, ...)"),
    _cmd("hw", "hw_cmd", "commission and exercise the hardware (or --sim emulators)"),
    _cmd("bench", "bench_cmd", "measure speed and memory targets"),
    _cmd("map", "map_cmd", "check, inspect, route, tour, draw and import maps"),
    _cmd(
        "separation",
        "separation_cmd",
        "obstacle-separation push and offset for given block occupancies",
    ),
    _cmd("plan", "plan_cmd", "perceive a scene and plan its harvest (order, waypoints)"),
    _cmd("console", "console_cmd", "serve the operator console (viser) in the browser"),
    _cmd("eval", "eval_cmd", "the paper's field evaluation (Tables 2-4) in the simulator"),
    _cmd("train", "train_cmd", "fit learned components on annotated data"),
    _cmd("sweep", "sweep_cmd", "[planning]/[vision] settings over seeds, with paired statistics"),
)

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2

log = logging.getLogger("harvestbot.cli")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser; a command's own options are built when it is chosen."""
    parser = argparse.ArgumentParser(
        prog="harvestbot",
        description="Autonomous strawberry harvesting: controller, simulator and tools.",
    )
    parser.add_argument("--version", action="version", version=f"harvestbot {__version__}")
    add_logging_options(parser, top_level=True)
    sub = lazy_subparsers(parser, dest="command", required=True, metavar="COMMAND")
    sub.on_load = _with_logging_options
    add_commands(sub, COMMANDS)
    return parser


def _with_logging_options(parser: argparse.ArgumentParser) -> None:
    """``--log-level``/``-v`` after the command too (``harvestbot run --sim -v``), at any depth."""
    add_logging_options(parser, top_level=False)
    for action in parser._actions:
        if isinstance(action, LazySubParsers):
            action.on_load = _with_logging_options  # for the parsers it builds later
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                _with_logging_options(child)


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    with cli_logging(level_from_args(args)):
        return _dispatch(args)


def _dispatch(args: argparse.Namespace) -> int:
    from harvestbot.core.errors import HarvestbotError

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
    except Exception:
        log.critical("internal error in %r (a bug; please report it)", args.command, exc_info=True)
        return EXIT_FAILURE
    return EXIT_OK if result is None else int(result)
