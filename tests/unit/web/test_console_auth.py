"""Token loading, binding rules and rate limits of the operator gate."""

from __future__ import annotations

import os

import pytest

from harvestbot.config.models import ConsoleConfig
from harvestbot.core.errors import ConfigurationError
from web.auth import (
    CLIENT_BACKOFF_START_S,
    MIN_TOKEN_BITS,
    SOURCE_WINDOW_S,
    Attempt,
    OperatorGate,
    check_bind,
    is_loopback,
    load_token,
    require_token,
    source_of,
    token_bits,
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


@pytest.mark.parametrize("mode", [0o640, 0o660, 0o604, 0o610])
def test_token_file_open_to_the_group_is_refused_naming_file_and_fix(tmp_path, mode):
    f = tmp_path / "token"
    f.write_text(TOKEN)
    os.chmod(f, mode)
    with pytest.raises(ConfigurationError, match=rf"mode {mode:04o}.*chmod 600 {f}") as e:
        load_token(ConsoleConfig(), token_file=str(f), environ={})
    assert str(f) in str(e.value)


def test_token_file_of_another_user_is_refused(tmp_path, monkeypatch):
    f = tmp_path / "token"
    f.write_text(TOKEN)
    os.chmod(f, 0o600)
    monkeypatch.setattr(os, "geteuid", lambda: f.stat().st_uid + 1)
    with pytest.raises(ConfigurationError, match=r"belongs to uid .* chmod 600"):
        load_token(ConsoleConfig(), token_file=str(f), environ={})


@pytest.mark.parametrize(
    "weak", ["aaaaaaaaaaaa", "abababababababab", "123123123123123", "letmeinletmein"]
)
def test_predictable_tokens_are_refused_saying_why(weak):
    assert token_bits(weak) < MIN_TOKEN_BITS
    with pytest.raises(ConfigurationError, match=r"too predictable.*bits.*openssl rand"):
        load_token(ConsoleConfig(), environ={"HARVESTBOT_TOKEN": weak})


def test_random_tokens_pass_the_entropy_check():
    import secrets

    assert token_bits("aaaaaaaaaaaa") == 0.0
    for _ in range(20):
        assert load_token(ConsoleConfig(), environ={"HARVESTBOT_TOKEN": secrets.token_hex(16)})


def test_require_token_refuses_to_start_without_one():
    require_token(ConsoleConfig(), None)
    require_token(ConsoleConfig(require_token=True), TOKEN)
    with pytest.raises(ConfigurationError, match="require_token"):
        require_token(ConsoleConfig(require_token=True), None)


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


def test_wrong_tokens_from_one_client_do_not_lock_out_another_connection():
    """The issue's target: five wrong tokens a minute from one client (the attacker, on the same
    address as the operator: loopback) leave the right token from another connection working."""
    now = FakeTime()
    gate = OperatorGate(TOKEN, clock=now)
    for minute in range(3):
        for i in range(5):
            result = gate.attempt(100 + minute, f"guess-guess-{i}", "127.0.0.1")
            assert result.outcome in (Attempt.WRONG, Attempt.LOCKED_OUT)
            now.t += 12.0
        assert gate.attempt(900 + minute, TOKEN, "127.0.0.1").outcome is Attempt.GRANTED


def test_failures_from_one_source_lengthen_each_connections_back_off():
    now = FakeTime()
    gate = OperatorGate(TOKEN, clock=now)
    waits = [gate.attempt(100 + i, "guess-guess-guess", "10.0.0.9").retry_after_s for i in range(4)]
    assert waits == [CLIENT_BACKOFF_START_S * 2**i for i in range(4)]
    # Another source is not slowed down, and the window forgets old failures.
    assert gate.attempt(200, "guess-guess-guess", "10.0.0.7").retry_after_s == 1.0
    now.t += SOURCE_WINDOW_S
    assert gate.attempt(300, "guess-guess-guess", "10.0.0.9").retry_after_s == 1.0


def test_forgetting_a_client_leaves_no_entry_behind():
    now = FakeTime()
    gate = OperatorGate(TOKEN, clock=now)
    gate.attempt(1, "guess-guess-guess", "127.0.0.1")
    gate.attempt(2, TOKEN, "127.0.0.1")
    gate.forget(1)
    gate.forget(2)
    now.t += SOURCE_WINDOW_S
    gate.attempt(3, TOKEN, None)
    gate.forget(3)
    assert gate.entries() == 0


@pytest.mark.parametrize(
    ("remote", "source"),
    [("127.0.0.1:5000", "127.0.0.1"), ("[::1]:5000", "[::1]"), ("unknown", None), (None, None)],
)
def test_source_is_the_address_without_the_port(remote, source):
    assert source_of(remote) == source


def test_without_token_every_local_client_is_an_operator():
    gate = OperatorGate(None)
    assert not gate.token_required
    assert gate.is_operator(7)
    gate.grant_local(7)
    assert 7 in gate.operators()
