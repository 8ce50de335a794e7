"""The console's edge over viser's real websocket: Host/Origin checks, message kinds, sizes and
rates, the connection cap, malformed frames, and client state freed in any callback order."""

from __future__ import annotations

import http.client
import logging
import time

import msgspec.msgpack
import pytest
from console_helpers import TOKEN, RawClient, open_ws, wait_until
from viser import _messages as vm
from websockets.exceptions import InvalidStatus

from harvestbot.state import CommandKind
from web.wire import ALLOWED_KINDS

#: A new viewer's first download varies this little between two connections (zstd windows).
DOWNLOAD_SLACK_BYTES = 1024


def _uuid(handle) -> str:
    return handle._impl.uuid


def _refused_status(port: int, **kwargs) -> int:
    with pytest.raises(InvalidStatus) as e:
        open_ws(port, **kwargs)
    return e.value.response.status_code


def _get(port: int, host: str | None = None) -> int:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    try:
        conn.putrequest("GET", "/", skip_host=host is not None)
        if host is not None:
            conn.putheader("Host", host)
        conn.endheaders()
        return conn.getresponse().status
    finally:
        conn.close()


def _persistent(console) -> int:
    return len(console.server._websock_server._broadcast_buffer.message_from_id)


def test_foreign_origin_and_rebound_host_are_refused_at_the_handshake(make_console):
    console = make_console()
    port = console.port
    assert _refused_status(port, origin=f"http://localhost:{port + 1}") == 403
    assert _refused_status(port, origin="https://evil.example") == 403
    assert _refused_status(port, origin="null") == 403
    assert _refused_status(port, host=f"evil.example:{port}") == 403  # DNS rebinding
    assert console.edge.counts.refused_handshakes == 4
    # The console's own origins and a client without Origin (not a browser) get in.
    for origin in (f"http://127.0.0.1:{port}", f"http://localhost:{port}", None):
        open_ws(port, origin=origin).close()


def test_http_routes_check_the_host(make_console):
    console = make_console()
    assert _get(console.port) == 200
    assert _get(console.port, host=f"localhost:{console.port}") == 200
    assert _get(console.port, host=f"evil.example:{console.port}") == 403
    assert _get(console.port, host=f"127.0.0.1:{console.port + 1}") == 403


def test_a_reverse_proxys_origin_is_accepted_when_configured(make_console):
    console = make_console(allowed_origins=("https://robot.example",))
    port = console.port
    open_ws(port, host="robot.example", origin="https://robot.example").close()
    open_ws(port, origin="https://robot.example").close()
    assert _refused_status(port, origin="https://other.example") == 403


def test_message_kinds_the_console_does_not_use_are_dropped_before_viser_stores_them(
    make_console, raw_clients
):
    console = make_console()
    viewer = raw_clients(console)
    stored = _persistent(console)
    first = _first_download(console.port)
    for i in range(10):  # form messages with distinct ids: viser would keep and replay each
        viewer.send(vm.GuiFormDirtyMessage(uuid=f"{i:04d}" + "x" * 30_000))
    viewer.send(vm.FileTransferStartUpload(
        source_component_uuid="u", transfer_uuid="t", filename="f", mime_type="x",
        part_count=1, size_bytes=1,
    ))  # fmt: skip
    viewer.send(vm.GuiButtonHoldMessage(uuid="u", frequency=10.0))
    wait_until(lambda: sum(console.edge.counts.dropped_kinds.values()) == 12)
    assert set(console.edge.counts.dropped_kinds) == {
        "GuiFormDirtyMessage", "FileTransferStartUpload", "GuiButtonHoldMessage",
    }  # fmt: skip
    assert _persistent(console) == stored
    # Compressed windows vary by a few bytes; the refused messages were 300 kB.
    assert abs(_first_download(console.port) - first) < DOWNLOAD_SLACK_BYTES


def _first_download(port: int) -> int:
    """Bytes a new viewer receives before the end-of-replay marker (the scene replay)."""
    ws = open_ws(port, max_size=None)
    total = 0
    try:
        RawClient.send_on(ws, _camera())
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            try:
                total += len(ws.recv(timeout=0.5))
            except TimeoutError:
                break
    finally:
        ws.close()
    return total


def _camera():
    return vm.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, -1.0, 0.5), fov=1.0, near=0.01, far=100.0,
        image_height=480, image_width=640, look_at=(0.0, 0.0, 0.0), up_direction=(0.0, 0.0, 1.0),
    )  # fmt: skip


def test_an_oversized_message_closes_only_its_sender(make_console, raw_clients):
    console = make_console(max_message_bytes=4096)
    big, other = raw_clients(console), raw_clients(console)
    big.send(vm.GuiFormDirtyMessage(uuid="x" * 10_000))
    wait_until(lambda: big.client_id not in console.server.get_clients())
    assert other.client_id in console.server.get_clients()
    wait_until(lambda: console.edge.counts.oversized == 1)


def test_malformed_frames_close_the_sender_with_one_line_and_no_traceback(
    make_console, raw_clients, caplog
):
    console = make_console()
    other = raw_clients(console)
    caplog.set_level(logging.INFO)
    for frame in (
        "a text frame",
        b"\xc1 not msgpack",
        msgspec.msgpack.encode({"type": "ViewerCameraMessage", "wxyz": "oops"}),
        msgspec.msgpack.encode([1, 2, 3]),
    ):
        client = raw_clients(console)
        client.ws.send(frame)
        wait_until(lambda c=client: c.client_id not in console.server.get_clients())
    assert console.edge.counts.malformed == 4
    assert other.client_id in console.server.get_clients()
    assert "malformed message" in caplog.text
    assert all(r.exc_info is None for r in caplog.records if r.levelno >= logging.INFO)
    assert "Traceback" not in caplog.text


def test_an_operators_flood_is_rate_limited_but_the_estop_overtakes_it(
    make_console, raw_clients, link
):
    console = make_console(token=None, messages_per_s=20.0, message_burst=20)
    operator = raw_clients(console)
    buttons = console.controls(operator.client_id).buttons
    jog = _uuid(buttons["jog"])
    for _ in range(300):
        operator.set_value(jog, "+X")
    operator.set_value(_uuid(buttons["estop"]), True)
    wait_until(lambda: any(c.kind is CommandKind.EMERGENCY_STOP for c in link.commands()))
    wait_until(lambda: console.edge.counts.rate_limited > 0)
    jogs = [c for c in link.commands() if c.kind is CommandKind.JOG]
    assert len(jogs) < 60  # the burst and a second's worth, not 300
    assert console.edge.counts.priority == 1


def test_a_viewers_flood_is_counted_and_logs_a_few_lines(make_console, raw_clients, link, caplog):
    console = make_console()
    viewer = raw_clients(console)
    caplog.set_level(logging.INFO, logger="harvestbot.audit")
    for i in range(300):
        viewer.set_value(f"made-up-{i}", True)
    wait_until(
        lambda: console.edge.counts.rate_limited + console.edge.counts.refused_widgets == 300
    )
    assert link.commands() == []
    refusals = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(refusals) <= 5  # throttled per client: 5 lines per 10 s, then a count


def test_connection_cap_evicts_the_oldest_viewer_never_an_operator(make_console, raw_clients):
    console = make_console(max_connections=3)
    operator = raw_clients(console)
    controls = console.controls(operator.client_id)
    operator.set_value(_uuid(controls._token_box), TOKEN)
    operator.set_value(_uuid(controls.buttons["unlock"]), True)
    wait_until(lambda: console.gate.is_operator(operator.client_id))
    first, second = raw_clients(console), raw_clients(console)
    third = raw_clients(console)
    wait_until(lambda: first.client_id not in console.server.get_clients())
    alive = set(console.server.get_clients())
    assert {operator.client_id, second.client_id, third.client_id} <= alive
    assert console.edge.counts.evicted == 1


def test_connection_cap_without_room_refuses_with_503(make_console, raw_clients):
    console = make_console(token=None, max_connections=2)  # every local browser is an operator
    raw_clients(console), raw_clients(console)
    assert _refused_status(console.port) == 503


def test_state_of_a_client_whose_connect_callback_finishes_late_is_freed(make_console, raw_clients):
    """viser runs _on_connect on its pool: it can finish after _on_disconnect."""
    console = make_console()
    client = raw_clients(console)
    handle = console.server.get_clients()[client.client_id]
    client.close()
    wait_until(lambda: console.controls(client.client_id) is None)
    console._on_connect(handle)  # the late connect callback
    assert console.controls(client.client_id) is None
    assert console.stats().client_entries == 0


def test_many_quick_connect_close_cycles_leave_no_state(make_console):
    console = make_console()
    for i in range(60):
        ws = open_ws(console.port)
        if i % 2:
            RawClient.send_on(ws, _camera())
        ws.close()
    wait_until(lambda: not console.edge.peers() and not console.server.get_clients())
    wait_until(lambda: console.stats().clients == 0 and console.stats().client_entries == 0)


def test_only_the_camera_and_widget_values_pass():
    assert {"ViewerCameraMessage", "GuiUpdateMessage"} == ALLOWED_KINDS
