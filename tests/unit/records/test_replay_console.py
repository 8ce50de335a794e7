"""``harvestbot replay RUN.mcap --console``: the play head (seek, play at a speed, pause, the end)
on an injected wall clock, the recording seen through the console's RobotLink at the play head's
time against the records of the same run, and the command's wiring."""

from __future__ import annotations

import asyncio

import pytest
from recording_kit import recorded_run

from harvestbot.cli import main
from harvestbot.recording.player import Player
from harvestbot.recording.replay_link import ReplayLink
from harvestbot.recording.timeline import load_timeline
from harvestbot.records import HarvestStore
from harvestbot.state import Command, CommandKind, RunState


class Wall:
    """A wall clock the test moves."""

    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def test_the_play_head_plays_at_its_speed_pauses_seeks_and_stops_at_the_end():
    wall = Wall()
    p = Player(10.0, 70.0, speed=2.0, wall=wall)
    assert p.now() == 10.0 and not p.playing
    wall.t += 5
    assert p.now() == 10.0  # paused: nothing moves
    p.play()
    wall.t += 5
    assert p.now() == pytest.approx(20.0)  # 2x: 10 recording s in 5 wall s
    p.pause()
    wall.t += 100
    assert p.now() == pytest.approx(20.0) and not p.playing
    assert p.seek(45.5) == 45.5 and p.now() == 45.5 and not p.playing
    assert p.seek(-3.0) == 10.0 and p.seek(1e9) == 70.0  # clamped to the recording
    p.seek(30.0)
    p.play()
    wall.t += 2
    p.seek(50.0)  # a seek while playing plays on from there
    wall.t += 1
    assert p.now() == pytest.approx(52.0) and p.playing
    p.set_speed(10.0)  # from where it is, faster
    wall.t += 1
    assert p.now() == pytest.approx(62.0)
    wall.t += 10
    assert p.now() == 70.0 and not p.playing  # the end: it stops there
    assert p.toggle() is True and p.now() == 10.0  # play at the end starts again
    assert p.toggle() is False
    with pytest.raises(ValueError, match="speed"):
        p.set_speed(0.0)
    with pytest.raises(ValueError, match="before it starts"):
        Player(5.0, 1.0)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """One recorded run (a few seconds) for the tests of this module."""
    return asyncio.run(recorded_run(tmp_path_factory.mktemp("replay-console")))


def test_the_replay_link_is_the_recording_at_the_play_heads_time(recording):
    db, mcap, seen = recording
    store = HarvestStore(db)
    try:
        rows = [dict(r) for r in store.query("SELECT * FROM pick_attempts ORDER BY attempt_id")]
    finally:
        store.close()
    tl = load_timeline(mcap)
    wall = Wall()
    player = Player(tl.start_s, tl.end_s, wall=wall)
    link = ReplayLink(tl, player)
    # At the start: nothing done yet, the run going on.
    start = link.snapshot()
    assert start.counters.attempts == 0 and start.run_state is RunState.RUNNING
    assert "cannot be commanded" in start.message
    # Halfway through the first attempt's time: exactly the attempts ended by then.
    t_mid = float(rows[len(rows) // 2]["ended_s"])
    player.seek(t_mid)
    mid = link.snapshot()
    assert mid.counters.attempts == sum(1 for r in rows if r["ended_s"] <= t_mid)
    assert mid.counters.picked == sum(
        1 for r in rows if r["ended_s"] <= t_mid and r["outcome"] == "picked"
    )
    # The arms stand where the newest transform put the grippers.
    pose = tl.poses.last(t_mid)
    assert pose is not None
    for arm in mid.arms:
        assert arm.position_mm == pytest.approx(pose.grippers_mm[int(arm.arm)])
    # The camera is the newest perceived frame, with its detections.
    frame = link.frame()
    result = tl.perception.last(t_mid)
    assert frame is not None and result is not None
    assert frame.frame_id == result["frame_id"]
    assert len(frame.detections) == len(result["detections"])
    size = result["intrinsics"]
    assert frame.image_bgr.shape[:2] == (size["height"], size["width"])
    # The 3D view's berries of the area, coloured by the attempts up to then.
    scene = link.scene()
    assert scene.berries and {b.state for b in scene.berries} <= {
        "hanging", "picked", "failed", "skipped", "target",
    }  # fmt: skip
    # At the end: every attempt row, every event, how the run ended.
    player.seek(tl.end_s)
    end = link.snapshot()
    assert end.counters.attempts == len(rows)
    assert end.counters.picked == sum(1 for r in rows if r["outcome"] == "picked")
    assert len(tl.log) == seen["events"] and len(end.events) == min(40, seen["events"])
    assert end.run_state is RunState.COMPLETED
    assert len(end.cycle_times) == end.counters.picked
    # Nothing is commanded.
    link.send(Command(CommandKind.START, source="console:1"))
    assert [c.kind for c in link.refused] == [CommandKind.START]


def test_replay_console_serves_the_recording_and_stops(recording, capsys):
    _db, mcap, _seen = recording
    assert main(["replay", str(mcap), "--console", "--port", "0", "--duration", "0.3"]) == 0
    out = capsys.readouterr().out
    assert "replaying" in out and "http://127.0.0.1:" in out and "nothing can be commanded" in out


def test_replay_console_refuses_a_bad_speed_and_a_missing_file(recording, tmp_path, capsys):
    _db, mcap, _seen = recording
    assert main(["replay", str(mcap), "--console", "--port", "0", "--speed", "0"]) == 2
    assert "--speed" in capsys.readouterr().err
    missing = tmp_path / "none.mcap"
    assert main(["replay", str(missing), "--console", "--port", "0"]) == 2
    assert "none.mcap" in capsys.readouterr().err
