"""Token loading, binding rules and rate limits of the operator gate."""

from __future__ import annotations

import os

import pytest

from harvestbot.config.models import ConsoleConfig
from harvestbot.core.errors import ConfigurationError
from web.auth import (
    CLIENT_BACKOFF_START_S,
    GLOBAL_FAILURES_PER_WINDOW,
    GLOBAL_WINDOW_S,
    Attempt,
    OperatorGate,
    check_bind,
    is_loopback,
    load_token,
)

TOKEN = "correct-horse-battery"


class FakeTime:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def test_token_from_file_wins_over_environment(tmp_path):
    f = tmp_path / "token"
    f.write_text(TOKEN + "\n")
    os.chmod(f, 0o600)
    cfg = ConsoleConfig(token_file=str(f))
    assert load_token(cfg, environ={"HARVESTBOT_TOKEN": "other-token-value"}) == TOKEN


def test_token_from_environment_and_none_when_unset():
    cfg = ConsoleConfig(token_env="HB_TEST_TOKEN")
    assert load_token(cfg, environ={"HB_TEST_TOKEN": f"  {TOKEN} "}) == TOKEN
    assert load_token(cfg, environ={}) is None
    assert load_token(cfg, environ={"HB_TEST_TOKEN": "  "}) is None


def test_token_file_readable_by_others_is_refused(tmp_path):
    f = tmp_path / "token"
    f.write_text(TOKEN)
    os.chmod(f, 0o644)
    with pytest.raises(ConfigurationError, match="chmod 600"):
        load_token(ConsoleConfig(), token_file=str(f), environ={})


def test_missing_file_and_short_token_are_clear_errors(tmp_path):
    with pytest.raises(ConfigurationError, match="cannot read"):
        load_token(ConsoleConfig(), token_file=str(tmp_path / "nope"), environ={})
    with pytest.raises(ConfigurationError, match="at least 12"):
        load_token(ConsoleConfig(), environ={"HARVESTBOT_TOKEN": "short"})


@pytest.mark.parametrize(
    ("host", "loopback"),
    [("127.0.0.1", True), ("127.0.0.2", True), ("::1", True), ("localhost", True),
     ("0.0.0.0", False), ("", False), ("192.168.1.5", False), ("robot.local", False)],
)  # fmt: skip
def test_loopback_addresses(host, loopback):
    assert is_loopback(host) is loopback


def test_binding_beyond_loopback_needs_a_token():
    check_bind("127.0.0.1", None)
    check_bind("0.0.0.0", TOKEN)
    with pytest.raises(ConfigurationError, match="without an operator token"):
        check_bind("0.0.0.0", None)


def test_right_token_grants_and_wrong_one_does_not():
    gate = OperatorGate(TOKEN, clock=FakeTime())
    assert gate.token_required
    assert not gate.is_operator(1)
    assert gate.attempt(1, "wrong-token-value").outcome is Attempt.WRONG
    assert not gate.is_operator(1)
    assert gate.attempt(2, TOKEN).outcome is Attempt.GRANTED
    assert gate.is_operator(2) and not gate.is_operator(None)
    gate.revoke(2)
    assert not gate.is_operator(2)


def test_wrong_tokens_back_off_per_client():
    now = FakeTime()
    gate = OperatorGate(TOKEN, clock=now)
    first = gate.attempt(1, "wrong-token-1")
    assert first.retry_after_s == CLIENT_BACKOFF_START_S
    # Even the right token is not compared during the wait.
    locked = gate.attempt(1, TOKEN)
    assert locked.outcome is Attempt.LOCKED_OUT and not gate.is_operator(1)
    now.t += CLIENT_BACKOFF_START_S
    second = gate.attempt(1, "wrong-token-2")
    assert second.retry_after_s == 2 * CLIENT_BACKOFF_START_S
    now.t += second.retry_after_s
    assert gate.attempt(1, TOKEN).outcome is Attempt.GRANTED


def test_global_limit_stops_guessing_from_fresh_clients():
    now = FakeTime()
    gate = OperatorGate(TOKEN, clock=now)
    for cid in range(GLOBAL_FAILURES_PER_WINDOW):
        assert gate.attempt(100 + cid, "guess-guess-guess").outcome is Attempt.WRONG
    # A new client (a reconnecting browser) is refused too, even with the right token.
    refused = gate.attempt(999, TOKEN)
    assert refused.outcome is Attempt.LOCKED_OUT
    assert 0 < refused.retry_after_s <= GLOBAL_WINDOW_S
    now.t += GLOBAL_WINDOW_S
    assert gate.attempt(999, TOKEN).outcome is Attempt.GRANTED


def test_without_token_every_local_client_is_an_operator():
    gate = OperatorGate(None)
    assert not gate.token_required
    assert gate.is_operator(7)
    gate.grant_local(7)
    assert 7 in gate.operators()
