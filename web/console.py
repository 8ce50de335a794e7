"""The operator console: a viser server showing the robot live, with controls for operators.

``Console(link, config, token=...)`` binds (127.0.0.1 unless a token allows more), hides viser's
share button and disables the share tunnel, builds the shared panels and the 3D view, and gives
each browser its own GUI: a token entry (viewer) or the controls (operator). A render thread
reads the link's newest Snapshot at a bounded rate and updates the scene and panels inside
``server.atomic()``; the point cloud and camera image are throttled to a few Hz. Controls only
ever call ``link.send(Command(...))``. The edge (``web.wire``) checks every handshake and every
client message before viser sees it; commands and refusals are audited on ``harvestbot.audit``.
Other modules add panels (``panels``: the yield strip of the current run, the replay player;
``web.console_panel``); ``commands=False`` gives no browser any control (a replay).
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import viser

from harvestbot.config.models import ConsoleConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.state import Command, CommandKind, FrameView, RobotLink, RunState, Snapshot
from web import panels
from web.audit import log as audit
from web.audit import who
from web.auth import OperatorGate, check_bind, require_token
from web.console_panel import ConsolePanel
from web.controls import ClientControls
from web.guard import ClientGuard
from web.scene3d import FOLLOW_CAMERA, Scene3D
from web.view_panels import ClientView, SharedPanels
from web.wire import Edge, EdgeCounts, EdgeHooks, serving

log = logging.getLogger("web.console")

#: Scene updates per second at most (the status arrives at 40 Hz; browsers draw at ~60).
RENDER_HZ = 30.0
#: Text panels, the point cloud and the camera image: a few times a second is plenty to read.
PANEL_HZ = 4.0
CLOUD_HZ = 3.0
IMAGE_HZ = 3.0
PLOT_HZ = 1.0
#: Status latencies kept for the benchmark (s).
LATENCY_SAMPLES = 4000
#: How long ``stop`` waits for the render thread to finish a frame (s).
RENDER_JOIN_TIMEOUT_S = 2.0
#: Run states in which nothing moves: losing the operator's link then needs no emergency stop.
_AT_REST = frozenset({RunState.IDLE, RunState.STOPPED, RunState.ESTOPPED, RunState.COMPLETED})
#: The operator's own last command that leaves the robot stopped: no e-stop on link loss then.
_STOPPING = frozenset({CommandKind.STOP, CommandKind.EMERGENCY_STOP})


@dataclass(frozen=True, slots=True)
class ConsoleStats:
    """What the console did so far (for tests, logs and the benchmark)."""

    renders: int
    scene_redraws: int
    clients: int
    operators: int
    rejected_messages: int
    refused_shares: int
    commands_sent: int
    connections: int
    edge: EdgeCounts
    #: Per-client entries kept by the gate and the guard (0 once every client has left).
    client_entries: int


class Console:
    """The viser operator console on one RobotLink.

    Start it with ``start()`` (or as a context manager) and stop it with ``stop()``.
    ``render_once()`` renders the newest snapshot synchronously (tests use it without the thread).
    """

    def __init__(
        self,
        link: RobotLink,
        config: ConsoleConfig,
        *,
        token: str | None,
        render_hz: float = RENDER_HZ,
        label: str = "harvestbot",
        panels: Sequence[Callable[[viser.ViserServer], ConsolePanel]] = (),
        commands: bool = True,
    ) -> None:
        check_bind(config.host, token)
        require_token(config, token)
        self._link = link
        self._config = config
        self._token = token
        self._render_period_s = 1.0 / render_hz
        self._label = label
        self._panel_factories = tuple(panels)
        self._extra: list[ConsolePanel] = []  # built on start
        self._commands = commands  # False: no browser gets the controls or the token entry
        self.gate = OperatorGate(token)
        self.edge = Edge(
            config,
            EdgeHooks(
                priority=self._priority, admit_widget=self._admit_widget,
                is_operator=self.gate.is_operator, refuse_share=self._refuse_share,
            ),
            machine_names=_machine_names() if config.host in ("0.0.0.0", "::", "") else (),
        )  # fmt: skip
        self.guard = ClientGuard(self.edge.remote_of, self.edge.warnings)
        self._server: viser.ViserServer | None = None
        self._scene3d: Scene3D | None = None
        self._clients: dict[int, ClientControls] = {}
        self._clients_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self._render_lock = threading.Lock()
        self._renders = 0
        self._redraws = 0
        self._sent = 0
        self._last_snapshot_time: float | None = None
        self._latencies: deque[float] = deque(maxlen=LATENCY_SAMPLES)
        self._next = {"panel": 0.0, "cloud": 0.0, "image": 0.0, "plot": 0.0}
        self._drawn_state: RunState | None = None
        self._views: dict[int, ClientView] = {}

    # ------------------------------------------------------------------ lifecycle
    def start(self, *, render_thread: bool = True) -> None:
        """Start serving and (by default) the render thread."""
        if self._server is not None:
            return
        with serving(self.edge):
            server = viser.ViserServer(
                host=self._config.host, port=self._config.port, label=self._label, verbose=False
            )
        wanted = self._config.port
        if wanted != 0 and server.get_port() != wanted:
            # viser silently moves to the next free port; an operator's bookmark must not.
            got = server.get_port()
            server.stop()
            raise ConfigurationError(
                f"port {wanted} is in use (viser would have moved to {got})", source="console.port"
            )
        self.edge.attach(server._websock_server, server.get_port())
        self._server = server
        self.guard.install(server)
        server.gui.configure_theme(
            show_share_button=False, control_width="large", brand_color=(200, 30, 60)
        )
        server.initial_camera.position, server.initial_camera.look_at = FOLLOW_CAMERA
        self._panels = SharedPanels(server)
        self._scene3d = Scene3D(server)
        self._extra = [make(server) for make in self._panel_factories]
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        self.render_once()
        if render_thread:
            self._stopping.clear()
            self._thread = threading.Thread(target=self._run, name="console-render", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop the render thread and the server (idempotent)."""
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(RENDER_JOIN_TIMEOUT_S)
            self._thread = None
        if self._server is not None:
            self._server.stop()
            self._server = None
        with self._render_lock:
            for panel in self._extra:
                panel.close()
            self._extra = []

    def __enter__(self) -> Console:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def server(self) -> viser.ViserServer:
        """The viser server (started)."""
        if self._server is None:
            raise RuntimeError("the console is not started")
        return self._server

    @property
    def port(self) -> int:
        """The port actually served."""
        return self.server.get_port()

    @property
    def url(self) -> str:
        """Where a browser on this machine opens the console."""
        host = self._config.host
        shown = "127.0.0.1" if host in ("0.0.0.0", "", "::") else host
        return f"http://{shown}:{self.port}/"

    def controls(self, client_id: int) -> ClientControls | None:
        """The per-client widgets of ``client_id`` (tests and the benchmark click them)."""
        with self._clients_lock:
            return self._clients.get(client_id)

    def stats(self) -> ConsoleStats:
        """Counters of what the console did."""
        with self._clients_lock:
            n = len(self._clients)
        return ConsoleStats(
            renders=self._renders,
            scene_redraws=self._redraws,
            clients=n,
            operators=len(self.gate.operators()),
            rejected_messages=self.guard.rejected(),
            refused_shares=self.guard.refused_shares,
            commands_sent=self._sent,
            connections=len(self.edge.peers()),
            edge=self.edge.counts,
            client_entries=self.gate.entries() + self.guard.entries(),
        )

    def status_latencies_s(self) -> list[float]:
        """For each new snapshot rendered: seconds from its sampling (``sampled_at_s``, else its
        ``time_s`` on ``time.monotonic``) until its scene updates were queued to viser."""
        return list(self._latencies)

    # ------------------------------------------------------------------ clients
    def _on_connect(self, client: viser.ClientHandle) -> None:
        # viser runs this on its pool: it may finish after _on_disconnect for the same client.
        cid = client.client_id
        if not self._alive(cid):
            self._forget(cid)
            return
        remote = self.edge.remote_of(cid)
        snap = self._link.snapshot()
        controls = None
        if self._commands:
            controls = ClientControls(
                client, self._link, self.gate, self.guard,
                devices=lambda: sorted(self._link.snapshot().devices),
                nodes=lambda: _neighbours(self._link, self._link.snapshot().base_node),
                on_sent=self._count_sent, remote=remote,
            )  # fmt: skip
        with self._clients_lock:
            # viser drops a client from get_clients() before it runs the disconnect callbacks,
            # so a client missing here has gone (or is going) and must leave nothing behind.
            alive = self._alive(cid)
            if alive:
                if controls is not None:
                    self._clients[cid] = controls
                if self._scene3d is not None:
                    self._views[cid] = ClientView(client, self.guard, self._scene3d)
                for panel in self._extra:
                    panel.connect(client, self.guard)
        if not alive:
            self._forget(cid)
            return
        audit.info("%s: connected (%s)", who(cid, remote), snap.run_state.value)

    def _alive(self, client_id: int) -> bool:
        server = self._server
        return server is not None and client_id in server.get_clients()

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        cid = client.client_id
        with self._clients_lock:
            controls = self._clients.pop(cid, None)
            self._views.pop(cid, None)
        was_operator = self.gate.is_operator(cid) and controls is not None
        self._forget(cid)
        name = controls.who if controls is not None else who(cid, None)
        audit.info("%s: disconnected", name)
        if was_operator and controls is not None and self._config.estop_on_link_loss:
            self._estop_on_link_loss(controls)

    def _forget(self, client_id: int) -> None:
        self.gate.forget(client_id)
        self.guard.forget(client_id)
        for panel in self._extra:
            panel.disconnect(client_id)

    def _estop_on_link_loss(self, controls: ClientControls) -> None:
        """``console.estop_on_link_loss``: an operator's browser went away without stopping."""
        state = self._link.snapshot().run_state
        if controls.last_sent in _STOPPING or state in _AT_REST:
            return
        command = Command(CommandKind.EMERGENCY_STOP, source=f"console:{controls.client_id}:lost")
        self._link.send(command)
        audit.warning(
            "%s: operator link lost while %s: sent emergency_stop (console.estop_on_link_loss)",
            controls.who, state.value,
        )  # fmt: skip
        self._count_sent(command, log_it=False)

    def _count_sent(self, command: Command, *, log_it: bool = True) -> None:
        with self._clients_lock:  # callbacks run on several pool threads at once
            self._sent += 1
        if log_it:
            controls = self.controls(_client_of(command.source))
            name = controls.who if controls is not None else command.source
            audit.info("%s: command %s%s", name, command.kind.value, _details(command))

    # ------------------------------------------------------------------ the edge's hooks
    def _priority(self, client_id: int, uuid: str) -> bool:
        """On viser's loop, before anything queued: a click of that client's e-stop."""
        with self._clients_lock:
            controls = self._clients.get(client_id)
        if controls is None or not controls.is_estop(uuid):
            return False
        controls.press_estop()
        return True

    def _admit_widget(self, client_id: int, uuid: str, value: object) -> bool:
        if not self.guard.audit(client_id, uuid, "a widget update"):
            return False
        with self._clients_lock:
            controls = self._clients.get(client_id)
            view = self._views.get(client_id)
        if controls is not None and controls.accepts(uuid, value):
            return True
        if view is not None and view.accepts(uuid, value):
            return True
        if any(panel.accepts(client_id, uuid, value) for panel in self._extra):
            return True
        self.guard.refuse(
            client_id, f"refused a {type(value).__name__} value for a widget of another type"
        )
        return False

    def _refuse_share(self, client_id: int) -> None:
        self.guard.refuse_share(client_id)

    # ------------------------------------------------------------------ rendering
    def _run(self) -> None:
        while not self._stopping.is_set():
            t0 = time.monotonic()
            try:
                self.render_once()
            except Exception:  # keep the console alive; the next frame may be fine
                log.exception("console render failed")
            self._stopping.wait(max(0.0, self._render_period_s - (time.monotonic() - t0)))

    def render_once(self) -> None:
        """Render the link's newest snapshot (and, when due, panels, cloud, image, plot)."""
        server, scene3d = self._server, self._scene3d
        if server is None or scene3d is None:
            return
        with self._render_lock:
            now = time.monotonic()
            snap = self._link.snapshot()
            view = self._link.scene()
            new_status = snap.time_s != self._last_snapshot_time
            with server.atomic():
                if scene3d.draw_scene(view):
                    self._redraws += 1
                if new_status:
                    scene3d.draw_snapshot(snap)
                if self._due("cloud", now, CLOUD_HZ):
                    scene3d.draw_frame(self._link.frame())
                # A new run state (an e-stop above all) is shown at once, not at the panel rate.
                if self._due("panel", now, PANEL_HZ) or snap.run_state is not self._drawn_state:
                    self._panels.draw_text(snap)
                    self._panels.draw_map(snap, view)
                    self._drawn_state = snap.run_state
                if self._due("image", now, IMAGE_HZ):
                    self._draw_camera(self._link.frame())
                if self._due("plot", now, PLOT_HZ):
                    self._panels.draw_plot(snap)
            # Outside the atomic block: a panel's reads must not hold back the scene's messages.
            for i, panel in enumerate(self._extra):
                if self._due(f"extra{i}", now, panel.hz):
                    panel.draw(snap, view)
            if new_status:
                self._last_snapshot_time = snap.time_s
                sampled = snap.time_s if snap.sampled_at_s is None else snap.sampled_at_s
                self._latencies.append(time.monotonic() - sampled)
            self._renders += 1
            if self._due("options", now, 1.0):
                self._refresh_options(snap)

    def _due(self, what: str, now: float, hz: float) -> bool:
        if now < self._next.get(what, 0.0):
            return False
        self._next[what] = now + 1.0 / hz
        return True

    def _draw_camera(self, frame: FrameView | None) -> None:
        if frame is None:
            return
        self._panels.image.image = panels.annotate(frame)
        with self._clients_lock:
            views = list(self._views.values())
        for v in views:
            v.draw_camera(frame)

    def _refresh_options(self, snap: Snapshot) -> None:
        devices = sorted(snap.devices)
        nodes = _neighbours(self._link, snap.base_node)
        with self._clients_lock:
            clients = list(self._clients.values())
        for c in clients:
            c.update_options(devices, nodes)
        with self._clients_lock:
            views = list(self._views.values())
        for v in views:
            v.keep_given()


def _machine_names() -> tuple[str, ...]:
    """Names and addresses of this machine (the Host a browser may use for a wildcard bind)."""
    names = {socket.gethostname(), socket.getfqdn()}
    try:
        for info in socket.getaddrinfo(socket.gethostname(), None):
            names.add(str(info[4][0]))
    except OSError:
        pass
    return tuple(sorted(n for n in names if n))


def _client_of(source: str) -> int:
    """The client id in a command's ``console:<id>`` source (-1 for any other source)."""
    _, _, rest = source.partition(":")
    head = rest.split(":", 1)[0]
    return int(head) if head.isdigit() else -1


def _details(command: Command) -> str:
    """The fields a command carries, for the audit line."""
    fields = (
        ("device", command.device), ("arm", command.arm), ("arms", command.arms),
        ("on", command.on), ("delta_mm", command.delta_mm), ("node", command.node),
        ("path", command.path),
    )  # fmt: skip
    shown = [f"{k}={v!r}" for k, v in fields if v is not None]
    return f" ({', '.join(shown)})" if shown else ""


def _neighbours(link: RobotLink, node: str | None) -> list[str]:
    """Nodes one edge away from ``node`` (what "drive one edge" may target)."""
    edges = link.scene().map.edges
    out = sorted({b for a, b, _ in edges if a == node})
    return out or [n for n, *_ in link.scene().map.nodes]
