"""Who may control the robot from a browser: the operator token, binding rules, rate limits.

viser has no authentication of its own (no request headers, no peer address), so the console
enforces three rules itself (docs/console.md):

1. It binds 127.0.0.1 by default. Binding any other address needs an operator token.
2. With a token, only a browser that entered it gets the control widgets (per-client GUI);
   every other browser is a read-only viewer. Without a token (loopback only) every browser on
   this machine is an operator: the machine's login is the boundary.
3. Wrong tokens back off per browser connection and per source address; a fresh connection's
   first attempt is always compared, so an attacker's failures never lock an operator out.
   Guessing is bounded by the token's entropy (checked at start-up) and by that back-off: one
   guess per connection, each connection a websocket handshake.

The token comes from a file (``console.token_file``: owned by the user running the console and
accessible only to it, ``chmod 600``) or from the environment variable named by
``console.token_env``. ``console.require_token`` refuses to start without one.
"""

from __future__ import annotations

import collections
import enum
import hmac
import ipaddress
import math
import os
import stat
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from harvestbot.config.models import ConsoleConfig
from harvestbot.core.errors import ConfigurationError

#: Shorter tokens are refused outright.
MIN_TOKEN_CHARS = 12
#: A token must carry at least this many bits by the estimate of ``token_bits``: at 100 guesses
#: a second (one per websocket handshake) 2**56 guesses take 20 million years.
MIN_TOKEN_BITS = 56.0
#: First wait after a wrong token for that browser; doubles per further failure.
CLIENT_BACKOFF_START_S = 1.0
#: The per-browser wait never exceeds this.
CLIENT_BACKOFF_MAX_S = 60.0
#: Wrong tokens from one source address are remembered this long: each one doubles the wait
#: after the next failure of any connection from that source.
SOURCE_WINDOW_S = 60.0


def load_token(
    config: ConsoleConfig,
    *,
    token_file: str | None = None,
    environ: Mapping[str, str] | None = None,
) -> str | None:
    """The operator token: from ``token_file`` (argument, else ``config.token_file``), else from
    the environment variable ``config.token_env``; None when neither is set.

    Raises ConfigurationError for a missing/unreadable file, a file others may read, or a token
    shorter than MIN_TOKEN_CHARS.
    """
    env = os.environ if environ is None else environ
    path = token_file if token_file is not None else config.token_file
    if path is not None:
        p = Path(path)
        try:
            st = p.stat()
            text = p.read_text(encoding="utf-8")
        except OSError as e:
            raise ConfigurationError(
                f"cannot read the operator token file: {e.strerror}", source=path
            ) from None
        _check_file_access(path, st)
        return _checked(text.strip(), source=path)
    value = env.get(config.token_env)
    if value is None or value.strip() == "":
        return None
    return _checked(value.strip(), source=f"${config.token_env}")


def _check_file_access(path: str, st: os.stat_result) -> None:
    """The token file must belong to this user and give nobody else any access."""
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigurationError(
            f"the operator token file has mode {stat.S_IMODE(st.st_mode):04o}: group or others "
            f"may access it; run `chmod 600 {path}`",
            source=path,
        )
    if hasattr(os, "geteuid") and st.st_uid != os.geteuid():
        raise ConfigurationError(
            f"the operator token file belongs to uid {st.st_uid}, not to the user running the "
            f"console (uid {os.geteuid()}); run `chown $(id -u) {path} && chmod 600 {path}`",
            source=path,
        )


def token_bits(token: str) -> float:
    """An estimate of the token's entropy: its length times the Shannon entropy of its
    characters (``aaaaaaaaaaaa`` gives 0, 16 random hex digits about 58). A sanity check against
    obviously weak tokens, not a proof of randomness."""
    n = len(token)
    if n == 0:
        return 0.0
    counts = collections.Counter(token).values()
    return -n * sum(c / n * math.log2(c / n) for c in counts)


def _checked(token: str, *, source: str) -> str:
    if len(token) < MIN_TOKEN_CHARS:
        raise ConfigurationError(
            f"the operator token must have at least {MIN_TOKEN_CHARS} characters "
            f"(got {len(token)})",
            source=source,
        )
    bits = token_bits(token)
    if bits < MIN_TOKEN_BITS:
        raise ConfigurationError(
            f"the operator token is too predictable: its characters give about {bits:.0f} bits, "
            f"at least {MIN_TOKEN_BITS:.0f} are needed (repeated or few distinct characters); "
            "make one with `openssl rand -hex 16`",
            source=source,
        )
    return token


def require_token(config: ConsoleConfig, token: str | None) -> None:
    """Refuse to start without a token when ``console.require_token`` asks for one."""
    if config.require_token and token is None:
        raise ConfigurationError(
            "console.require_token is set but no operator token is configured: set "
            f"console.token_file or ${config.token_env}",
            source="console.require_token",
        )


def is_loopback(host: str) -> bool:
    """Whether ``host`` only accepts connections from this machine."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a name other than localhost may resolve to anything


def check_bind(host: str, token: str | None) -> None:
    """Refuse to serve on a non-loopback address without an operator token."""
    if token is None and not is_loopback(host):
        raise ConfigurationError(
            f"refusing to bind the console to {host!r} without an operator token: set "
            "console.token_file or the token environment variable, or bind 127.0.0.1 and "
            "publish it through an authenticating reverse proxy",
            source="console.host",
        )


class Attempt(enum.Enum):
    """Outcome of one token entry."""

    GRANTED = "granted"
    WRONG = "wrong"
    LOCKED_OUT = "locked_out"  # refused without comparing: too many recent failures


@dataclass(frozen=True, slots=True)
class AttemptResult:
    """What a token entry gave, and how long the browser must wait before the next one."""

    outcome: Attempt
    retry_after_s: float = 0.0


class OperatorGate:
    """Tracks which browsers (viser client ids) are operators; checks tokens with back-off.

    Thread-safe: viser calls it from its loop and its worker pool.
    """

    def __init__(self, token: str | None, *, clock: Callable[[], float] = time.monotonic) -> None:
        self._token = token.encode("utf-8") if token is not None else None
        self._clock = clock
        self._lock = threading.Lock()
        self._operators: set[int] = set()
        self._client_failures: dict[int, int] = {}
        self._client_next_ok_s: dict[int, float] = {}
        self._source_failures: dict[str, deque[float]] = {}
        self.locked_out_attempts = 0

    @property
    def token_required(self) -> bool:
        """Whether browsers must enter a token (else everyone is an operator)."""
        return self._token is not None

    def is_operator(self, client_id: int | None) -> bool:
        """Whether ``client_id`` may send commands."""
        if client_id is None:
            return False
        with self._lock:
            return self._token is None or client_id in self._operators

    def attempt(self, client_id: int, candidate: str, source: str | None = None) -> AttemptResult:
        """Check ``candidate`` for ``client_id`` (connected from address ``source``).

        A connection waits only after its own failures: its wait doubles per failure of its own
        and per recent failure from its source, so one connection guesses ever more slowly and a
        reconnecting guesser gets one guess per connection; a fresh connection with the right
        token is granted whatever others did."""
        now = self._clock()
        with self._lock:
            self._prune_sources(now)
            if self._token is None or client_id in self._operators:
                self._operators.add(client_id)
                return AttemptResult(Attempt.GRANTED)
            wait = self._client_next_ok_s.get(client_id, now) - now
            if wait > 0:
                self.locked_out_attempts += 1
                return AttemptResult(Attempt.LOCKED_OUT, retry_after_s=wait)
            if hmac.compare_digest(candidate.strip().encode("utf-8"), self._token):
                self._operators.add(client_id)
                self._client_failures.pop(client_id, None)
                self._client_next_ok_s.pop(client_id, None)
                return AttemptResult(Attempt.GRANTED)
            n = self._client_failures.get(client_id, 0) + 1
            self._client_failures[client_id] = n
            m = self._source_failure(source, now)
            backoff = min(CLIENT_BACKOFF_START_S * 2 ** (max(n, m) - 1), CLIENT_BACKOFF_MAX_S)
            self._client_next_ok_s[client_id] = now + backoff
            return AttemptResult(Attempt.WRONG, retry_after_s=backoff)

    def _prune_sources(self, now: float) -> None:
        """Forget failures older than the window (caller locks)."""
        for key in list(self._source_failures):
            times = self._source_failures[key]
            while times and now - times[0] >= SOURCE_WINDOW_S:
                times.popleft()
            if not times:
                del self._source_failures[key]

    def _source_failure(self, source: str | None, now: float) -> int:
        """Record a failure from ``source``; how many it had within the window (caller locks)."""
        if source is None:
            return 1
        times = self._source_failures.setdefault(source, deque())
        times.append(now)
        return len(times)

    def grant_local(self, client_id: int) -> None:
        """Make ``client_id`` an operator without a token (only when none is configured)."""
        with self._lock:
            if self._token is None:
                self._operators.add(client_id)

    def revoke(self, client_id: int) -> None:
        """``client_id`` gives up control (it locked the controls)."""
        with self._lock:
            self._operators.discard(client_id)
            self._client_failures.pop(client_id, None)
            # The per-client wait is kept on purpose: a revoked client gains nothing by it.

    def forget(self, client_id: int) -> None:
        """Drop everything kept about ``client_id`` (it disconnected; ids are never reused)."""
        with self._lock:
            self._operators.discard(client_id)
            self._client_failures.pop(client_id, None)
            self._client_next_ok_s.pop(client_id, None)

    def entries(self) -> int:
        """Per-client and per-source entries kept (for the leak checks)."""
        with self._lock:
            return (
                len(self._operators) + len(self._client_failures) + len(self._client_next_ok_s)
                + len(self._source_failures)
            )  # fmt: skip

    def operators(self) -> frozenset[int]:
        """The client ids that hold control now."""
        with self._lock:
            return frozenset(self._operators)


def source_of(remote: str | None) -> str | None:
    """The source address of a remote ``host:port`` (the port changes per connection)."""
    if remote is None or remote == "unknown":
        return None
    host, _, _ = remote.rpartition(":")
    return host or remote
