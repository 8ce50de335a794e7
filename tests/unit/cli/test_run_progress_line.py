"""The headless progress line on stderr: the console's progress figures in words (issue 19)."""

from __future__ import annotations

import asyncio
import dataclasses

from harvestbot.cli import run_cmd
from harvestbot.state import Progress, RunState
from web.fake_link import FakeRobotLink

PROGRESS = Progress(
    row=1, rows=2, row_name="row1", area=3, areas=8, areas_done=2, done_nodes=(),
    picked=9, attempted=11, expected=44, punnets=0, elapsed_s=125.0, remaining_s=375.0,
)  # fmt: skip


class _Coordinator:
    def __init__(self, state: RunState) -> None:
        self.snap = dataclasses.replace(
            FakeRobotLink(clock=lambda: 0.0).snapshot(), run_state=state, progress=PROGRESS
        )

    def snapshot(self):
        return self.snap


async def _lines(state: RunState, monkeypatch, capsys) -> str:
    monkeypatch.setattr(run_cmd, "PROGRESS_PERIOD_S", 0.01)
    task = asyncio.create_task(run_cmd._progress_lines(_Coordinator(state)))
    await asyncio.sleep(0.1)
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)
    return capsys.readouterr()


async def test_a_running_harvest_prints_where_it_is_once_per_change(monkeypatch, capsys):
    out = await _lines(RunState.RUNNING, monkeypatch, capsys)
    assert out.out == ""
    assert out.err.splitlines() == [
        "progress: row 1 of 2 (row1) · image area 3 of 8 (2 done) · 9 picked of 11 attempted, "
        "~44 expected · 0 punnet(s) filled · run time 2:05, ~6:15 left"
    ]


async def test_no_line_before_a_run(monkeypatch, capsys):
    assert (await _lines(RunState.IDLE, monkeypatch, capsys)).err == ""
