"""Helpers shared by the command modules."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from harvestbot.config import RobotConfig, load_config
from harvestbot.core.errors import ConfigurationError


def add_config_option(parser: argparse.ArgumentParser) -> None:
    """``--config FILE`` (default: the simulated robot, fixtures/config/sim.toml)."""
    parser.add_argument(
        "--config",
        metavar="FILE",
        default=None,
        help="robot configuration TOML (default: the simulated robot)",
    )


def add_json_option(parser: argparse.ArgumentParser) -> None:
    """``--json``: print machine-readable results instead of text."""
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def config_from_args(args: argparse.Namespace) -> RobotConfig:
    """Load the config named by ``--config`` (or the default)."""
    return load_config(getattr(args, "config", None))


def print_json(data: Any) -> None:
    """Print one JSON document to stdout."""
    json.dump(data, sys.stdout, indent=2, sort_keys=False, default=_json_default)
    sys.stdout.write("\n")


def _json_default(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if hasattr(value, "value"):
        return value.value
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def output_path(path: str, what: str) -> Path:
    """A path to write to, its folder created; ConfigurationError when that is impossible."""
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigurationError(
            f"cannot create the folder for the {what}: {e}", source=path
        ) from None
    if p.is_dir():
        raise ConfigurationError(
            f"is a directory; expected a file path for the {what}", source=path
        )
    return p
