"""The console's read-only panels and each browser's own view controls (viser widgets).

``SharedPanels`` builds what every browser sees: on the right the run badge with the progress
of the tour, the farm map and the counters; on the left the camera image, the cycle-time chart,
the colour legend, the devices and the event log. ``ClientView`` gives one browser its own view
buttons (follow the robot, the whole row, a large camera window): they change only that
browser's camera and windows, so viewers get them too. The content comes from ``web.panels`` and
``web.farm_map`` (pure functions, tested without a server).
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import viser
import viser.uplot

from harvestbot.state import FrameView, SceneView, Snapshot
from web import panels
from web.farm_map import farm_map_image
from web.guard import ClientGuard
from web.scene3d import FOLLOW_CAMERA, Scene3D

#: Widths of the right (controls, run, map, counters) and left (camera, chart, log) panels (px).
MAIN_PANEL_PX = 380
SIDE_PANEL_PX = 380
#: The large camera window (px) and the width its image is drawn at.
LARGE_CAMERA_PX = (860, 560)
LARGE_IMAGE_PX = 1280
#: Per-client view folders come after the shared panels.
ORDER_VIEW = 10.0


class SharedPanels:
    """The panels every browser sees (server-scoped widgets); drawn from the render thread."""

    def __init__(self, server: viser.ViserServer) -> None:
        gui = server.gui
        gui.main_panel.dock_right()
        gui.main_panel.set_width(MAIN_PANEL_PX)
        with gui.add_folder("Run", order=0):
            self.state = gui.add_html("")
            self.progress = gui.add_html("")
        with gui.add_folder("Farm map", order=1):
            self.map = gui.add_image(np.zeros((8, 8, 3), np.uint8), format="png")
        with gui.add_folder("Counters", order=2, expand_by_default=False):
            self.counters = gui.add_html("")
        side = gui.add_panel()
        with side.add_tab("Camera and log", viser.Icon.CAMERA):
            self.image = gui.add_image(np.zeros((24, 32, 3), np.uint8), format="jpeg")
            with gui.add_folder("Cycle times (s per picked berry)"):
                self.plot = gui.add_uplot(
                    (np.zeros(1), np.zeros(1), np.zeros(1)),
                    (
                        viser.uplot.Series(label="run time (min)"),
                        viser.uplot.Series(label="arm 1 (s)", stroke="#2856c8", width=2),
                        viser.uplot.Series(label="arm 2 (s)", stroke="#c8781e", width=2),
                    ),
                    scales={
                        "x": viser.uplot.Scale(time=False, auto=True),
                        "y": viser.uplot.Scale(auto=True),
                    },
                    axes=(
                        viser.uplot.Axis(label="run time (min)", size=40),
                        viser.uplot.Axis(label="s per pick", size=50),
                    ),
                    # The legend names the arms' colours; values only while the cursor is over it.
                    legend=viser.uplot.Legend(show=True, live=False),
                    height=170,
                )
            with gui.add_folder("Colours", expand_by_default=False):
                gui.add_html(panels.legend_html())
            with gui.add_folder("Devices"):
                self.devices = gui.add_html("")
            with gui.add_folder("Event log"):
                self.events = gui.add_html("")
        side.dock_left()
        side.set_width(SIDE_PANEL_PX)
        self._text: dict[str, str] = {}
        self._map_key: object = None

    def draw_text(self, snap: Snapshot) -> None:
        """The text panels, each sent only when its text changed."""
        for key, handle, text in (
            ("state", self.state, panels.state_html(snap)),
            ("progress", self.progress, panels.progress_html(snap)),
            ("counters", self.counters, panels.counters_html(snap)),
            ("devices", self.devices, panels.devices_html(snap)),
            ("events", self.events, panels.events_html(snap)),
        ):
            if self._text.get(key) != text:
                handle.content = text
                self._text[key] = text

    def draw_map(self, snap: Snapshot, view: SceneView) -> None:
        """The farm map, redrawn when the base moved a few centimetres or the tour changed."""
        x, y, yaw = snap.base_pose
        done = snap.progress.done_nodes if snap.progress is not None else ()
        key = (view.map, round(x, 1), round(y, 1), round(yaw, 1), snap.base_node,
               snap.tour_ahead, done)  # fmt: skip
        if key != self._map_key:
            self._map_key = key
            self.map.image = farm_map_image(view.map, snap)

    def draw_plot(self, snap: Snapshot) -> None:
        """The cycle-time chart."""
        self.plot.data = panels.cycle_series(snap)


class ClientView:
    """One browser's view controls: follow the robot, the whole row, the large camera window."""

    def __init__(self, client: viser.ClientHandle, guard: ClientGuard, scene3d: Scene3D) -> None:
        self._client = client
        self._guard = guard
        self._scene3d = scene3d
        self._lock = threading.Lock()
        self._large: tuple[Any, Any] | None = None  # (panel, image)
        with client.atomic():  # the buttons reach the browser already given and wired
            self._add_buttons(client, guard)

    def _add_buttons(self, client: viser.ClientHandle, guard: ClientGuard) -> None:
        gui = client.gui
        with gui.add_folder("3D view", order=ORDER_VIEW):
            follow = gui.add_button(
                "Follow the robot", icon=viser.Icon.FOCUS_CENTERED, color="gray"
            )
            whole = gui.add_button("Whole row", icon=viser.Icon.ZOOM_OUT_AREA, color="gray")
            enlarge = gui.add_button(
                "Enlarge camera", icon=viser.Icon.ARROWS_MAXIMIZE, color="gray"
            )
        follow.on_click(lambda _e: self.follow())
        whole.on_click(lambda _e: self.whole_row())
        enlarge.on_click(lambda _e: self.open_camera())
        self._handles = [follow, whole, enlarge]
        self._close: list[Any] = []  # the large camera window's Close button, while open
        guard.give(client.client_id, *self._handles)

    def accepts(self, uuid: str, value: object) -> bool:
        """Whether ``value`` is a click of one of this client's view buttons (the console's edge
        asks before viser sees a widget message)."""
        with self._lock:
            buttons = [*self._handles, *self._close]
        return isinstance(value, bool) and any(h._impl.uuid == uuid for h in buttons)

    def keep_given(self) -> None:
        """Give the view widgets to this client again (a lock of the controls takes back all)."""
        self._guard.give(self._client.client_id, *self._handles)

    def follow(self) -> None:
        """The camera behind the robot, looking at the plants in front of the arms."""
        position, look_at = FOLLOW_CAMERA
        self._client.camera.position = position
        self._client.camera.look_at = look_at

    def whole_row(self) -> None:
        """The camera far enough back to see the whole row the robot is in."""
        view = self._scene3d.whole_row_camera()
        if view is not None:
            self._client.camera.position, self._client.camera.look_at = view

    def open_camera(self) -> None:
        """A floating window with the camera image at full width (and a Close button)."""
        with self._lock:
            if self._large is not None:
                return
            with self._client.atomic():
                self._open_large()

    def _open_large(self) -> None:
        """The large camera window (under ``open_camera``'s lock, in one batch)."""
        gui = self._client.gui
        panel = gui.add_panel()
        with panel.add_tab("Camera (large)", viser.Icon.CAMERA):
            image = gui.add_image(np.zeros((24, 32, 3), np.uint8), format="jpeg")
            close = gui.add_button("Close", icon=viser.Icon.X, color="gray")
        w, h = LARGE_CAMERA_PX
        panel.float(x=-20, y=20, width=w, height=h)
        close.on_click(lambda _e: self.close_camera())
        self._large = (panel, image)
        self._close = [close]
        self._guard.give(self._client.client_id, close)

    def close_camera(self) -> None:
        """Close the large camera window."""
        with self._lock:
            large, self._large = self._large, None
            closed, self._close = self._close, []
        if closed:
            self._guard.take_back(self._client.client_id, *closed)
        if large is not None:
            large[0].remove()

    def draw_camera(self, frame: FrameView) -> None:
        """Refresh the large camera window, if open."""
        with self._lock:
            large = self._large
        if large is not None:
            large[1].image = panels.annotate(frame, LARGE_IMAGE_PX)
