"""A tiny evaluation end to end: real trials in the simulator, determinism across worker counts,
the JSON document and the HTML report."""

import json
import re

import pytest

from harvestbot.cli import main
from harvestbot.cli.eval_cmd import parse_seeds
from harvestbot.config import load_config
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import GrowthType
from harvestbot.eval.evaluate import EvalOptions, deterministic_part, evaluate
from harvestbot.eval.report import render_report
from harvestbot.eval.tally import FORMAT

TINY = {GrowthType.A: 1, GrowthType.B: 2}


def tiny(workers: int, configs: list[str]) -> EvalOptions:
    return EvalOptions(
        configs=configs,
        seeds=[1],
        workers=workers,
        targets=TINY,
        cycle_repeats=0,
        cycle_list=[(1, 2)],
    )


@pytest.fixture(scope="module")
def doc() -> dict:
    return evaluate(load_config(None), tiny(1, ["paper", "harvestbot"]))


def test_every_target_is_counted_with_at_most_two_attempts(doc):
    for name in ("paper", "harvestbot"):
        t2 = doc["results"][name]["table2"]
        assert t2["A"]["targets"] == 1 and t2["B"]["targets"] == 2
        assert t2["C"]["targets"] == 0
        for row in t2.values():
            assert row["first"] <= row["within_two"] <= row["targets"]
            assert row["unpicked"] == row["targets"] - row["within_two"]
        failures = sum(sum(c.values()) for c in doc["results"][name]["table3"].values())
        first_failures = sum(r["targets"] - r["first"] for r in t2.values())
        assert first_failures <= failures <= 2 * first_failures
    kinds = [(t["config"], t["kind"], t["growth"]) for t in doc["trial_list"]]
    assert kinds.count(("paper", "type", "B")) == 1  # one pair is two targets
    assert all(t["run_state"] == "completed" for t in doc["trial_list"])


def test_the_cycle_test_times_the_picks(doc):
    t4 = doc["results"]["paper"]["table4"]["1"]
    (test,) = t4["tests"]
    assert test["ripe"] == 2 and 0 < test["picked"] <= 2
    # A pick takes seconds (approach, search lift, scan, cut, retreat), not minutes.
    assert 2.0 < test["per_berry_s"] < 30.0
    assert t4["mean_per_berry_s"] == test["per_berry_s"]
    assert doc["results"]["paper"]["table4"]["2"]["tests"] == []


def test_the_json_document_has_the_tables_and_the_papers_figures(doc):
    data = json.loads(json.dumps(doc))
    assert data["format"] == FORMAT and data["seed"] == 1
    assert set(data["results"]) == {"paper", "harvestbot"}
    for part in ("table2", "table3", "table4"):
        assert part in data["paper"] and part in data["results"]["paper"]
    assert data["paper"]["table2"]["B"]["first_rate"] == 72.7
    assert data["paper"]["table4"]["speedup"] == pytest.approx(6.1 / 4.6, abs=1e-3)
    assert {c["name"] for c in data["checks"]} >= {
        "harvestbot beats paper on type A's first attempt"
    }
    assert [c["name"] for c in data["configs"]] == ["paper", "harvestbot"]


def test_the_report_is_one_self_contained_page(doc):
    html = render_report(doc)
    assert html.startswith("<!DOCTYPE html>")
    assert html.count("<svg") == 5  # first, two attempts, cycle times, two location plots
    assert "Table 2" in html and "Table 3" in html and "Table 4" in html
    assert "Protocol of <b>seed 1</b>" in html
    assert not re.search(r"(src|href)=\"?https?:", html)  # nothing fetched from elsewhere


def test_results_do_not_depend_on_the_number_of_workers(doc):
    two = evaluate(load_config(None), tiny(2, ["paper", "harvestbot"]))
    assert deterministic_part(two) == deterministic_part(doc)


def test_pooled_seeds_add_up_the_single_seed_protocols(doc):
    pooled_opts = tiny(2, ["paper", "harvestbot"])
    pooled_opts.seeds = [1, 2]
    second_opts = tiny(2, ["paper", "harvestbot"])
    second_opts.seeds = [2]
    pooled = evaluate(load_config(None), pooled_opts)
    second = evaluate(load_config(None), second_opts)
    assert pooled["seeds"] == [1, 2] and pooled["trials"] == doc["trials"] + second["trials"]
    for name in ("paper", "harvestbot"):
        for t in "AB":
            rows = [d["results"][name]["table2"][t] for d in (doc, second, pooled)]
            for key in ("targets", "first", "within_two"):
                assert rows[2][key] == rows[0][key] + rows[1][key], (name, t, key)
    # Failure locations keep the seeds' targets apart (the same index on two seeds).
    keys = [loc["target"] for loc in pooled["results"]["paper"]["locations"]]
    assert len(keys) == len(set(keys))


def test_seed_lists_are_ranges_or_lists():
    assert parse_seeds("1-4") == [1, 2, 3, 4]
    assert parse_seeds("3,1, 2-3") == [3, 1, 2]
    for bad in ("", "a-b", "4-2", "-1", "1-200"):
        with pytest.raises(ConfigurationError, match="--seeds"):
            parse_seeds(bad)


def test_the_command_writes_json_and_report(tmp_path, capsys):
    out, page = tmp_path / "eval.json", tmp_path / "eval.html"
    code = main(
        [
            "eval",
            "--config",
            "paper",
            "--scale",
            "0.03",
            "--cycle-repeats",
            "0",
            "--quiet",
            "--json",
            str(out),
            "--report",
            str(page),
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "Table 2" in text and "Checks:" in text
    data = json.loads(out.read_text())
    assert list(data["results"]) == ["paper"]
    assert [data["results"]["paper"]["table2"][t]["targets"] for t in "ABCDE"] == [1, 2, 1, 2, 1]
    assert "<svg" in page.read_text()


def test_bad_options_are_one_line_errors(capsys):
    assert main(["eval", "--scale", "0"]) == 2
    assert "--scale" in capsys.readouterr().err
    assert main(["eval", "--workers", "0", "--scale", "0.03", "--quiet"]) == 2
    assert "--workers" in capsys.readouterr().err
