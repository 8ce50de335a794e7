"""``harvestbot hw ...``: commissioning commands for a real robot (each also runs with ``--sim``
against the emulators).

Each hardware area is a module ``harvestbot.cli.hw_<area>`` exposing ``register(group)``, which
adds its own sub-commands (``can-scan``, ``arm``, ``station``, ``gripper``, ``camera``) to the
``hw`` group.
"""

from __future__ import annotations

import importlib
from typing import Any

#: Hardware areas; add a name here when adding a ``hw_<area>`` module.
HW_MODULES: tuple[str, ...] = ("gripper", "camera", "can")


def register(sub: Any) -> None:
    """Add the ``hw`` command group."""
    p = sub.add_parser("hw", help="commission and exercise the hardware (or --sim emulators)")
    group = p.add_subparsers(dest="hw_command", required=True, metavar="DEVICE")
    for name in HW_MODULES:
        importlib.import_module(f"harvestbot.cli.hw_{name}").register(group)
