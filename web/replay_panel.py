"""The replay player in the console (``harvestbot replay RUN.mcap --console``): play / pause, a
time slider and the speed for each browser, and for everyone a banner saying this is a recording
that cannot command the robot, the play head's time and the attempt records up to it.

Every browser drives the one play head (``harvestbot.recording.player.Player``): the console's
3D view, camera, devices and log show the recording at its time through
``harvestbot.recording.replay_link.ReplayLink``. Each browser's slider follows the play head
(moved from the render thread four times a second; a value the server sets is not a seek).
"""

from __future__ import annotations

import math
import threading
from typing import Any

import viser

from harvestbot.recording.player import SPEEDS, Player
from harvestbot.recording.timeline import Timeline
from harvestbot.state import SceneView, Snapshot, clock
from web.console_panel import ConsolePanel
from web.guard import ClientGuard
from web.panels import target_name

#: Attempt records shown (newest first).
ATTEMPT_LINES = 8
#: Before the console's own folders (Run is 0).
ORDER = -1.0
#: Slider resolution (robot seconds).
STEP_S = 0.1
OUTCOME_COLOURS = {"picked": "#16a34a", "failed": "#dc2626", "skipped": "#2563eb"}


def _speed_label(speed: float) -> str:
    return f"{speed:g}x"


def banner_html(timeline: Timeline, player: Player) -> str:
    """What this console is, and where the play head is."""
    t = player.now()
    state = f"playing at {_speed_label(player.speed)}" if player.playing else "paused"
    cut = " (file cut short: read to its last complete chunk)" if timeline.truncated else ""
    return (
        '<div id="hb-replay" style="background:#334155;color:white;padding:6px 10px;'
        'border-radius:6px;font-weight:700">REPLAY of a recording: the robot cannot be '
        "commanded from here</div>"
        f'<div id="hb-replay-time" data-time="{t:.1f}" style="margin-top:4px">'
        f"{timeline.path.name}{cut}: <b>{clock(t - timeline.start_s)}</b> of "
        f"{clock(timeline.end_s - timeline.start_s)} (robot time {t:.1f} s) · {state}</div>"
    )


def attempts_html(timeline: Timeline, time_s: float, lines: int = ATTEMPT_LINES) -> str:
    """The attempt records up to ``time_s``, newest first (the rows as the records hold them)."""
    rows = timeline.attempts.until(time_s)[::-1][:lines]
    if not rows:
        return '<div id="hb-replay-attempts" style="font-size:0.85em"><i>no attempt yet</i></div>'
    out = []
    for a in rows:
        outcome = str(a["outcome"])
        cause = f" ({a['failure_cause'].replace('_', ' ')})" if a.get("failure_cause") else ""
        out.append(
            f"<tr><td>+{clock(float(a['ended_s']) - timeline.start_s)}</td>"
            f"<td>arm {a['arm']}</td><td>{target_name(str(a['target_key']))}, try "
            f'{a["attempt"]}</td><td style="color:{OUTCOME_COLOURS.get(outcome, "#374151")}">'
            f"{outcome}{cause}</td><td>{float(a['duration_s']):.1f} s</td></tr>"
        )
    head = f"{len(timeline.attempts.until(time_s))} attempt record(s) so far, newest first"
    return (
        f'<div style="font-size:0.8em;color:#555">{head}</div>'
        f'<table id="hb-replay-attempts" style="font-size:0.8em;width:100%">{"".join(out)}</table>'
    )


class _Controls:
    """One browser's play / pause button, time slider and speed."""

    def __init__(self, client: viser.ClientHandle, timeline: Timeline, player: Player) -> None:
        gui = client.gui
        self.player = player
        with gui.add_folder("Player", order=ORDER + 0.5):
            self.button = gui.add_button(
                "Pause" if player.playing else "Play", icon=viser.Icon.PLAYER_PLAY, color="gray"
            )
            lo = math.floor(timeline.start_s / STEP_S) * STEP_S
            hi = max(math.ceil(timeline.end_s / STEP_S) * STEP_S, lo + STEP_S)
            self.slider = gui.add_slider(
                "Time (robot s)", min=round(lo, 1), max=round(hi, 1), step=STEP_S,
                initial_value=round(player.now(), 1),
            )  # fmt: skip
            self.speed = gui.add_dropdown(
                "Speed",
                [_speed_label(s) for s in SPEEDS],
                initial_value=_speed_label(player.speed),
            )
        self.button.on_click(lambda _e: self._toggle())
        self.slider.on_update(self._seek)
        self.speed.on_update(self._set_speed)
        self.handles = [self.button, self.slider, self.speed]
        self.gone = False  # the browser left: a late click must not update its widgets

    def _toggle(self) -> None:
        self.player.toggle()
        if not self.gone:
            self.follow()

    def _seek(self, event: Any) -> None:
        if event.client_id is not None:  # the browser moved it (not the play head's update)
            self.player.seek(float(self.slider.value))

    def _set_speed(self, event: Any) -> None:
        if event.client_id is not None:
            self.player.set_speed(float(str(self.speed.value).removesuffix("x")))

    def follow(self) -> None:
        """The slider at the play head, the button saying what a click does."""
        self.slider.value = round(self.player.now(), 1)
        label = "Pause" if self.player.playing else "Play"
        if self.button.label != label:
            self.button.label = label
            self.button.icon = (
                viser.Icon.PLAYER_PAUSE if label == "Pause" else viser.Icon.PLAYER_PLAY
            )

    def accepts(self, uuid: str, value: object) -> bool:
        """Whether ``value`` suits the widget ``uuid`` of these controls."""
        if uuid == self.button._impl.uuid:
            return isinstance(value, bool)
        if uuid == self.slider._impl.uuid:
            return (
                isinstance(value, int | float)
                and not isinstance(value, bool)
                and math.isfinite(value)
                and self.slider.min - STEP_S <= value <= self.slider.max + STEP_S
            )
        if uuid == self.speed._impl.uuid:
            return isinstance(value, str) and value in self.speed.options
        return False


class ReplayPanel(ConsolePanel):
    """The replay's banner and attempt records (shared) and each browser's player controls."""

    hz = 4.0

    def __init__(self, server: viser.ViserServer, timeline: Timeline, player: Player) -> None:
        self.timeline = timeline
        self.player = player
        gui = server.gui
        with gui.add_folder("Replay", order=ORDER):
            self.banner = gui.add_html(banner_html(timeline, player))
        with gui.add_folder("Attempt records", order=ORDER + 0.7):
            self.attempts = gui.add_html(attempts_html(timeline, player.now()))
        self._lock = threading.Lock()
        self._controls: dict[int, _Controls] = {}
        self._shown: dict[str, str] = {}

    def connect(self, client: viser.ClientHandle, guard: ClientGuard) -> None:
        """The browser's own play / pause, slider and speed."""
        with client.atomic():  # the widgets reach the browser already given and wired
            controls = _Controls(client, self.timeline, self.player)
            guard.give(client.client_id, *controls.handles)
        with self._lock:
            self._controls[client.client_id] = controls

    def disconnect(self, client_id: int) -> None:
        """Forget the browser's controls."""
        with self._lock:
            controls = self._controls.pop(client_id, None)
        if controls is not None:
            controls.gone = True

    def accepts(self, client_id: int, uuid: str, value: object) -> bool:
        """Whether the message is for this browser's player controls, with a fitting value."""
        with self._lock:
            controls = self._controls.get(client_id)
        return controls is not None and controls.accepts(uuid, value)

    def controls(self, client_id: int) -> _Controls | None:
        """A browser's player controls (tests click them)."""
        with self._lock:
            return self._controls.get(client_id)

    def draw(self, snap: Snapshot, view: SceneView) -> None:
        """The banner and attempts at the play head; every browser's slider follows it."""
        t = self.player.now()
        for key, handle, html in (
            ("banner", self.banner, banner_html(self.timeline, self.player)),
            ("attempts", self.attempts, attempts_html(self.timeline, t)),
        ):
            if self._shown.get(key) != html:
                handle.content = html
                self._shown[key] = html
        with self._lock:
            controls = list(self._controls.values())
        for c in controls:
            c.follow()
