"""Every value a browser sends is checked before a Command is built: NaN, infinities and huge
numbers to each control, over viser's real websocket; and the e-stop on a lost operator link."""

from __future__ import annotations

import dataclasses
import logging
import math

import pytest
from console_helpers import wait_until

from harvestbot.state import CommandKind, RunState
from web.controls import JOG_MAX_MM, Refused, _jog_command

BAD = [float("nan"), float("inf"), float("-inf"), 1e308, -1e308, 2**63 - 1, -(2**63)]


def _uuid(handle) -> str:
    return handle._impl.uuid


def _check(command, devices, nodes) -> None:
    """A command the console let through carries only finite, in-range, offered values."""
    if command.delta_mm is not None:
        assert all(math.isfinite(v) and abs(v) <= JOG_MAX_MM for v in command.delta_mm)
        assert sum(v != 0 for v in command.delta_mm) == 1
    assert command.arms in (None, 1, 2)
    assert command.arm in (None, 1, 2)
    assert command.device is None or command.device in devices
    assert command.node is None or command.node in nodes
    assert command.path is None or command.path == command.path.strip()


@pytest.mark.parametrize("bad", BAD, ids=repr)
def test_nan_infinite_and_huge_values_to_each_control_build_no_bad_command(
    make_console, raw_clients, link, caplog, bad
):
    console = make_console(token=None, messages_per_s=1000.0, message_burst=1000)
    client = raw_clients(console)
    b = console.controls(client.client_id).buttons
    devices, nodes = tuple(b["device"].options), tuple(b["node"].options)
    caplog.set_level(logging.WARNING)
    # Each value-holding control gets the bad value, then its action is clicked.
    for value_key, action in (
        ("step", "jog"), ("jog_arm", "jog"), ("device", "reset"), ("node", "drive"),
        ("path", "load"),
    ):  # fmt: skip
        client.set_value(_uuid(b[value_key]), bad)
        client.set_value(_uuid(b[action]), "+X" if action == "jog" else True)
    # Button groups and the checkbox get the bad value as their click.
    for key in ("run", "arms", "jog", "manual"):
        client.set_value(_uuid(b[key]), bad)
    client.set_value(_uuid(b["home"]), True)  # a good click last: all before it was handled
    wait_until(lambda: CommandKind.HOME in [c.kind for c in link.commands()])
    # A value of the wrong type never reaches the widget (8 of them: text and choices get a
    # number); the number for the step does, and the jog built with it is refused.
    wait_until(lambda: console.guard.rejected(client.client_id) == 8)
    wait_until(lambda: "refused a control value: Step (mm)" in caplog.text)
    for command in link.commands():
        _check(command, devices, nodes)
    assert CommandKind.JOG not in [c.kind for c in link.commands()]
    assert "Traceback" not in caplog.text


@pytest.mark.parametrize("step", [*BAD, 0.0, 50.0001, -5.0, "10", None])
def test_jog_steps_outside_1_to_50_mm_are_refused_not_clamped(step):
    with pytest.raises(Refused, match=r"Step|Jog"):
        _jog_command("arm1", "+X", step)


def test_a_good_jog_still_works():
    command = _jog_command("arm2", "-Z", 12.0)
    assert command.kind is CommandKind.JOG and command.delta_mm == (0.0, 0.0, -12.0)
    assert command.arm == 2


def _moving(link, monkeypatch):
    snap = link.inner.snapshot()
    monkeypatch.setattr(
        link, "snapshot", lambda: dataclasses.replace(snap, run_state=RunState.RUNNING)
    )


def test_lost_operator_link_sends_an_emergency_stop_when_configured(
    make_console, raw_clients, link, monkeypatch, caplog
):
    console = make_console(token=None, estop_on_link_loss=True)
    operator = raw_clients(console)
    _moving(link, monkeypatch)
    caplog.set_level(logging.WARNING, logger="harvestbot.audit")
    operator.close()
    wait_until(lambda: link.commands())
    (command,) = link.commands()
    assert command.kind is CommandKind.EMERGENCY_STOP
    assert command.source == f"console:{operator.client_id}:lost"
    assert "operator link lost while running" in caplog.text


def test_lost_link_sends_nothing_by_default_or_after_the_operators_stop(
    make_console, raw_clients, link, monkeypatch
):
    off = make_console(token=None)
    on = make_console(token=None, estop_on_link_loss=True)
    _moving(link, monkeypatch)
    quiet = raw_clients(off)
    stopped = raw_clients(on)
    stopped.set_value(_uuid(on.controls(stopped.client_id).buttons["run"]), "Stop")
    wait_until(lambda: link.commands())
    quiet.close()
    stopped.close()
    wait_until(lambda: off.stats().clients == 0 and on.stats().clients == 0)
    assert [c.kind for c in link.commands()] == [CommandKind.STOP]


def test_a_viewer_leaving_sends_nothing(make_console, raw_clients, link, monkeypatch):
    console = make_console(estop_on_link_loss=True)  # with a token: a viewer holds no control
    viewer = raw_clients(console)
    _moving(link, monkeypatch)
    viewer.close()
    wait_until(lambda: console.stats().clients == 0)
    assert link.commands() == []


def test_a_value_of_the_wrong_type_is_refused_at_the_edge(make_console, raw_clients, caplog):
    """viser would cast it in a task of its own and log the failure with a traceback."""
    console = make_console(token=None)
    client = raw_clients(console)
    b = console.controls(client.client_id).buttons
    caplog.set_level(logging.WARNING)
    client.set_value(_uuid(b["step"]), "abc")
    client.set_value(_uuid(b["manual"]), "yes")
    client.set_value(_uuid(b["path"]), 5)
    client.set_value(_uuid(b["step"]), [1, 2])
    wait_until(lambda: console.guard.rejected(client.client_id) == 4)
    assert b["step"].value == 10.0
    assert "widget of another type" in caplog.text
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]
