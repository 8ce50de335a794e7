"""``harvestbot hw ...``: commissioning commands for a real robot (each also runs with ``--sim``
against the emulators).

Each hardware area is a module ``harvestbot.cli.hw_<area>`` exposing ``register(group)``, which
adds its own sub-commands (``can-scan``, ``arm``, ``station``, ``gripper``, ``camera``) to the
``hw`` group; a module is imported only when one of its sub-commands is chosen.
"""

from __future__ import annotations

from typing import Any

from harvestbot.cli._lazy import LazyCommand, add_commands, lazy_subparsers

#: The ``hw`` sub-commands; add a line here when a ``hw_<area>`` module adds one.
HW_COMMANDS: tuple[LazyCommand, ...] = (
    LazyCommand(
        "gripper",
        "harvestbot.cli.hw_gripper",
        "the gripper over serial: ping, sensors, cut, clamps",
    ),
    LazyCommand(
        "camera",
        "harvestbot.cli.hw_camera",
        "record RGB-D frames to a replay folder; check one",
    ),
    LazyCommand(
        "can-scan", "harvestbot.cli.hw_can", "list the CANopen nodes that answer on the bus"
    ),
    LazyCommand("arm", "harvestbot.cli.hw_can", "home, move, status, reset or repeat-test one arm"),
    LazyCommand(
        "station", "harvestbot.cli.hw_can", "home the punnet station and move it up or down"
    ),
)


def register(sub: Any) -> None:
    """Add the ``hw`` command group."""
    p = sub.add_parser("hw", help="commission and exercise the hardware (or --sim emulators)")
    group = lazy_subparsers(p, dest="hw_command", required=True, metavar="DEVICE")
    add_commands(group, HW_COMMANDS)
