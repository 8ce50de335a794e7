"""``harvestbot hw gripper ... --sim`` and ``bench gripper`` run the real driver on the emulator."""

from __future__ import annotations

import json

from harvestbot.cli import main


def run_json(capsys, *argv):
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_ping(capsys):
    out = run_json(capsys, "hw", "gripper", "ping", "--sim", "--count", "5")
    assert out["device"] == "gripper1"
    assert out["firmware"]["protocol"] == 1
    assert out["latency"]["requests"] == 5
    assert out["latency"]["rtt_median_ms"] > 0


def test_sensors_with_a_short_stream(capsys):
    out = run_json(capsys, "hw", "gripper", "sensors", "--sim", "--stream", "0.1", "--arm", "2")
    assert out["device"] == "gripper2"
    assert out["ir"]["diameter_mm"] == 30.0
    assert out["punnet"]["attached"] is True
    assert out["stream"]["samples"] > 1
    assert out["stream"]["lost"] == 0


def test_cut_and_clamps(capsys):
    assert run_json(capsys, "hw", "gripper", "cut", "--sim")["verified"] is True
    out = run_json(capsys, "hw", "gripper", "clamps", "open", "--sim")
    assert out["punnet_attached"] is False


def test_text_output(capsys):
    assert main(["hw", "gripper", "sensors", "--sim"]) == 0
    text = capsys.readouterr().out
    assert "IR distances [7.5, 7.5, 7.5] mm; section centre (0.0, 0.0) mm, diameter 30.0" in text


def test_missing_port_is_one_clear_line(capsys):
    assert main(["hw", "gripper", "ping", "--port", "/nonexistent/ttyACM7"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith("harvestbot: error: gripper1: cannot open /nonexistent/ttyACM7")


def test_bench(capsys):
    out = run_json(capsys, "bench", "gripper", "--requests", "5", "--seconds", "0.1", "--load")
    assert out["latency"]["requests"] == 5
    assert out["stream"]["samples"] > 1
    assert out["perception_load"] is True
    assert out["load_frames"] > 0
    assert "stream_target_met" in out
