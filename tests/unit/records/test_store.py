import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import pytest

from harvestbot.cli import main
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import ArmId, FailureCause, PickOutcome
from harvestbot.records import AsyncHarvestStore, AttemptRecord, HarvestStore, summarise


def attempt(run, area, key, n, outcome, arm=ArmId.ARM1, cause=None, t0=0.0, dur=6.0):
    return AttemptRecord(
        run_id=run,
        area_id=area,
        arm=arm,
        target_key=key,
        attempt=n,
        outcome=outcome,
        started_s=t0,
        ended_s=t0 + dur,
        failure_cause=cause,
        berry_id=f"b-{key}",
        position_mm=(1.0, 2.0, 3.0),
        diameter_mm=33.0,
        detail={"scan_s": 1.2},
    )


def test_summary_counts_first_and_second_attempts(tmp_path):
    store = HarvestStore(tmp_path / "h.sqlite")
    run = store.start_run(robot="sim", source="row", arms=2, seed=1)
    area = store.start_area(run, 0, "r1-a1", row="r1", offset_mm=0.0, time_s=0.0, sunlight=120)
    store.record_attempt(attempt(run, area, "t1", 1, PickOutcome.PICKED))
    store.record_attempt(
        attempt(run, area, "t2", 1, PickOutcome.FAILED, cause=FailureCause.SWINGING)
    )
    store.record_attempt(attempt(run, area, "t2", 2, PickOutcome.PICKED))
    store.record_attempt(
        attempt(run, area, "t3", 1, PickOutcome.FAILED, ArmId.ARM2, FailureCause.TOO_BIG)
    )
    store.record_attempt(
        attempt(run, area, "t3", 2, PickOutcome.FAILED, ArmId.ARM2, FailureCause.TOO_BIG)
    )
    store.record_attempt(attempt(run, area, "t4", 1, PickOutcome.PICKED, ArmId.ARM2, dur=4.0))
    p = store.punnet_attached(run, ArmId.ARM1, 0.0)
    store.punnet_filled(p, 2, 0.3)
    store.end_area(area, time_s=30.0, detections=4)
    store.end_run(run, "completed")
    s = summarise(store)
    assert s["targets"] == 4
    assert s["picked"] == 3 and s["picked_first_attempt"] == 2
    assert s["first_attempt_rate"] == 50.0 and s["two_attempt_rate"] == 75.0
    assert s["failure_causes"] == {"too_big_for_gripper": 2, "swinging_after_neighbour_pick": 1}
    assert s["seconds_per_berry"] == {"arm1": 9.0, "arm2": 16.0}
    assert s["punnets_used"] == 1 and s["berries_in_punnets"] == 2
    store.close()


def test_resume_point_follows_resumed_runs(tmp_path):
    store = HarvestStore(tmp_path / "h.sqlite")
    assert store.resume_point() is None
    run = store.start_run(robot="sim", source="tunnel", arms=2, seed=3)
    for seq in range(3):
        a = store.start_area(run, seq, f"n{seq}", row="r1", offset_mm=seq * 1200.0, time_s=seq)
        store.end_area(a, time_s=seq + 0.5, detections=1)
    store.start_area(run, 3, "n3", row="r1", offset_mm=3600.0, time_s=4)  # killed here
    rp = store.resume_point()
    assert rp is not None and rp.run_id == run and rp.next_seq == 3
    again = store.start_run(robot="sim", source="tunnel", arms=2, seed=3, resumed_from=run)
    a = store.start_area(again, 3, "n3", row="r1", offset_mm=3600.0, time_s=5)
    store.end_area(a, time_s=6, detections=0)
    rp2 = store.resume_point()
    assert rp2 is not None and rp2.run_id == again and rp2.next_seq == 4
    store.end_run(again, "completed")
    assert store.resume_point() is None  # the chain completed: nothing is left to resume
    store.close()


def test_bad_database_files(tmp_path):
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"this is not sqlite at all" * 100)
    with pytest.raises(ConfigurationError, match="not a harvest records database"):
        HarvestStore(junk)
    with pytest.raises(ConfigurationError, match="not a regular file"):
        HarvestStore(tmp_path)
    newer = tmp_path / "newer.sqlite"
    HarvestStore(newer).close()
    con = sqlite3.connect(newer)
    con.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    con.commit()
    con.close()
    with pytest.raises(ConfigurationError, match="newer than this harvestbot"):
        HarvestStore(newer)


async def test_async_store_keeps_call_order(tmp_path):
    store = AsyncHarvestStore(HarvestStore(tmp_path / "a.sqlite"))
    run = await store.call(store.store.start_run, robot="sim", source="x", arms=1, seed=None)
    area = await store.call(
        store.store.start_area, run, 0, "n0", row=None, offset_mm=None, time_s=0
    )
    for i in range(20):
        await store.call(
            store.store.record_attempt, attempt(run, area, f"t{i}", 1, PickOutcome.PICKED)
        )
    s = await store.call(summarise, store.store)
    assert s["picked"] == 20
    await store.close()


WRITER = textwrap.dedent(
    """
    import sys
    from harvestbot.core.types import ArmId, PickOutcome
    from harvestbot.records import AttemptRecord, HarvestStore
    store = HarvestStore(sys.argv[1])
    run = store.start_run(robot="sim", source="kill-test", arms=1, seed=0)
    area = store.start_area(run, 0, "n0", row=None, offset_mm=None, time_s=0.0)
    i = 0
    while True:
        store.record_attempt(AttemptRecord(run_id=run, area_id=area, arm=ArmId.ARM1,
            target_key=f"t{i}", attempt=1, outcome=PickOutcome.PICKED, started_s=i, ended_s=i + 1))
        print(i, flush=True)  # only after the commit returned
        i += 1
    """
)


def test_kill_9_keeps_every_completed_attempt(tmp_path):
    db = tmp_path / "killed.sqlite"
    child = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(db)], stdout=subprocess.PIPE, text=True
    )
    assert child.stdout is not None
    reported = []
    deadline = time.monotonic() + 20
    while len(reported) < 25 and time.monotonic() < deadline:
        reported.append(int(child.stdout.readline()))
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    child.stdout.close()
    assert len(reported) >= 25
    store = HarvestStore(db)
    keys = {r["target_key"] for r in store.query("SELECT target_key FROM pick_attempts")}
    assert {f"t{i}" for i in reported} <= keys
    assert store.resume_point() is not None
    store.close()


def test_records_summary_command(tmp_path, capsys):
    db = tmp_path / "h.sqlite"
    store = HarvestStore(db)
    run = store.start_run(robot="sim", source="row", arms=1, seed=1)
    area = store.start_area(run, 0, "n0", row="r1", offset_mm=0.0, time_s=0.0)
    store.record_attempt(attempt(run, area, "t1", 1, PickOutcome.PICKED))
    store.close()
    assert main(["records", "summary", str(db)]) == 0
    assert "picked 1" in capsys.readouterr().out
    assert main(["records", "summary", str(db), "--json"]) == 0
    assert '"first_attempt_rate": 100.0' in capsys.readouterr().out
    assert main(["records", "summary", str(tmp_path / "none.sqlite")]) == 2
    assert "file not found" in capsys.readouterr().err
