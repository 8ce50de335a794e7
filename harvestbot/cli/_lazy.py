"""Command groups whose modules are imported only when the user chooses them.

``harvestbot --help`` needs only each command's name and one line of help; importing every command
module to get them cost over a second (viser, the console, OpenCV, networkx). A ``LazyCommand``
names the module that registers the command; the parser holds a cheap placeholder until argparse
selects the command, then the module is imported and its real parser takes the placeholder's place.

A module registers its commands as before, with ``register(sub)`` calling ``sub.add_parser(name,
...)`` (it may register several names; each has its own ``LazyCommand``).
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class LazyCommand:
    """One command: its name, the module whose ``register(sub)`` adds it, its line in --help."""

    name: str
    module: str
    help: str


#: Builds the real parser of one command; given the prog prefix (``harvestbot bench``).
ParserFactory = Callable[[str], argparse.ArgumentParser]


class LazySubParsers(argparse._SubParsersAction):  # type: ignore[type-arg]
    """A sub-command action that builds a command's parser only when that command is chosen."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._factories: dict[str, ParserFactory] = {}
        #: Called on every parser a factory builds (the CLI adds its logging options this way).
        self.on_load: Callable[[argparse.ArgumentParser], None] = lambda parser: None

    def add_lazy(self, name: str, help: str, factory: ParserFactory) -> None:
        """Register ``name`` with its --help line; ``factory`` runs only if it is chosen."""
        self.add_parser(name, help=help, add_help=False)
        self._factories[name] = factory

    def load(self, name: str) -> argparse.ArgumentParser:
        """The real parser of ``name`` (built now if it was still a placeholder)."""
        factory = self._factories.pop(name, None)
        if factory is not None:
            parser = factory(self._prog_prefix)
            self.on_load(parser)
            self._name_parser_map[name] = parser
        return self._name_parser_map[name]

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        if values and values[0] in self._factories:
            self.load(values[0])
        super().__call__(parser, namespace, values, option_string)


def lazy_subparsers(parser: argparse.ArgumentParser, **kwargs: Any) -> LazySubParsers:
    """``parser.add_subparsers(**kwargs)`` whose commands can be added with ``add_lazy``."""
    sub = parser.add_subparsers(action=LazySubParsers, **kwargs)
    assert isinstance(sub, LazySubParsers)
    return sub


def add_commands(sub: LazySubParsers, commands: Sequence[LazyCommand]) -> None:
    """Add each command; its module is imported and registered only when it is chosen."""
    for command in commands:
        sub.add_lazy(command.name, command.help, _registered_by(command))


def _registered_by(command: LazyCommand) -> ParserFactory:
    def factory(prog_prefix: str) -> argparse.ArgumentParser:
        module = importlib.import_module(command.module)
        # The module adds its parser(s) to a scratch group with the same prog prefix; the one
        # named here replaces the placeholder (others it adds are built again when chosen).
        scratch = argparse.ArgumentParser(prog=prog_prefix, add_help=False)
        group = scratch.add_subparsers()
        module.register(group)
        if command.name not in group.choices:
            raise RuntimeError(f"{command.module}.register() added no command {command.name!r}")
        return group.choices[command.name]

    return factory
