"""``harvestbot calibrate ...``: offline calibration from recorded data (the ``calibration``
package does the fitting).

Each area is a module ``harvestbot.cli.calibrate_<area>`` exposing ``register(group)``, which adds
its sub-commands (``light``, ``extrinsics``, ``repeatability``) to the ``calibrate`` group.
"""

from __future__ import annotations

import importlib
from typing import Any

#: Calibration areas; add a name here when adding a ``calibrate_<area>`` module.
CALIBRATE_MODULES: tuple[str, ...] = ("repeatability", "vision")


def register(sub: Any) -> None:
    """Add the ``calibrate`` command group."""
    p = sub.add_parser("calibrate", help="fit calibration data (light model, extrinsics, ...)")
    group = p.add_subparsers(dest="calibrate_command", required=True, metavar="WHAT")
    for name in CALIBRATE_MODULES:
        importlib.import_module(f"harvestbot.cli.calibrate_{name}").register(group)
