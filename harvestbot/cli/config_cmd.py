"""``harvestbot config check FILE``: validate a robot configuration and print it resolved."""

from __future__ import annotations

import argparse
from typing import Any

from harvestbot.cli._common import add_json_option, print_json
from harvestbot.config import load_config


def register(sub: Any) -> None:
    """Add the ``config`` command group."""
    p = sub.add_parser("config", help="check robot configuration files")
    group = p.add_subparsers(dest="config_command", required=True, metavar="ACTION")
    check = group.add_parser("check", help="validate FILE and print the resolved configuration")
    check.add_argument("file", metavar="FILE")
    add_json_option(check)
    check.set_defaults(handler=_check)


def _check(args: argparse.Namespace) -> None:
    config = load_config(args.file)
    resolved = config.model_dump(mode="json")
    if args.json:
        print_json({"file": args.file, "valid": True, "config": resolved})
        return
    print(f"{args.file}: valid robot configuration {config.name!r}")
    for line in _flatten(resolved):
        print(f"  {line}")


def _flatten(data: Any, prefix: str = "") -> list[str]:
    if isinstance(data, dict):
        lines: list[str] = []
        for k, v in data.items():
            lines += _flatten(v, f"{prefix}{k}.")
        return lines
    if isinstance(data, list) and data and all(isinstance(x, dict) for x in data):
        lines = []
        for i, v in enumerate(data):
            lines += _flatten(v, f"{prefix}{i}.")
        return lines
    return [f"{prefix[:-1]} = {data!r}"]
