"""``--record``: a simulated run recorded to MCAP and read back with a reader written from the
format's specification (mcap_spec_reader), independent of the writer."""

from __future__ import annotations

import itertools
import json
import sqlite3
import threading
from pathlib import Path

import pytest
from mcap_spec_reader import read
from recording_kit import ROW_SEED, recorded_run

from harvestbot.core.errors import ConfigurationError
from harvestbot.recording import topics
from harvestbot.recording.reader import read_recording
from harvestbot.recording.tap import BASE_ONLY_PERIOD_S, FIXED_TF_PERIOD_S
from harvestbot.recording.writer import Recorder
from harvestbot.sim.scenegen import generate_row

PROTOBUF_TOPICS = {
    topics.COLOR: "foxglove.CompressedImage",
    topics.DEPTH: "foxglove.RawImage",
    topics.CALIBRATION: "foxglove.CameraCalibration",
    topics.DETECTIONS: "foxglove.ImageAnnotations",
    topics.BERRIES: "foxglove.SceneUpdate",
    topics.TF: "foxglove.FrameTransforms",
    topics.LOG: "foxglove.Log",
}
JSON_TOPICS = {
    topics.PERCEPTION,
    topics.SUNLIGHT,
    topics.ATTEMPT,
    topics.AREA,
    topics.arm_status(1),
    topics.arm_status(2),
    topics.gripper_status(1),
    topics.gripper_ir(1),
}


def _rows(db: Path, sql: str) -> list[dict[str, object]]:
    con = sqlite3.connect(db)
    con.row_factory = sqlite3.Row
    try:
        return [dict(r) for r in con.execute(sql)]
    finally:
        con.close()


async def test_a_recorded_run_reads_back_with_every_schema_and_the_records_counts(tmp_path):
    db, mcap, seen = await recorded_run(tmp_path)
    f = read(mcap)
    assert f.has_footer
    assert seen["dropped"] == 0
    by_topic = f.by_topic()
    for ch in f.channels.values():  # every channel has its schema, and it decodes
        schema = f.schemas[ch.schema_id]
        assert schema.data, ch.topic
        if ch.topic in PROTOBUF_TOPICS:
            assert (schema.encoding, schema.name) == ("protobuf", PROTOBUF_TOPICS[ch.topic])
        else:
            assert schema.encoding == "jsonschema", ch.topic
        for m in by_topic.get(ch.topic, []):
            f.decode(m)
    assert set(PROTOBUF_TOPICS) | JSON_TOPICS <= set(by_topic)
    for topic, msgs in by_topic.items():  # timestamps monotonic per channel
        times = [m.log_time for m in msgs]
        assert times == sorted(times), topic

    # One attempt message per attempt row, equal to the row.
    attempts = _rows(db, "SELECT * FROM pick_attempts ORDER BY attempt_id")
    assert attempts
    assert [f.decode(m) for m in by_topic[topics.ATTEMPT]] == attempts
    # Each image area row as it started and as it ended.
    areas = _rows(db, "SELECT * FROM image_areas ORDER BY area_id")
    area_msgs = [f.decode(m) for m in by_topic[topics.AREA]]
    assert [a for a in area_msgs if a["event"] == "end"] == [{**a, "event": "end"} for a in areas]
    assert len(area_msgs) == 2 * len(areas)
    # One frame (colour, depth, calibration, annotations, result) per perception.
    n = seen["frames"]
    for topic in (topics.COLOR, topics.DEPTH, topics.CALIBRATION, topics.PERCEPTION):
        assert len(by_topic[topic]) == n, topic
    perceived = [f.decode(m) for m in by_topic[topics.PERCEPTION]]
    assert {p["area_id"] for p in perceived} == {a["area_id"] for a in areas}
    first = {p["area_id"]: p for p in reversed(perceived)}
    for a in areas:  # the area's first frame found the detections the area row counts
        assert len(first[a["area_id"]]["detections"]) == a["detections"] or a["detections"] == 0
    # The event log, line for line.
    assert len(by_topic[topics.LOG]) == seen["events"]
    image = f.decode(by_topic[topics.COLOR][0])
    assert image.format == "png" and image.data[:4] == b"\x89PNG"
    depth = f.decode(by_topic[topics.DEPTH][0])
    assert depth.encoding == "16UC1" and len(depth.data) == depth.step * depth.height
    # A /tf message holds the transforms that changed; the first holds the whole tree.
    first_tf = f.decode(by_topic[topics.TF][0])
    assert {t.child_frame_id for t in first_tf.transforms} == {
        "base",
        "arm",
        "gripper1",
        "gripper2",
        "camera",
    }
    # Then each frame only when it moved, and the whole tree again every FIXED_TF_PERIOD_S.
    decoded = [(m.log_time / 1e9, f.decode(m)) for m in by_topic[topics.TF]]
    whole = [t for t, tf in decoded if len(tf.transforms) == 5]
    assert max(b - a for a, b in itertools.pairwise(whole)) <= FIXED_TF_PERIOD_S + 0.2
    last: dict[str, tuple[float, ...]] = {}
    for t, tf in decoded:
        for x in tf.transforms:
            xyz = (x.translation.x, x.translation.y, x.translation.z, x.rotation.z)
            assert t in whole or last.get(x.child_frame_id) != xyz, (t, x.child_frame_id)
            last[x.child_frame_id] = xyz
    assert sum(len(tf.transforms) for _, tf in decoded) < 2 * len(decoded)
    # The base driving alone: its pose a few times a second, not at every sample.
    alone = [t for t, tf in decoded if [x.child_frame_id for x in tf.transforms] == ["base"]]
    assert len(alone) >= 2
    assert min(b - a for a, b in itertools.pairwise(alone)) >= BASE_ONLY_PERIOD_S - 1e-6


def test_a_full_queue_drops_and_counts_instead_of_blocking(tmp_path):
    started, release = threading.Event(), threading.Event()

    def slow(_t: float) -> object:
        started.set()
        release.wait(5)
        raise ValueError("never encoded")

    rec = Recorder(tmp_path / "r.mcap", max_queue=1)
    try:
        assert rec.put_proto("/slow", 0.0, slow)
        assert started.wait(5)
        assert rec.put_json("/a", 0.1, {"n": 1})  # waits in the queue
        assert not rec.put_json("/a", 0.2, {"n": 2})  # full: dropped, not blocked
        assert rec.stats().dropped == {"/a": 1}
    finally:
        release.set()
        stats = rec.close()
    assert stats.messages == {"/a": 1} and stats.errors == 1
    meta = json.loads(json.dumps(stats.as_dict()))
    assert meta["dropped"] == {"/a": 1}


def test_a_recording_into_a_missing_folder_is_an_error(tmp_path):
    with pytest.raises(ConfigurationError, match="does not exist"):
        Recorder(tmp_path / "nowhere" / "r.mcap")


def test_kill_9_leaves_a_recording_readable_up_to_its_last_complete_chunk(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    from mcap.stream_reader import StreamReader

    from harvestbot.sim.scene import save_scene

    scene, db, mcap = tmp_path / "row.yaml", tmp_path / "k.sqlite", tmp_path / "k.mcap"
    save_scene(generate_row(6000.0, ROW_SEED), scene)  # five areas: killed in the second
    cmd = [sys.executable, "-m", "harvestbot", "run", "--sim", str(scene), "--headless"]
    cmd += ["--direct", "--speed", "max", "--db", str(db), "--record", str(mcap)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout is not None
        deadline = time.monotonic() + 40
        for line in proc.stdout:  # area 0 done, area 1 being harvested
            if "perception: a1" in line or time.monotonic() > deadline:
                break
        time.sleep(1.0)  # past the writer's flush interval: some chunks are complete
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()

    f = read(mcap)
    assert not f.has_footer and f.complete_chunks >= 1
    by_topic = f.by_topic()
    for msgs in by_topic.values():
        for m in msgs:
            f.decode(m)  # every message of the complete chunks decodes
    # The mcap library's streaming reader opens it too and finds the same messages.
    with open(mcap, "rb") as fh:
        library = sum(
            1 for r in _records_until_cut(StreamReader(fh)) if type(r).__name__ == "Message"
        )
    assert library == len(f.messages) > 0
    # The records database is unaffected: intact, the run still running, and every attempt the
    # recording holds is a row of it (the recording loses only its unfinished chunk).
    con = sqlite3.connect(db)
    try:
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        con.close()
    assert [r["status"] for r in _rows(db, "SELECT status FROM runs")] == ["running"]
    rows = {r["attempt_id"]: r for r in _rows(db, "SELECT * FROM pick_attempts")}
    recorded = [f.decode(m) for m in by_topic.get(topics.ATTEMPT, [])]
    assert recorded and all(rows[a["attempt_id"]] == a for a in recorded)
    # Replay reads it too, to the same place.
    replayable = read_recording(mcap)
    assert replayable.truncated
    assert len(replayable.frames) + replayable.unpaired == len(by_topic[topics.PERCEPTION])


def _records_until_cut(reader: object) -> list[object]:
    from mcap.exceptions import EndOfFile

    out = []
    try:
        for r in reader.records:  # type: ignore[attr-defined]
            out.append(r)
    except EndOfFile:  # the cut
        pass
    return out


LAYOUT = Path(__file__).resolve().parents[3] / "fixtures" / "foxglove" / "harvestbot-layout.json"


def _leaves(node: object) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert isinstance(node, dict)
    return _leaves(node["first"]) + _leaves(node["second"])


async def test_the_foxglove_layout_shows_topics_and_fields_a_recording_has(tmp_path):
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    assert sorted(_leaves(layout["layout"])) == sorted(panels)
    assert {p.split("!")[0] for p in panels} >= {"3D", "Image", "Plot", "RosOut"}
    wanted: set[str] = set()
    fields: set[tuple[str, str]] = set()
    for cfg in panels.values():
        image = cfg.get("imageMode", {})
        wanted |= {image[k] for k in ("imageTopic", "calibrationTopic") if k in image}
        wanted |= set(image.get("annotations", {})) | set(cfg.get("topics", {}))
        wanted |= {cfg[k] for k in ("topicToRender", "topicPath") if k in cfg}
        for path in cfg.get("paths", []):
            topic, field = path["value"].split(".", 1)
            fields.add((topic, field))
    wanted |= {t for t, _ in fields}
    _db, mcap, _seen = await recorded_run(tmp_path)
    f = read(mcap)
    by_topic = f.by_topic()
    assert wanted <= set(by_topic), wanted - set(by_topic)
    for topic, field in fields:  # the plotted fields are in the messages
        assert field in f.decode(by_topic[topic][0]), (topic, field)


def test_a_repeated_ir_reading_is_recorded_once(tmp_path):
    from harvestbot.config import load_config
    from harvestbot.core.clock import VirtualClock
    from harvestbot.core.types import ArmId, IrReading
    from harvestbot.recording.tap import RunTap

    tap = RunTap(Recorder(tmp_path / "ir.mcap"), VirtualClock(), load_config(None))
    nothing = IrReading((None, None, None), None, None, 0.0)
    berry = IrReading((20.0, 22.0, None), (1.0, 2.0), 30.0, 0.01)
    for reading in (nothing, nothing, berry, berry, nothing):
        tap.ir(ArmId.ARM1, reading)
    tap.ir(ArmId.ARM2, nothing)  # each gripper has its own last reading
    stats = tap.recorder.close()
    assert stats.messages == {topics.gripper_ir(1): 3, topics.gripper_ir(2): 1}
