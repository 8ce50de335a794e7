"""Helpers shared by the command modules."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harvestbot.core.errors import ConfigurationError

if TYPE_CHECKING:
    from harvestbot.config import RobotConfig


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
    from harvestbot.config import load_config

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
    """The path to write the ``what`` to, checked before any work is done.

    Its folder must exist: a mistyped folder is an error, never created (a stray ``--png
    /tmp/rpts/x.png`` would otherwise leave folders anywhere, even at the file system's root). Every
    command that writes a file takes its path through here and then calls ``say_written``.
    """
    p = Path(path)
    if p.is_dir():
        raise ConfigurationError(f"is a folder; expected a file path for the {what}", source=path)
    folder = p.parent
    if not folder.is_dir():
        problem = "is not a folder" if folder.exists() else "does not exist"
        raise ConfigurationError(
            f"cannot write the {what}: the folder {str(folder)!r} {problem} (it is not created; "
            "make it first or choose another path)",
            source=path,
        )
    return p


def say_written(path: Path | str, what: str) -> None:
    """Tell the user where the ``what`` went (on stderr, so stdout stays the command's result)."""
    print(f"wrote the {what} to {path}", file=sys.stderr)


def png_path(path: str, what: str) -> Path:
    """``output_path`` for a PNG: the name must end in .png (checked before any work is done)."""
    out = output_path(path, what)
    if out.suffix.lower() != ".png":
        raise ConfigurationError(f"the {what} is written as PNG; use a .png name", source=path)
    return out


def write_png(out: Path, image: Any, what: str) -> None:
    """Write ``image`` (BGR) to ``out`` (from ``png_path``) and say where it went."""
    import cv2  # only commands that draw pay for OpenCV

    if not cv2.imwrite(str(out), image):
        raise ConfigurationError(f"could not write the {what}", source=str(out))
    say_written(out, f"{what} ({image.shape[1]}x{image.shape[0]} px)")
