"""Fixtures for the console tests: a console on the fake link, and raw websocket clients that
speak viser's protocol (to send what a crafted browser could send)."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import msgspec.msgpack
import pytest
import viser
from viser import _messages as vm
from websockets.sync.client import ClientConnection, connect

from harvestbot.config.models import ConsoleConfig
from harvestbot.state import Command, FrameView, SceneView, Snapshot
from web.console import Console
from web.fake_link import FakeRobotLink

TOKEN = "correct-horse-battery"
#: Longest a test waits for the console's other threads to act on a message (s).
WAIT_S = 5.0


class RecordingLink:
    """A FakeRobotLink that also records every command sent to it (thread-safe)."""

    def __init__(self) -> None:
        self.inner = FakeRobotLink(clock=time.monotonic)
        self.sent: list[Command] = []
        self._lock = threading.Lock()

    def snapshot(self) -> Snapshot:
        return self.inner.snapshot()

    def scene(self) -> SceneView:
        return self.inner.scene()

    def frame(self) -> FrameView | None:
        return self.inner.frame()

    def send(self, command: Command) -> None:
        with self._lock:
            self.sent.append(command)
        self.inner.send(command)

    def commands(self) -> list[Command]:
        with self._lock:
            return list(self.sent)


def wait_until(predicate: Callable[[], Any], timeout_s: float = WAIT_S) -> Any:
    """Poll ``predicate`` until it is truthy (returns its value) or fail after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"condition not met within {timeout_s} s")


def open_ws(
    port: int, *, origin: str | None = None, host: str | None = None, **kwargs: Any
) -> ClientConnection:
    """A websocket to the console on 127.0.0.1:``port`` with viser's subprotocol; ``origin``
    sets the Origin header, ``host`` the Host header as given (as a rebinding DNS name or a
    reverse proxy would send it)."""
    sock = socket.create_connection(("127.0.0.1", port)) if host is not None else None
    return connect(
        f"ws://{host}/" if host is not None else f"ws://127.0.0.1:{port}",
        sock=sock,
        origin=origin,  # type: ignore[arg-type]
        subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
        **kwargs,
    )


class RawClient:
    """A websocket client speaking viser 1.1.1's wire format, like a (possibly crafted) browser."""

    client_id: int

    def __init__(self, port: int, *, origin: str | None = None, host: str | None = None) -> None:
        self.ws: ClientConnection = open_ws(port, origin=origin, host=host)
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._drain, daemon=True)
        self._reader.start()
        # viser registers a client after its first camera message.
        self.send(
            vm.ViewerCameraMessage(
                wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, -1.0, 0.5), fov=1.0, near=0.01,
                far=100.0, image_height=480, image_width=640, look_at=(0.0, 0.0, 0.0),
                up_direction=(0.0, 0.0, 1.0),
            )
        )  # fmt: skip

    def _drain(self) -> None:
        # Read (and drop) what the server sends, as a browser would, so its buffers stay small.
        while not self._stop.is_set():
            try:
                self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:
                return

    def send(self, message: Any) -> None:
        self.send_on(self.ws, message)

    @staticmethod
    def send_on(ws: ClientConnection, message: Any) -> None:
        """Send a viser message as a browser encodes it."""
        ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def set_value(self, uuid: str, value: Any) -> None:
        self.send(vm.GuiUpdateMessage(uuid=uuid, updates={"value": value}))

    def close(self) -> None:
        self._stop.set()
        self.ws.close()


@pytest.fixture
def link() -> RecordingLink:
    return RecordingLink()


@pytest.fixture
def make_console(link: RecordingLink) -> Iterator[Callable[..., Console]]:
    consoles: list[Console] = []

    def make(token: str | None = TOKEN, host: str = "127.0.0.1", **config: Any) -> Console:
        console = Console(link, ConsoleConfig(host=host, port=0, **config), token=token)
        console.start(render_thread=False)
        consoles.append(console)
        return console

    yield make
    for c in consoles:
        c.stop()


@pytest.fixture
def raw_clients(make_console: Any) -> Iterator[Callable[[Console], RawClient]]:
    clients: list[RawClient] = []

    def make(console: Console, **kwargs: Any) -> RawClient:
        before = set(console.server.get_clients())
        client = RawClient(console.port, **kwargs)
        clients.append(client)

        def new_id() -> tuple[int] | None:
            new = set(console.server.get_clients()) - before
            return (next(iter(new)),) if new else None

        (client.client_id,) = wait_until(new_id)
        wait_until(lambda: console.controls(client.client_id) is not None)
        return client

    yield make
    for c in clients:
        c.close()
