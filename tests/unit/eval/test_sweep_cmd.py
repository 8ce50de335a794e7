"""``harvestbot sweep``: text, CSV, JSON and the HTML report of a tiny sweep, and its errors."""

from __future__ import annotations

import csv
import io
import json
import re

from harvestbot.cli import main

TINY = """
[sweep]
name = "tiny"
seeds = "1"
targets = { A = 1 }
cycle_tests = [[1, 2]]
baseline = { planning = { order = "optimal" } }
[grid.planning]
order = ["paper", "optimal"]
"""


def test_the_sweep_command_prints_and_writes_every_form(tmp_path, capsys):
    sweep = tmp_path / "tiny.toml"
    sweep.write_text(TINY)
    page, table = tmp_path / "tiny.html", tmp_path / "tiny.csv"
    assert main(["sweep", str(sweep), "--report", str(page), "--csv", str(table)]) == 0
    captured = capsys.readouterr()
    text = captured.out
    assert "harvestbot sweep 'tiny': 2 setting(s) on seed 1, base harvestbot" in text
    assert "baseline 'order=optimal'" in text and "order=paper  (planning.order=paper)" in text
    assert re.search(r"A\s+1\s+\d+\.\d \[", text) and "Table 4 per picked berry: 1 arm" in text
    assert "sweep: 4/4 trials" in captured.err and "s left" in captured.err
    rows = list(csv.DictReader(io.StringIO(table.read_text())))
    # One growth type: no "all types" row repeating it.
    assert [(r["setting"], r["type"]) for r in rows] == [
        ("order=paper", "A"),
        ("order=optimal", "A"),
    ]
    assert rows[0]["first_wins"] != "" and rows[1]["first_wins"] == ""  # the baseline has none
    html = page.read_text()
    assert html.startswith("<!DOCTYPE html>") and html.count("<svg") == 3
    assert "McNemar" in html and not re.search(r"(src|href)=\"?https?:", html)
    # Again: every trial from the cache, the same numbers, as JSON.
    assert main(["sweep", str(sweep), "--json", "--quiet"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "harvestbot-sweep/1" and doc["timing"]["cached_trials"] == 4
    assert doc["timing"]["trials_run"] == 0 and doc["baseline"] == "order=optimal"
    assert {c["setting"] for c in doc["comparisons"]} == {"order=paper"}


def test_a_bad_sweep_file_is_one_line_naming_the_key(tmp_path, capsys):
    sweep = tmp_path / "bad.toml"
    sweep.write_text("[sweep]\nseeds = '1'\n[grid.planning]\nunder_push_mm = ['deep']\n")
    assert main(["sweep", str(sweep), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"{sweep}: grid.planning.under_push_mm:" in err and err.count("\n") == 1
