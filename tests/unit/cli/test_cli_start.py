"""A quick command line: a command imports only what it needs; logging set up for every command."""

import argparse
import importlib
import logging
import re
import subprocess
import sys
from pathlib import Path

import pytest

from harvestbot.cli import COMMANDS, _dispatch, build_parser
from harvestbot.cli._lazy import LazyCommand
from harvestbot.cli._logging import cli_logging, level_from_args
from harvestbot.cli.bench_cmd import BENCHES
from harvestbot.cli.calibrate_cmd import CALIBRATE_COMMANDS
from harvestbot.cli.hw_cmd import HW_COMMANDS

ROOT = Path(__file__).resolve().parents[3]
HEAVY = ("numpy", "cv2", "viser", "networkx", "scipy", "asyncio", "pymunk", "web.console")


def _imported_after(argv: list[str]) -> list[str]:
    """Which HEAVY modules a fresh interpreter holds after running ``harvestbot ARGV``."""
    code = (
        "import sys\nfrom harvestbot.cli import main\n"
        f"try:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
        f"print('imported:' + ','.join(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    )
    last = done.stdout.strip().splitlines()[-1]
    return [m for m in last.removeprefix("imported:").split(",") if m]


def test_help_imports_no_command_module():
    assert _imported_after(["--help"]) == []


def test_config_check_imports_neither_numpy_nor_the_console():
    assert _imported_after(["config", "check", "fixtures/config/sim.toml"]) == []


def _registered_help(command: LazyCommand) -> str | None:
    module = importlib.import_module(command.module)
    group = argparse.ArgumentParser(prog="x").add_subparsers()
    module.register(group)
    return next((a.help for a in group._choices_actions if a.dest == command.name), None)


@pytest.mark.parametrize(
    "command", COMMANDS + HW_COMMANDS + CALIBRATE_COMMANDS, ids=lambda c: c.name
)
def test_each_listed_command_is_registered_by_its_module_with_the_same_help(command):
    assert _registered_help(command) == command.help


@pytest.mark.parametrize("name", list(BENCHES))
def test_each_bench_help_is_its_modules_help(name):
    assert BENCHES[name] == importlib.import_module(f"harvestbot.cli.bench_{name}").HELP


def _level(*argv: str) -> int:
    return level_from_args(build_parser().parse_args(list(argv)))


def test_log_level_options_before_and_after_the_command():
    check = ("config", "check", "f.toml")
    assert _level(*check) == logging.WARNING
    assert _level("-v", *check) == logging.INFO
    assert _level(*check, "-v") == logging.INFO
    assert _level(*check, "-vv") == logging.DEBUG
    assert _level("hw", "arm", "status", "--log-level", "error") == logging.ERROR
    assert _level("--log-level", "debug", *check, "-v") == logging.DEBUG


LINE = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d\.\d{3} (\w+) +([\w.]+): (.*)$")


def test_one_line_per_message_with_time_level_and_logger_on_stderr(capsys):
    with cli_logging(logging.WARNING):
        logging.getLogger("harvestbot.control").info("not shown at the default level")
        logging.getLogger("harvestbot.control").warning("the gripper did not sense it")
        logging.getLogger("harvestbot.audit").info("operator logged in from 127.0.0.1")
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.splitlines()
    assert [LINE.match(s).groups() for s in lines] == [
        ("WARNING", "harvestbot.control", "the gripper did not sense it"),
        ("INFO", "harvestbot.audit", "operator logged in from 127.0.0.1"),
    ]
    logging.getLogger("harvestbot.audit").info("after the command: not ours to print")
    assert capsys.readouterr().err == ""


def _log_exception() -> None:
    try:
        raise ValueError("frame 7 is not msgpack")
    except ValueError:
        logging.getLogger("web.console").exception("malformed frame from client 3")


def test_tracebacks_only_at_debug_level(capsys):
    with cli_logging(logging.INFO):
        _log_exception()
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.splitlines()) == 1
    assert err.rstrip().endswith(
        "malformed frame from client 3 (ValueError: frame 7 is not msgpack; "
        "traceback with --log-level debug)"
    )
    with cli_logging(logging.DEBUG):
        _log_exception()
    assert "Traceback (most recent call last)" in capsys.readouterr().err


def test_a_bug_in_a_command_is_one_line_and_exit_1(capsys):
    def broken(args):
        raise RuntimeError("boom")

    with cli_logging(logging.WARNING):
        code = _dispatch(argparse.Namespace(command="plan", handler=broken))
    err = capsys.readouterr().err
    assert code == 1 and len(err.splitlines()) == 1
    assert "internal error in 'plan'" in err and "RuntimeError: boom" in err


def test_a_warning_of_a_run_prints_once(capsys):
    """run --sim prints the event log's progress (stdout); the log shows warnings (stderr)."""
    from harvestbot.cli.run_cmd import _progress
    from harvestbot.control.events import EventLog
    from harvestbot.core.clock import VirtualClock
    from harvestbot.state import EventLevel

    events = EventLog(VirtualClock(12.5))
    events.add_listener(_progress)  # as run --sim does
    with cli_logging(logging.WARNING):
        for level in EventLevel:
            events.emit(level, "arm1", f"a1-t5: {level.value} news")
    out, err = capsys.readouterr()
    for level in EventLevel:
        assert (out + err).count(f"a1-t5: {level.value} news") == 1, out + err
    assert "a1-t5: info news" in out and "WARNING harvestbot: arm1: a1-t5: warning news" in err
