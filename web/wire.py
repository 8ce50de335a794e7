"""The console's edge on viser's websocket server: the handshake, and every message a client
sends, checked before viser decodes, stores, replays or dispatches it.

viser 1.1.1 offers no hook for either. It serves the page and the websocket with
``websockets.asyncio.server.serve(ws_handler, host, port, process_request=..., max_size=50 MB)``
in ``viser.infra._infra``. ``install`` puts a stand-in for that one name into viser's module
(the ``websockets`` package itself is untouched); while a Console constructs its ViserServer
(``serving(edge)``), the stand-in gives ``serve``:

- ``process_request``: Host/Origin check (``web.origin``) on every HTTP route and handshake,
  403 otherwise; the connection cap (a new websocket evicts the oldest non-operator, else 503);
- ``max_size``: the console's message cap (a larger message closes that connection, 1009);
- ``create_connection``: a connection whose ``recv`` hands viser only messages the console
  uses (the camera, values of widgets that client was given), at most ``messages_per_s`` per
  client, and lets the emergency stop overtake everything (handled here, first, unlimited);
- the connection handler: per-connection state registered and freed on the loop, in order, and
  a failing connection logged in one line (the traceback only at debug level).

The tests in tests/unit/web check these viser details, so a viser upgrade that moves them fails.
"""

from __future__ import annotations

import asyncio
import enum
import http
import logging
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import msgspec
import websockets
import websockets.asyncio.server as ws_server
from viser import _messages as vm
from viser.infra import _infra
from websockets.frames import CloseCode

from harvestbot.config.models import ConsoleConfig
from web.audit import ThrottledWarnings, log, who
from web.origin import OriginPolicy

debug_log = logging.getLogger("web.console.wire")

#: Everything a browser of this console needs to send: its camera and its widgets' values.
ALLOWED_KINDS = frozenset({"ViewerCameraMessage", "GuiUpdateMessage"})


class _Head(msgspec.Struct):
    """The fields of a client message the edge looks at (the rest is skipped, not kept)."""

    type: str
    uuid: str | None = None
    updates: dict[str, Any] | None = None


_HEAD = msgspec.msgpack.Decoder(_Head)


class Verdict(enum.Enum):
    """What the edge does with one incoming message."""

    PASS = "pass"  # to viser
    DROP = "drop"  # handled or refused here
    CLOSE = "close"  # malformed: close the sender only


@dataclass(slots=True)
class Peer:
    """One open websocket and what the edge keeps about it (freed when it closes)."""

    remote: str
    opened_s: float
    tokens: float
    refilled_s: float
    client_id: int | None = None
    evicted: bool = False


@dataclass(frozen=True, slots=True)
class EdgeHooks:
    """What the edge asks the console: all called on viser's event loop, all quick."""

    #: (client id, widget uuid) -> handled as the emergency stop (sent already).
    priority: Callable[[int, str], bool]
    #: (client id, widget uuid, value) -> that client was given the widget and the value has
    #: its type (refusals are audited).
    admit_widget: Callable[[int, str, object], bool]
    #: client id -> holds control (never evicted).
    is_operator: Callable[[int], bool]
    #: client id -> a share-tunnel request arrived (refused, counted).
    refuse_share: Callable[[int], None]


@dataclass
class EdgeCounts:
    """What the edge refused so far (for stats, tests and the benchmark)."""

    refused_handshakes: int = 0
    evicted: int = 0
    dropped_kinds: Counter[str] = field(default_factory=Counter)
    rate_limited: int = 0
    malformed: int = 0
    oversized: int = 0
    refused_widgets: int = 0
    priority: int = 0


class Edge:
    """Handshake and message checks of one console (thread-safe; mostly run on viser's loop)."""

    def __init__(
        self, config: ConsoleConfig, hooks: EdgeHooks, *, machine_names: tuple[str, ...] = (),
        clock: Callable[[], float] = time.monotonic,
    ) -> None:  # fmt: skip
        self._config = config
        self._hooks = hooks
        self._machine_names = machine_names
        self._clock = clock
        self._lock = threading.Lock()
        self._peers: dict[Any, Peer] = {}
        self._policy: OriginPolicy | None = None
        self._ws: Any = None
        self._warn = ThrottledWarnings(clock)
        self._closing: set[asyncio.Future[None]] = set()
        self.counts = EdgeCounts()
        self.max_message_bytes = config.max_message_bytes
        self.connection_class = _connection_class(self)

    # ------------------------------------------------------------------ set-up
    def attach(self, websock_server: Any, port: int) -> None:
        """Start accepting requests for ``port`` (known once viser has bound)."""
        self._policy = OriginPolicy(
            self._config.host, port, allowed_origins=self._config.allowed_origins,
            machine_names=self._machine_names,
        )  # fmt: skip
        self._ws = websock_server

    @property
    def warnings(self) -> ThrottledWarnings:
        """The throttled audit lines of this console (shared with its guard: one budget per
        client)."""
        return self._warn

    @property
    def origins(self) -> frozenset[str]:
        """The Origin headers accepted (empty before ``attach``)."""
        return frozenset() if self._policy is None else self._policy.origins

    def peers(self) -> list[Peer]:
        """The open websockets."""
        with self._lock:
            return list(self._peers.values())

    def remote_of(self, client_id: int | None) -> str | None:
        """The remote address of viser client ``client_id``, if it is connected."""
        with self._lock:
            for peer in self._peers.values():
                if peer.client_id == client_id:
                    return peer.remote
        return None

    # ------------------------------------------------------------------ handshake
    def wrap_process_request(self, inner: Callable[..., Any] | None) -> Callable[..., Any]:
        """viser's ``process_request`` behind the Host/Origin check and the connection cap."""

        def process_request(connection: Any, request: Any) -> Any:
            refusal = self._refusal(connection, request)
            if refusal is not None:
                status, why = refusal
                self.counts.refused_handshakes += 1
                remote = _address(connection)
                self._warn.warn(
                    ("handshake", remote), "refused %s %s from %s: %s", request.path,
                    "websocket" if _is_upgrade(request) else "request", remote, why,
                )  # fmt: skip
                return connection.respond(status, f"{why}\n")
            return None if inner is None else inner(connection, request)

        return process_request

    def _refusal(self, connection: Any, request: Any) -> tuple[http.HTTPStatus, str] | None:
        if self._policy is None:
            return http.HTTPStatus.SERVICE_UNAVAILABLE, "the console is starting"
        headers: dict[str, str] = {}
        for name in ("Host", "Origin"):
            values = request.headers.get_all(name)
            if len(values) > 1:
                return http.HTTPStatus.FORBIDDEN, f"several {name} headers"
            if values:
                headers[name] = values[0]
        why = self._policy.refusal(headers)
        if why is not None:
            return http.HTTPStatus.FORBIDDEN, why
        if _is_upgrade(request) and not self._make_room():
            return http.HTTPStatus.SERVICE_UNAVAILABLE, "too many connections"
        return None

    def _make_room(self) -> bool:
        """Whether a new websocket may open: below the cap, or after evicting the oldest
        connection that holds no control."""
        with self._lock:
            live = [p for p in self._peers.values() if not p.evicted]
            if len(live) < self._config.max_connections:
                return True
            spare = [p for p in live if p.client_id is None or not self._is_operator(p.client_id)]
            if not spare:
                return False
            victim = min(spare, key=lambda p: p.opened_s)
            victim.evicted = True
            connection = next(c for c, p in self._peers.items() if p is victim)
        self.counts.evicted += 1
        log.warning("%s evicted: connection limit reached", who(victim.client_id, victim.remote))
        task = asyncio.ensure_future(
            connection.close(CloseCode.TRY_AGAIN_LATER, "too many connections")
        )
        self._closing.add(task)  # keep a reference until it is done
        task.add_done_callback(self._closing.discard)
        return True

    def _is_operator(self, client_id: int) -> bool:
        return self._hooks.is_operator(client_id)

    # ------------------------------------------------------------------ connections
    def wrap_handler(self, inner: Callable[[Any], Any]) -> Callable[[Any], Any]:
        """viser's connection handler with this connection's state registered and freed around
        it (on the loop, in order), and errors logged in one line."""

        async def handler(connection: Any) -> None:
            now = self._clock()
            peer = Peer(_address(connection), now, float(self._config.message_burst), now)
            with self._lock:
                self._peers[connection] = peer
            try:
                await inner(connection)
            except Exception as e:  # a broken client must not print tracebacks or stop others
                log.warning("%s: connection ended: %s: %s", who(peer.client_id, peer.remote),
                            type(e).__name__, e)  # fmt: skip
                debug_log.debug("connection error", exc_info=True)
            finally:
                with self._lock:
                    self._peers.pop(connection, None)
                if _close_sent(connection) == CloseCode.MESSAGE_TOO_BIG:
                    self.counts.oversized += 1
                    self._refuse(peer, "sent a message over console.max_message_bytes; closed")
                self._warn.forget(peer.client_id)

        return handler

    # ------------------------------------------------------------------ messages
    def verdict(self, connection: Any, raw: Any) -> Verdict:
        """Decide about one incoming message of ``connection``."""
        with self._lock:
            peer = self._peers.get(connection)
        if peer is None:
            return Verdict.DROP
        if peer.client_id is None:
            peer.client_id = self._client_id_of(connection)
        cid = -1 if peer.client_id is None else peer.client_id
        try:
            if not isinstance(raw, bytes):
                raise ValueError("a text frame")
            head = _HEAD.decode(raw)
        except (ValueError, msgspec.DecodeError) as e:
            return self._malformed(peer, e)
        if head.type == "GuiUpdateMessage" and head.uuid and self._priority(cid, head.uuid):
            self.counts.priority += 1
            return Verdict.DROP  # the emergency stop: sent already, before anything queued
        if head.type not in ALLOWED_KINDS:
            self.counts.dropped_kinds[head.type] += 1
            if head.type == "ShareUrlRequest":
                self._hooks.refuse_share(cid)
            else:
                self._refuse(peer, f"ignored a {head.type[:60]} (the console does not use it)")
            return Verdict.DROP
        if not self._take_token(peer):
            self.counts.rate_limited += 1
            self._refuse(peer, "message rate limit reached; message dropped")
            return Verdict.DROP
        if head.type == "GuiUpdateMessage":
            if not head.uuid or set(head.updates or {}) != {"value"}:
                self.counts.dropped_kinds["GuiUpdateMessage(not a value)"] += 1
                self._refuse(peer, "ignored a widget update that is not a value")
                return Verdict.DROP
            if not self._hooks.admit_widget(cid, head.uuid, (head.updates or {}).get("value")):
                self.counts.refused_widgets += 1
                return Verdict.DROP
        try:
            vm.Message.deserialize(raw)
        except Exception as e:  # any field viser would choke on
            return self._malformed(peer, e)
        return Verdict.PASS

    def _priority(self, client_id: int, uuid: str) -> bool:
        try:
            return self._hooks.priority(client_id, uuid)
        except Exception as e:  # then the message takes viser's way to the same callback
            log.error("emergency-stop fast path failed: %s: %s", type(e).__name__, e)
            debug_log.debug("fast path", exc_info=True)
            return False

    def _take_token(self, peer: Peer) -> bool:
        now = self._clock()
        rate, burst = self._config.messages_per_s, float(self._config.message_burst)
        peer.tokens = min(burst, peer.tokens + (now - peer.refilled_s) * rate)
        peer.refilled_s = now
        if peer.tokens < 1.0:
            return False
        peer.tokens -= 1.0
        return True

    def _malformed(self, peer: Peer, error: Exception) -> Verdict:
        self.counts.malformed += 1
        log.warning("%s sent a malformed message (%s); closing that connection",
                    who(peer.client_id, peer.remote), type(error).__name__)  # fmt: skip
        debug_log.debug("malformed message", exc_info=error)
        return Verdict.CLOSE

    def _refuse(self, peer: Peer, what: str) -> None:
        name = who(peer.client_id, peer.remote)
        self._warn.warn(peer.client_id, "%s: %s", name, what)

    def _client_id_of(self, connection: Any) -> int | None:
        live = {} if self._ws is None else dict(self._ws._live_connections)
        return next((cid for cid, c in live.items() if c is connection), None)


def _address(connection: Any) -> str:
    addr = getattr(connection, "remote_address", None)
    if not addr:
        return "unknown"
    host, port = addr[0], addr[1]
    return f"[{host}]:{port}" if ":" in str(host) else f"{host}:{port}"


def _close_sent(connection: Any) -> int | None:
    """The code of the close frame the server sent on ``connection``, if any."""
    frame = getattr(getattr(connection, "protocol", None), "close_sent", None)
    return None if frame is None else int(frame.code)


def _is_upgrade(request: Any) -> bool:
    return str(request.headers.get("Upgrade", "")).lower() == "websocket"


def _connection_class(edge: Edge) -> type[ws_server.ServerConnection]:
    """A ServerConnection whose ``recv`` returns only what ``edge`` lets through."""

    class EdgeConnection(ws_server.ServerConnection):
        async def recv(self, decode: bool | None = None) -> Any:  # type: ignore[override]
            while True:
                raw = await super().recv(decode)
                verdict = edge.verdict(self, raw)
                if verdict is Verdict.PASS:
                    return raw
                if verdict is Verdict.CLOSE:
                    await self.close(CloseCode.INVALID_DATA, "malformed message")

    return EdgeConnection


# ---------------------------------------------------------------------- the hook into viser
class _Namespace:
    """Stands in for a module: the given names, everything else from the real one."""

    def __init__(self, real: Any, **names: Any) -> None:
        self._real = real
        self.__dict__.update(names)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._real, name)


_hook_lock = threading.Lock()
_pending: Edge | None = None
_real_serve = ws_server.serve


def _serve(handler: Any, host: Any, port: Any, **kwargs: Any) -> Any:
    """viser's call of ``websockets.asyncio.server.serve``, with the pending console's edge."""
    edge = _pending
    if edge is None:
        return _real_serve(handler, host, port, **kwargs)
    kwargs.update(
        process_request=edge.wrap_process_request(kwargs.get("process_request")),
        max_size=edge.max_message_bytes,
        create_connection=edge.connection_class,
    )
    return _real_serve(edge.wrap_handler(handler), host, port, **kwargs)


def install() -> None:
    """Route viser's ``serve`` call through ``_serve`` (idempotent)."""
    with _hook_lock:
        if isinstance(_infra.websockets, _Namespace):
            return
        server_ns = _Namespace(ws_server, serve=_serve)
        _infra.websockets = _Namespace(  # type: ignore[assignment]
            websockets, asyncio=_Namespace(websockets.asyncio, server=server_ns)
        )


@contextmanager
def serving(edge: Edge) -> Iterator[None]:
    """Within this block, a ViserServer constructed (by this thread) serves through ``edge``."""
    global _pending
    install()
    with _hook_lock:
        _pending = edge
        try:
            yield
        finally:
            _pending = None
