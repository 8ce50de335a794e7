"""The replay player in the console: no browser gets the robot's controls, each gets play /
pause, a time slider and the speed, which drive the one play head through the console's edge
(a value of the wrong kind is refused there); the banner and attempt records follow the play
head."""

from __future__ import annotations

from pathlib import Path

import pytest
from console_helpers import RawClient, wait_until

from harvestbot.config.models import ConsoleConfig
from harvestbot.recording.player import Player
from harvestbot.recording.replay_link import ReplayLink
from harvestbot.recording.timeline import LogLine, Pose, Timeline
from web.console import Console
from web.replay_panel import ReplayPanel, attempts_html, banner_html


def _timeline() -> Timeline:
    """A recording of 100 robot seconds: two poses, two attempts, a log line."""
    tl = Timeline(Path("day.mcap"))
    tl.poses.add(0.0, Pose((0.0, 0.0, 0.0), {1: (100.0, 200.0, 300.0)}))
    tl.poses.add(100.0, Pose((0.0, 1.0, 0.0), {1: (500.0, 250.0, 320.0)}))
    for t, key, outcome, cause in ((30.0, "a0-t0", "picked", None),
                                   (60.0, "a0-t1", "failed", "not_detected")):  # fmt: skip
        tl.attempts.add(
            t,
            {"run_id": 1, "area_id": 1, "arm": 1, "target_key": key, "attempt": 1,
             "outcome": outcome, "failure_cause": cause, "x_mm": 400.0, "y_mm": 300.0,
             "z_mm": 300.0, "ended_s": t, "duration_s": 5.0},
        )  # fmt: skip
    tl.log.add(10.0, LogLine(10.0, "info", "perception", "a0: 2 ripe berries"))
    return tl


def test_the_banner_and_attempts_follow_the_play_head():
    tl = _timeline()
    player = Player(tl.start_s, tl.end_s)
    assert "cannot be commanded" in banner_html(tl, player) and "paused" in banner_html(tl, player)
    assert "no attempt yet" in attempts_html(tl, 20.0)
    html = attempts_html(tl, 70.0)
    assert "2 attempt record(s) so far" in html
    assert html.index("failed (not detected)") < html.index("picked")  # newest first
    assert "berry 2 of area 1" in html and "+1:00" in html
    player.seek(45.0)
    assert 'data-time="45.0"' in banner_html(tl, player)


@pytest.fixture
def replay_console():
    tl = _timeline()
    player = Player(tl.start_s, tl.end_s)
    made: list[ReplayPanel] = []

    def panel(server):
        made.append(ReplayPanel(server, tl, player))
        made[-1].hz = 1000.0  # drawn at every render (the console draws it four times a second)
        return made[-1]

    link = ReplayLink(tl, player)
    console = Console(link, ConsoleConfig(port=0), token=None, commands=False, panels=[panel])
    console.start(render_thread=False)
    client = RawClient(console.port)
    try:
        (client.client_id,) = wait_until(lambda: tuple(console.server.get_clients())[:1])
        yield console, made[0], player, client, link
    finally:
        client.close()
        console.stop()


def test_each_browser_drives_the_play_head_and_commands_nothing(replay_console):
    console, panel, player, client, link = replay_console
    controls = wait_until(lambda: panel.controls(client.client_id))
    assert console.controls(client.client_id) is None  # no Start, no e-stop, no token entry
    # The slider seeks (through the edge, as a browser sends it).
    client.set_value(controls.slider._impl.uuid, 42.0)
    wait_until(lambda: player.now() == 42.0)
    client.set_value(controls.speed._impl.uuid, "10x")
    wait_until(lambda: player.speed == 10.0)
    client.set_value(controls.button._impl.uuid, True)
    wait_until(lambda: player.playing and controls.button.label == "Pause")
    # Values that do not fit are refused at the edge and move nothing.
    before = console.stats().rejected_messages
    player.pause()
    at = player.now()
    client.set_value(controls.slider._impl.uuid, "soon")
    client.set_value(controls.slider._impl.uuid, 1e9)
    client.set_value(controls.speed._impl.uuid, "1000x")
    wait_until(lambda: console.stats().rejected_messages >= before + 3)
    assert player.now() == at and player.speed == 10.0
    # The render moves the slider to the play head without seeking.
    player.seek(70.0)
    console.render_once()
    assert controls.slider.value == 70.0 and player.now() == 70.0
    assert "2 attempt record(s)" in panel.attempts.content
    assert link.refused == []
