"""``harvestbot calibrate ...``: offline calibration from recorded data (the ``calibration``
package does the fitting).

Each area is a module ``harvestbot.cli.calibrate_<area>`` exposing ``register(group)``, which adds
its sub-commands (``light``, ``extrinsics``, ``repeatability``) to the ``calibrate`` group; a module
is imported only when one of its sub-commands is chosen.
"""

from __future__ import annotations

from typing import Any

from harvestbot.cli._lazy import LazyCommand, add_commands, lazy_subparsers

#: The ``calibrate`` sub-commands; add a line here when a ``calibrate_<area>`` module adds one.
CALIBRATE_COMMANDS: tuple[LazyCommand, ...] = (
    LazyCommand(
        "repeatability",
        "harvestbot.cli.calibrate_repeatability",
        "ISO 9283 repeatability (RP) from a log of repeated approaches to one point",
    ),
    LazyCommand(
        "light", "harvestbot.cli.calibrate_vision", "fit equations (1)-(2) from ir,h,s,v samples"
    ),
    LazyCommand(
        "extrinsics",
        "harvestbot.cli.calibrate_vision",
        "fit the camera-to-arm transform from marker pairs",
    ),
)


def register(sub: Any) -> None:
    """Add the ``calibrate`` command group."""
    p = sub.add_parser("calibrate", help="fit calibration data (light model, extrinsics, ...)")
    group = lazy_subparsers(p, dest="calibrate_command", required=True, metavar="WHAT")
    add_commands(group, CALIBRATE_COMMANDS)
