"""Who may control the robot from a browser: the operator token, binding rules, rate limits.

viser has no authentication of its own (no request headers, no peer address), so the console
enforces three rules itself (docs/console.md):

1. It binds 127.0.0.1 by default. Binding any other address needs an operator token.
2. With a token, only a browser that entered it gets the control widgets (per-client GUI);
   every other browser is a read-only viewer. Without a token (loopback only) every browser on
   this machine is an operator: the machine's login is the boundary.
3. Wrong tokens are rate limited per browser and across all browsers (a reconnecting browser is
   a new client, so the global limit is what bounds guessing).

The token comes from a file (``console.token_file``, which must not be readable by others) or from
the environment variable named by ``console.token_env``.
"""

from __future__ import annotations

import enum
import hmac
import ipaddress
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

#: Shorter tokens are guessable within the rate limit's lifetime; refuse them.
MIN_TOKEN_CHARS = 12
#: First wait after a wrong token for that browser; doubles per further failure.
CLIENT_BACKOFF_START_S = 1.0
#: The per-browser wait never exceeds this.
CLIENT_BACKOFF_MAX_S = 60.0
#: At most this many wrong tokens from all browsers together per window...
GLOBAL_FAILURES_PER_WINDOW = 5
#: ...of this length; beyond that every attempt is refused until the window frees up.
GLOBAL_WINDOW_S = 60.0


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
            mode = p.stat().st_mode
            text = p.read_text(encoding="utf-8")
        except OSError as e:
            raise ConfigurationError(
                f"cannot read the operator token file: {e.strerror}", source=path
            ) from None
        if mode & (stat.S_IROTH | stat.S_IWOTH):
            raise ConfigurationError(
                "the operator token file is readable or writable by others; chmod 600 it",
                source=path,
            )
        return _checked(text.strip(), source=path)
    value = env.get(config.token_env)
    if value is None or value.strip() == "":
        return None
    return _checked(value.strip(), source=f"${config.token_env}")


def _checked(token: str, *, source: str) -> str:
    if len(token) < MIN_TOKEN_CHARS:
        raise ConfigurationError(
            f"the operator token must have at least {MIN_TOKEN_CHARS} characters "
            f"(got {len(token)})",
            source=source,
        )
    return token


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
    """Tracks which browsers (viser client ids) are operators; checks tokens with rate limits.

    Thread-safe: viser calls it from its loop and its worker pool.
    """

    def __init__(self, token: str | None, *, clock: Callable[[], float] = time.monotonic) -> None:
        self._token = token.encode("utf-8") if token is not None else None
        self._clock = clock
        self._lock = threading.Lock()
        self._operators: set[int] = set()
        self._client_failures: dict[int, int] = {}
        self._client_next_ok_s: dict[int, float] = {}
        self._global_failures: deque[float] = deque()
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

    def attempt(self, client_id: int, candidate: str) -> AttemptResult:
        """Check ``candidate`` for ``client_id``, honouring the per-browser and global limits."""
        now = self._clock()
        with self._lock:
            if self._token is None or client_id in self._operators:
                self._operators.add(client_id)
                return AttemptResult(Attempt.GRANTED)
            while self._global_failures and now - self._global_failures[0] >= GLOBAL_WINDOW_S:
                self._global_failures.popleft()
            wait = self._client_next_ok_s.get(client_id, now) - now
            if len(self._global_failures) >= GLOBAL_FAILURES_PER_WINDOW:
                wait = max(wait, self._global_failures[0] + GLOBAL_WINDOW_S - now)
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
            backoff = min(CLIENT_BACKOFF_START_S * 2 ** (n - 1), CLIENT_BACKOFF_MAX_S)
            self._client_next_ok_s[client_id] = now + backoff
            self._global_failures.append(now)
            return AttemptResult(Attempt.WRONG, retry_after_s=backoff)

    def grant_local(self, client_id: int) -> None:
        """Make ``client_id`` an operator without a token (only when none is configured)."""
        with self._lock:
            if self._token is None:
                self._operators.add(client_id)

    def revoke(self, client_id: int) -> None:
        """Forget ``client_id`` (it locked the controls or disconnected)."""
        with self._lock:
            self._operators.discard(client_id)
            self._client_failures.pop(client_id, None)
            # The per-client wait is kept on purpose: a revoked client gains nothing by it.

    def operators(self) -> frozenset[int]:
        """The client ids that hold control now."""
        with self._lock:
            return frozenset(self._operators)
