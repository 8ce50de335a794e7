"""``harvestbot records yield`` and ``records summary --run``: the grower's map of the records,
checked against the simulated world's truth and against hand-made records."""

from __future__ import annotations

import csv
import io
import json

import cv2
import pytest

from harvestbot.app import SimOptions, simulated_robot
from harvestbot.cli import main
from harvestbot.cli.records_cmd import ripe_truth
from harvestbot.config import load_config
from harvestbot.control.area import HarvestSettings
from harvestbot.core.types import ArmId, FailureCause, PickOutcome
from harvestbot.records import AttemptRecord, HarvestStore
from harvestbot.records.yield_export import Datum, row_lines, to_csv, to_geojson
from harvestbot.records.yield_map import build_yield, select_runs
from harvestbot.sim.farm import scene_farm
from harvestbot.sim.scene import save_scene
from harvestbot.sim.scenegen import generate_row


async def test_the_yield_of_a_simulated_run_agrees_with_the_worlds_truth(tmp_path):
    config = load_config(None)
    farm = scene_farm(generate_row(3600.0, 7), config)
    db = tmp_path / "y.sqlite"
    options = SimOptions(
        seed=1,
        speed=None,
        wire=False,
        db_path=str(db),
        settings=HarvestSettings(arms=2),
        max_areas=2,  # the third image area is never visited
    )
    async with simulated_robot(config, farm, options) as rig:
        await rig.coordinator.run()
        world = rig.world
        truth = {b: world.ground_truth_berry(b) for b in world.berry_ids()}
    store = HarvestStore(db)
    try:
        ymap = build_yield(store, select_runs(store, "last"), ripe_truth(farm, config))
    finally:
        store.close()
    ripe = {b: t for b, t in truth.items() if t.ripe}
    listed = {b.berry_id: b for b in ymap.berries}
    # Every ripe berry of the tunnel is listed once, picked or left, at its row and place.
    assert len(ymap.berries) == len(listed) and set(listed) == set(ripe)
    (row_id,) = farm.row_ids
    for bid, b in listed.items():
        assert b.row == row_id
        assert b.x_m == pytest.approx(ripe[bid].scene_center_mm.x / 1000.0)
        # Picked means severed into the gripper (a ripe berry a cut took along with another
        # included: the attempt's detail names it); left means still hanging.
        assert (b.status == "picked") == ripe[bid].picked, (bid, b)
        if b.status == "left":
            assert b.reason in {
                "unreachable",
                "failed twice",
                "failed once",
                "interrupted",
                "not attempted",
                "not visited",
            }
    totals = ymap.totals()
    assert totals["picked"] == sum(t.picked for t in ripe.values())
    assert totals["picked"] > 0
    assert totals["left_by_reason"].get("not visited", 0) > 0  # max_areas=2 of three
    not_visited = [b for b in ymap.berries if b.reason == "not visited"]
    assert all(b.x_m > 2.4 for b in not_visited)
    # The CSV and GeoJSON hold the same numbers.
    rows = list(csv.DictReader(io.StringIO(to_csv(ymap))))
    assert sum(int(r["picked"]) for r in rows) == totals["picked"]
    assert sum(int(r["left"]) for r in rows) == totals["left"]
    geo = to_geojson(ymap, row_lines(farm.map))
    points = [f for f in geo["features"] if f["geometry"]["type"] == "Point"]
    assert len(points) == len(ripe)
    wgs = to_geojson(ymap, row_lines(farm.map), Datum(52.0, -1.0))
    lon, lat = wgs["features"][0]["geometry"]["coordinates"][0]
    assert lon == pytest.approx(-1.0, abs=0.01) and lat == pytest.approx(52.0, abs=0.01)


def _attempt(run: int, area: int, key: str, n: int, outcome: PickOutcome, **kw: object):
    return AttemptRecord(
        run_id=run,
        area_id=area,
        arm=ArmId.ARM1,
        target_key=key,
        attempt=n,
        outcome=outcome,
        started_s=float(n),
        ended_s=float(n) + 1,
        **kw,  # type: ignore[arg-type]
    )


@pytest.fixture
def records_db(tmp_path):
    db = tmp_path / "h.sqlite"
    store = HarvestStore(db)
    old = store.start_run(robot="r", source="field", arms=1, seed=None)
    store.end_run(old, "completed")
    run = store.start_run(robot="r", source="field", arms=1, seed=None)
    a0 = store.start_area(run, 0, "n0", row="row1", offset_mm=0.0, time_s=0.0)
    a1 = store.start_area(run, 1, "n1", row="row1", offset_mm=1200.0, time_s=10.0)
    failed = PickOutcome.FAILED
    store.record_attempt(_attempt(run, a0, "t0", 1, PickOutcome.PICKED, position_mm=(300, 0, 0)))
    store.record_attempt(_attempt(run, a0, "t1", 1, failed, position_mm=(900, 0, 0)))
    store.record_attempt(_attempt(run, a0, "t1", 2, failed, position_mm=(900, 0, 0)))
    store.record_attempt(
        _attempt(
            run,
            a1,
            "t0",
            1,
            PickOutcome.SKIPPED,
            failure_cause=FailureCause.UNREACHABLE,
            position_mm=(100, 0, 0),
        )
    )
    store.record_attempt(
        _attempt(
            run,
            a1,
            "t1",
            1,
            failed,
            failure_cause=FailureCause.UNRIPE_SWALLOWED,
            position_mm=(500, 0, 0),
        )
    )
    store.end_area(a0, time_s=9.0, detections=2)
    store.end_area(a1, time_s=19.0, detections=4)  # two detections never attempted
    pid = store.punnet_attached(run, ArmId.ARM1, 1.0)
    store.punnet_filled(pid, 2, 1.0)
    store.punnet_released(pid, 12.0)
    store.close()
    return db


def test_yield_from_the_records_alone_places_each_target_and_says_why_it_was_left(records_db):
    store = HarvestStore(records_db)
    try:
        assert select_runs(store, "all") == [1, 2]
        ymap = build_yield(store, select_runs(store, "last"))
    finally:
        store.close()
    cells = {c["metre"]: c for c in ymap.bins()}
    assert cells[0]["picked"] == 1  # t0 at 0.3 m
    assert cells[0]["failed twice"] == 1  # t1 at 0.9 m
    assert cells[1]["unreachable"] == 1  # 1.2 + 0.1 m
    assert cells[1]["picked"] == 1 and cells[1]["unripe swallowed"] == 1  # 1.7 m, in the punnet
    assert cells[1]["not attempted"] == 2  # the area's centre, 1.8 m
    assert cells[1]["punnets"] == 1  # released while area 1 was harvested
    assert ymap.totals()["left_by_reason"] == {
        "unreachable": 1,
        "failed twice": 1,
        "not attempted": 2,
    }


def test_records_yield_command_writes_what_it_says(records_db, tmp_path, capsys):
    png, out_csv = tmp_path / "y.png", tmp_path / "y.csv"
    assert (
        main(["records", "yield", str(records_db), "--png", str(png), "--csv", str(out_csv)]) == 0
    )
    text = capsys.readouterr().out
    assert "total: picked 2, left 4" in text
    assert f"wrote the picture to {png}" in text and f"wrote the CSV to {out_csv}" in text
    assert cv2.imread(str(png)) is not None
    assert main(["records", "yield", str(records_db), "--geojson", str(tmp_path / "g.json")]) == 2
    assert "pass --map FILE" in capsys.readouterr().err
    assert main(["records", "yield", str(records_db), "--run", "7", "--json"]) == 2
    assert "no run 7: the database holds runs 1, 2" in capsys.readouterr().err
    assert main(["records", "yield", str(records_db), "--run", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["picked"] == 0


def test_records_summary_lists_the_runs_and_takes_a_run(records_db, capsys):
    assert main(["records", "summary", str(records_db)]) == 0
    out = capsys.readouterr().out
    assert "2 run(s)" in out and "summary of run 2:" in out
    assert "   run 1:" in out and " * run 2:" in out
    assert "attempts 5" in out
    assert main(["records", "summary", str(records_db), "--run", "all"]) == 0
    assert "summary of all runs pooled:" in capsys.readouterr().out
    assert main(["records", "summary", str(records_db), "--run", "1"]) == 0
    assert "attempts 0" in capsys.readouterr().out
    assert main(["records", "summary", str(records_db), "--run", "x"]) == 2
    assert "--run expects a run id, 'last' or 'all', got 'x'" in capsys.readouterr().err


def test_records_yield_of_a_scene_file_run_uses_its_truth(tmp_path, capsys):
    config = load_config(None)
    scene = tmp_path / "row.yaml"
    save_scene(generate_row(1200.0, 3), scene)
    db = tmp_path / "s.sqlite"
    assert (
        main(
            [
                "run",
                "--sim",
                str(scene),
                "--headless",
                "--direct",
                "--speed",
                "max",
                "--db",
                str(db),
                "--json",
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["records", "yield", str(db), "--sim", str(scene), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    farm = scene_farm(generate_row(1200.0, 3), config)
    assert out["with_truth"] and out["picked"] + out["left"] == farm.ripe_berries()
