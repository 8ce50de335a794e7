"""Panels other modules add to the operator console (the yield strip, the replay player).

A ``ConsolePanel`` is built once on the console's viser server (``Console(panels=[factory])``,
``factory(server)``), drawn from the console's render thread at its own rate (``hz``), and may
give each browser widgets of its own (``connect``): the console's edge admits a browser's
widget message only when the panel that gave the widget ``accepts`` it.
"""

from __future__ import annotations

import viser

from harvestbot.state import SceneView, Snapshot
from web.guard import ClientGuard


class ConsolePanel:
    """A panel of the console; the defaults add no per-browser widgets and draw nothing."""

    #: How often ``draw`` is called (per second, on the render thread).
    hz: float = 1.0

    def draw(self, snap: Snapshot, view: SceneView) -> None:
        """Refresh the panel (render thread; outside the scene's atomic block)."""

    def connect(self, client: viser.ClientHandle, guard: ClientGuard) -> None:
        """A browser connected: build its own widgets (``guard.give`` them)."""

    def disconnect(self, client_id: int) -> None:
        """A browser left: drop its widgets."""

    def accepts(self, client_id: int, uuid: str, value: object) -> bool:
        """Whether ``value`` for widget ``uuid`` is one this panel gave ``client_id``."""
        return False

    def close(self) -> None:
        """The console stops: release what the panel holds."""
