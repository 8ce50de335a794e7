"""Which Host and Origin headers the console accepts (pure; no viser, no sockets).

A browser attaches the page's origin to every websocket handshake. Without a check, any page the
operator's browser opens (another local server, a tab on a laptop with an ``ssh -L`` tunnel) may
connect to ``ws://127.0.0.1:PORT`` and press the buttons; a rebinding DNS name
(``evil.example`` resolving to 127.0.0.1) reaches the page itself with a foreign Host header.
So the console accepts:

- a Host header naming the console's own address and port (loopback names when bound to a
  loopback address; also this machine's names when bound to all addresses), or the host of an
  origin listed in ``console.allowed_origins`` (a reverse proxy that passes its own Host);
- an Origin header equal to one of the console's own origins or a listed one. A request without
  Origin (no browser sends a websocket handshake without it) is judged by its Host alone.
"""

from __future__ import annotations

import ipaddress
from collections.abc import Iterable, Mapping
from urllib.parse import urlsplit

#: Names under which a loopback-bound console is reached from this machine.
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")
_WILDCARD = ("0.0.0.0", "::", "")


def _bracketed(host: str) -> str:
    """``host`` as it appears in a URL authority (IPv6 literals in brackets)."""
    try:
        if ipaddress.ip_address(host).version == 6:
            return f"[{host}]"
    except ValueError:
        pass
    return host


def _host_values(origin: str) -> set[str]:
    """Host header values that name the server of ``origin`` (``scheme://host[:port]``): with
    the port, and without it when it is the scheme's default."""
    parts = urlsplit(origin)
    default = 443 if parts.scheme == "https" else 80
    host = _bracketed(parts.hostname or "")
    port = parts.port or default
    return {f"{host}:{port}", host} if port == default else {f"{host}:{port}"}


class OriginPolicy:
    """Decides whether a request's Host and Origin belong to this console."""

    def __init__(
        self, bind_host: str, port: int, *, allowed_origins: Iterable[str] = (),
        machine_names: Iterable[str] = (),
    ) -> None:  # fmt: skip
        names = set(LOOPBACK_NAMES)
        if bind_host in _WILDCARD:
            names |= {_bracketed(n) for n in machine_names}
        else:
            names.add(_bracketed(bind_host))
        self._own_authorities = {f"{n}:{port}".lower() for n in names}
        self._own_origins = {f"http://{a}" for a in self._own_authorities}
        self._extra_origins = {o.rstrip("/").lower() for o in allowed_origins}
        self._hosts = set(self._own_authorities)
        for o in self._own_origins | self._extra_origins:
            self._hosts |= _host_values(o)

    @property
    def origins(self) -> frozenset[str]:
        """Every Origin accepted."""
        return frozenset(self._own_origins | self._extra_origins)

    def refusal(self, headers: Mapping[str, str]) -> str | None:
        """Why a request with ``headers`` is refused, or None when it is accepted."""
        host = headers.get("Host")
        if host is None:
            return "no Host header"
        if host.strip().lower() not in self._hosts:
            return f"Host {host!r} is not this console"
        origin = headers.get("Origin")
        if origin is not None and origin.rstrip("/").lower() not in self.origins:
            return f"Origin {origin!r} is not this console"
        return None
