"""Who may control, over viser's real websocket: viewers, operators, crafted messages, sharing."""

from __future__ import annotations

import logging
import socket

import pytest
from console_helpers import TOKEN, wait_until
from viser import _messages as vm

from harvestbot.config.models import ConsoleConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.state import CommandKind
from web.console import Console


def _uuid(handle) -> str:
    return handle._impl.uuid


def _login(client, console) -> None:
    controls = console.controls(client.client_id)
    client.set_value(_uuid(controls._token_box), TOKEN)
    client.set_value(_uuid(controls.buttons["unlock"]), True)
    wait_until(lambda: "estop" in console.controls(client.client_id).buttons)


def test_refuses_to_bind_beyond_loopback_without_token(link):
    with pytest.raises(ConfigurationError, match="without an operator token"):
        Console(link, ConsoleConfig(host="0.0.0.0", port=0), token=None)


def test_taken_port_is_an_error_not_a_silent_move(link):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        console = Console(link, ConsoleConfig(port=port), token=None)
        with pytest.raises(ConfigurationError, match="in use"):
            console.start(render_thread=False)


def test_viewer_gets_no_controls_and_token_gives_them(make_console, raw_clients, link):
    console = make_console()
    viewer, operator = raw_clients(console), raw_clients(console)
    assert "estop" not in console.controls(viewer.client_id).buttons
    _login(operator, console)
    assert console.gate.operators() == {operator.client_id}
    estop = console.controls(operator.client_id).buttons["estop"]
    operator.set_value(_uuid(estop), True)
    wait_until(lambda: link.commands())
    (cmd,) = link.commands()
    assert cmd.kind is CommandKind.EMERGENCY_STOP and cmd.source == f"console:{operator.client_id}"
    assert console.guard.rejected() == 0


def test_crafted_message_for_a_control_not_given_is_ignored_and_logged(
    make_console, raw_clients, link, caplog
):
    console = make_console()
    viewer, operator = raw_clients(console), raw_clients(console)
    _login(operator, console)
    buttons = console.controls(operator.client_id).buttons
    caplog.set_level(logging.WARNING, logger="harvestbot.audit")
    # The viewer replays the operator's widget ids: e-stop, start, jog.
    viewer.set_value(_uuid(buttons["estop"]), True)
    viewer.set_value(_uuid(buttons["run"]), "Start")
    viewer.set_value(_uuid(buttons["jog"]), "+X")
    wait_until(lambda: console.guard.rejected(viewer.client_id) == 3)
    assert link.commands() == []
    assert "another client's control" in caplog.text


def test_wrong_tokens_over_the_wire_are_rate_limited(make_console, raw_clients):
    console = make_console()
    client = raw_clients(console)
    controls = console.controls(client.client_id)
    client.set_value(_uuid(controls._token_box), "wrong-token-aaa")
    client.set_value(_uuid(controls.buttons["unlock"]), True)
    wait_until(lambda: console.gate._client_failures.get(client.client_id) == 1)
    # The right token within the back-off after the wrong one is not even compared.
    client.set_value(_uuid(controls._token_box), TOKEN)
    client.set_value(_uuid(controls.buttons["unlock"]), True)
    wait_until(lambda: console.gate.locked_out_attempts == 1)
    assert not console.gate.is_operator(client.client_id)
    assert "estop" not in console.controls(client.client_id).buttons


def test_share_requests_are_refused(make_console, raw_clients, caplog):
    console = make_console()
    client = raw_clients(console)
    caplog.set_level(logging.WARNING, logger="harvestbot.audit")
    client.send(vm.ShareUrlRequest())
    wait_until(lambda: console.guard.refused_shares == 1)
    assert console.server._share_tunnel is None
    assert console.server.request_share_url() is None
    assert "share-tunnel request" in caplog.text


def test_locking_removes_the_controls(make_console, raw_clients, link):
    console = make_console()
    operator = raw_clients(console)
    _login(operator, console)
    estop_uuid = _uuid(console.controls(operator.client_id).buttons["estop"])
    console.controls(operator.client_id).buttons["lock"].value = True
    assert not console.gate.is_operator(operator.client_id)
    operator.set_value(estop_uuid, True)
    wait_until(lambda: console.guard.rejected(operator.client_id) == 1)
    assert link.commands() == []


def test_without_token_local_browsers_control(make_console, raw_clients, link):
    console = make_console(token=None)
    client = raw_clients(console)
    buttons = console.controls(client.client_id).buttons
    client.set_value(_uuid(buttons["run"]), "Start")
    wait_until(lambda: link.commands())
    assert link.commands()[0].kind is CommandKind.START


def test_audit_log_names_who_and_what(make_console, raw_clients, link, caplog):
    console = make_console()
    caplog.set_level(logging.INFO, logger="harvestbot.audit")
    client = raw_clients(console)
    controls = console.controls(client.client_id)
    client.set_value(_uuid(controls._token_box), "wrong-token-aaa")
    client.set_value(_uuid(controls.buttons["unlock"]), True)
    wait_until(lambda: "login refused" in caplog.text)
    console.gate._client_next_ok_s.clear()  # skip the back-off
    _login(client, console)
    client.set_value(_uuid(console.controls(client.client_id).buttons["run"]), "Start")
    wait_until(lambda: link.commands())
    wait_until(lambda: "command start" in caplog.text)
    audit = [r for r in caplog.records if r.name == "harvestbot.audit"]
    remote = console.edge.remote_of(client.client_id)
    assert remote is not None and remote.startswith("127.0.0.1:")
    me = f"client {client.client_id} ({remote})"
    lines = [r.getMessage() for r in audit]
    assert f"{me}: login refused: wrong token (retry after 1 s)" in lines
    assert f"{me}: login: entered the operator token" in lines
    assert f"{me}: command start" in lines
    levels = {r.getMessage().split(": ", 1)[1].split(":")[0]: r.levelname for r in audit}
    assert levels["login refused"] == "WARNING" and levels["command start"] == "INFO"
    assert TOKEN not in caplog.text and "wrong-token-aaa" not in caplog.text
