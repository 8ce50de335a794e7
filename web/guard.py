"""Hardening of the viser server: no share tunnel, and an audit of every client GUI message.

viser already drops a GUI message whose widget is unknown to the sending client's scope (a
viewer cannot reach an operator's per-client buttons). This module makes that visible and
strict: each incoming GUI message is checked against the widgets the console gave that client
(by the edge, ``web.wire``, before viser sees it; and again by handlers on viser's server, in
case a message gets past the edge); anything else is dropped and audited on
``harvestbot.audit``. It also removes viser's
``ShareUrlRequest`` handler, which would otherwise open a public tunnel to share.viser.studio
for any client that sends the message, hidden button or not.

This touches two private viser 1.1.1 details (the websocket server's message handlers); the unit
tests in tests/unit/web check both, so a viser upgrade that changes them fails loudly.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable
from typing import Any

import viser
from viser import _messages as viser_messages

from web.audit import ThrottledWarnings, log, who

#: Client messages that act on a GUI widget, and the field naming it.
_GUI_MESSAGES: tuple[tuple[type[Any], str], ...] = (
    (viser_messages.GuiUpdateMessage, "uuid"),
    (viser_messages.GuiButtonHoldMessage, "uuid"),
    (viser_messages.GuiFormSubmitMessage, "uuid"),
    (viser_messages.FileTransferStartUpload, "source_component_uuid"),
)


class ClientGuard:
    """Remembers which widget belongs to which client and audits what clients send."""

    def __init__(
        self,
        remote_of: Callable[[int | None], str | None] = lambda _: None,
        warnings: ThrottledWarnings | None = None,
    ) -> None:
        self._lock = threading.Lock()
        self._owner: dict[str, int] = {}
        self._rejected: Counter[int] = Counter()
        self._rejected_total = 0
        self._remote_of = remote_of
        self._warn = ThrottledWarnings() if warnings is None else warnings
        self.refused_shares = 0

    def give(self, client_id: int, *handles: Any) -> None:
        """Record that ``handles`` (viser GUI handles) were given to ``client_id``."""
        with self._lock:
            for h in handles:
                self._owner[h._impl.uuid] = client_id

    def take_back(self, client_id: int, *handles: Any) -> None:
        """Forget ``handles`` (removed) or, with none, everything of ``client_id``."""
        with self._lock:
            if handles:
                for h in handles:
                    self._owner.pop(h._impl.uuid, None)
            else:
                for uuid in [u for u, c in self._owner.items() if c == client_id]:
                    del self._owner[uuid]

    def forget(self, client_id: int) -> None:
        """Drop everything kept about ``client_id`` (it disconnected); totals stay."""
        self.take_back(client_id)
        with self._lock:
            self._rejected.pop(client_id, None)
        self._warn.forget(client_id)

    def entries(self) -> int:
        """How many per-client entries are kept (widget owners, rejection counts, throttles)."""
        with self._lock:
            return len(self._owner) + len(self._rejected) + len(self._warn)

    def owns(self, client_id: int | None, uuid: str) -> bool:
        """Whether the widget ``uuid`` was given to ``client_id``."""
        with self._lock:
            return client_id is not None and self._owner.get(uuid) == client_id

    def rejected(self, client_id: int | None = None) -> int:
        """How many messages were rejected (from ``client_id``, or from everyone)."""
        with self._lock:
            if client_id is None:
                return self._rejected_total
            return self._rejected.get(client_id, 0)

    def audit(self, client_id: int, uuid: str, what: str) -> bool:
        """Check one incoming message; log and count it when it is not for a widget of the
        sender. Returns whether it is acceptable."""
        if self.owns(client_id, uuid):
            return True
        with self._lock:
            self._rejected[client_id] += 1
            self._rejected_total += 1
            owner = self._owner.get(uuid)
        whose = "another client's control" if owner is not None else "a widget it was not given"
        self._warn.warn(
            client_id, "%s: ignored %s for %s (%s)", who(client_id, self._remote_of(client_id)),
            what, whose, uuid[:64],
        )  # fmt: skip
        return False

    def install(self, server: viser.ViserServer) -> None:
        """Hook the audit into ``server`` and disable its share tunnel."""
        ws = server._websock_server
        for cls, field in _GUI_MESSAGES:
            ws.register_handler(cls, self._make_handler(field, cls.__name__))
        # Remove viser's own ShareUrlRequest/ShareUrlDisconnect handlers: a crafted client could
        # send them even with the share button hidden. Then refuse and log.
        for cls in (viser_messages.ShareUrlRequest, viser_messages.ShareUrlDisconnect):
            if cls in ws._incoming_handlers:
                ws.unregister_handler(cls)
        ws.register_handler(viser_messages.ShareUrlRequest, lambda cid, _: self.refuse_share(cid))
        server.request_share_url = _share_disabled  # type: ignore[method-assign]

    def _make_handler(self, field: str, what: str) -> Any:
        def handler(client_id: int, message: Any) -> None:
            self.audit(client_id, str(getattr(message, field, "")), what)

        return handler

    def refuse(self, client_id: int, what: str) -> None:
        """Count and audit (throttled) another refused message of ``client_id``."""
        with self._lock:
            self._rejected[client_id] += 1
            self._rejected_total += 1
        self._warn.warn(client_id, "%s: %s", who(client_id, self._remote_of(client_id)), what)

    def refuse_share(self, client_id: int) -> None:
        """Count and audit a share-tunnel request (sharing is disabled)."""
        with self._lock:
            self.refused_shares += 1
        self._warn.warn(
            client_id, "%s: refused a share-tunnel request (sharing is disabled)",
            who(client_id, self._remote_of(client_id)),
        )  # fmt: skip


def _share_disabled(*args: object, **kwargs: object) -> None:
    """Stands in for ``ViserServer.request_share_url``: the console never opens a tunnel."""
    log.warning("share URL requested in-process; sharing is disabled for the console")
    return None
