"""``harvestbot records summary DB [--json]``: what a harvest database holds."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from harvestbot.cli._common import add_json_option, print_json
from harvestbot.core.errors import ConfigurationError
from harvestbot.records import HarvestStore, format_summary, summarise


def register(sub: Any) -> None:
    """Add the ``records`` command group."""
    p = sub.add_parser("records", help="read harvest record databases")
    group = p.add_subparsers(dest="records_command", required=True, metavar="ACTION")
    s = group.add_parser("summary", help="targets, success rates, seconds per berry, punnets")
    s.add_argument("db", metavar="DB")
    s.add_argument("--run", type=int, default=None, help="only this run id")
    add_json_option(s)
    s.set_defaults(handler=_summary)


def _summary(args: argparse.Namespace) -> None:
    if not Path(args.db).exists():
        raise ConfigurationError("file not found", source=args.db)
    store = HarvestStore(args.db)
    try:
        result = summarise(store, args.run)
    finally:
        store.close()
    if args.json:
        print_json({"db": args.db, **result})
    else:
        print(f"{args.db}:")
        print(format_summary(result))
