"""Light-model calibration: the fit recovers the generating coefficients; files and errors."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from calibration.light import (
    SAMPLE_FILE,
    fit_light_model,
    generate_samples,
    light_table_lines,
    read_samples,
    set_toml_table,
    update_config_file,
    write_samples,
)
from harvestbot.cli import main
from harvestbot.config import load_config
from harvestbot.config.loader import DEFAULT_CONFIG
from harvestbot.config.models import LightModelConfig
from harvestbot.core.errors import ConfigurationError

PAPER = LightModelConfig()


def test_fit_recovers_the_generating_coefficients():
    rows = np.array(generate_samples(count=4000, seed=1))
    fit = fit_light_model(rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3])
    assert fit.s2 == pytest.approx(PAPER.s2, abs=0.00008)
    assert fit.s1 == pytest.approx(PAPER.s1, abs=0.03)
    assert fit.s0 == pytest.approx(PAPER.s0, abs=2.0)
    assert fit.v1 == pytest.approx(PAPER.v1, abs=0.004)
    assert fit.v0 == pytest.approx(PAPER.v0, abs=0.8)
    assert fit.r2_s == pytest.approx(0.86, abs=0.03)
    assert fit.r2_v == pytest.approx(0.86, abs=0.03)
    assert fit.hue_mean == pytest.approx(1.0, abs=0.3)  # circular: around 0/179


def test_shipped_sample_file_is_like_the_papers():
    ir, h, s, v = read_samples(SAMPLE_FILE)
    assert len(ir) == 243
    fit = fit_light_model(ir, h, s, v)
    assert 0.8 <= fit.r2_s <= 0.92 and 0.8 <= fit.r2_v <= 0.92
    assert fit.v1 == pytest.approx(PAPER.v1, abs=0.01)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("a,b,c,d\n1,2,3,4\n", "header"),
        ("ir,h,s,v\n1,2,3\n", "row 2"),
        ("ir,h,s,v\n1,2,x,4\n", "row 2"),
        ("ir,h,s,v\n1,200,3,4\n", "row 2"),
        ("ir,h,s,v\n1,2,3,4\n", "at least"),
    ],
)
def test_bad_sample_files_name_the_problem(tmp_path, text, needle):
    p = tmp_path / "s.csv"
    p.write_text(text)
    with pytest.raises(ConfigurationError, match=needle):
        read_samples(p)


def test_set_toml_table_replaces_or_appends():
    text = "a = 1\n[vision.light]\ns2 = 0.1\n[planning]\nx = 2\n"
    out = set_toml_table(text, "vision.light", ["s2 = 0.5"])
    assert tomllib.loads(out) == {"a": 1, "vision": {"light": {"s2": 0.5}}, "planning": {"x": 2}}
    out2 = set_toml_table("a = 1\n", "vision.light", ["s2 = 0.5"])
    assert tomllib.loads(out2)["vision"]["light"]["s2"] == 0.5


def test_cli_fits_writes_fragment_and_updates_a_config(tmp_path, capsys):
    samples = tmp_path / "s.csv"
    write_samples(generate_samples(count=300, seed=3), samples)
    config = tmp_path / "robot.toml"
    config.write_text(DEFAULT_CONFIG.read_text())
    out = tmp_path / "light.toml"
    code = main(["calibrate", "light", str(samples), "--out", str(out),
                 "--update-config", str(config), "--json"])  # fmt: skip
    assert code == 0
    assert '"r2_s"' in capsys.readouterr().out
    fragment = tomllib.loads(out.read_text())["vision"]["light"]
    loaded = load_config(config).vision.light
    assert loaded.s2 == pytest.approx(fragment["s2"])
    assert loaded.s2 != PAPER.s2  # really rewritten
    assert main(["calibrate", "light", str(tmp_path / "missing.csv")]) == 2


def test_update_config_refuses_a_result_that_does_not_validate(tmp_path):
    config = tmp_path / "robot.toml"
    config.write_text(DEFAULT_CONFIG.read_text())
    before = config.read_text()
    with pytest.raises(ConfigurationError):
        update_config_file(config, "vision.light", ["s_residual_sd = -5"])
    assert config.read_text() == before
    fit = fit_light_model(*read_samples(SAMPLE_FILE))
    assert any(line.startswith("s2 = ") for line in light_table_lines(fit))
