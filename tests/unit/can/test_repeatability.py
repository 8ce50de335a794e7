"""ISO 9283 repeatability: the formula on hand-checked numbers, both log formats, bad logs named
with file and row, the CLI, and a short log produced by ``hw arm repeat --sim``."""

from __future__ import annotations

import json
import math

import pytest

from calibration.repeatability import analyse_log, position_repeatability
from harvestbot.cli import main
from harvestbot.core.errors import ConfigurationError


def test_rp_is_mean_distance_plus_three_sd():
    # Distances from the barycentre 0: 1, 1, 1, 1 -> mean 1, sd 0 -> RP 1.
    assert position_repeatability([-1.0, 1.0, -1.0, 1.0]).rp_mm == pytest.approx(1.0)
    # 3-D: points on a unit circle around the barycentre, one at the centre.
    pts = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 0)]
    fig = position_repeatability(pts)
    distances = [1, 1, 1, 1, 0]
    mean = sum(distances) / 5
    sd = math.sqrt(sum((d - mean) ** 2 for d in distances) / 4)
    assert fig.rp_mm == pytest.approx(mean + 3 * sd)
    with pytest.raises(ValueError, match="two trials"):
        position_repeatability([1.0])


def test_long_and_wide_logs_with_homing_groups(tmp_path):
    long_log = tmp_path / "long.csv"
    long_log.write_text(
        "trial,axis,reading_mm\n1,x,0.1\n2,x,-0.1\n3,x,0.1\n4,x,-0.1\n1,z,0.0\n2,z,0.02\n"
    )
    (result,) = analyse_log(long_log)
    assert result.homing is None and result.overall is None
    assert result.per_axis["x"].rp_mm == pytest.approx(0.1)
    assert set(result.per_axis) == {"x", "z"}
    wide = tmp_path / "wide.csv"
    rows = ["trial,homing,x,y,z"]
    rows += [f"{k},yes,{300 + 0.2 * (-1) ** k},250,250" for k in range(1, 7)]
    rows += [f"{k},no,300,{250 + 0.01 * (-1) ** k},250" for k in range(7, 13)]
    wide.write_text("\n".join(rows) + "\n")
    with_homing, without = analyse_log(wide)
    assert with_homing.homing is True and without.homing is False
    assert with_homing.per_axis["x"].rp_mm == pytest.approx(0.2)
    assert without.per_axis["y"].rp_mm == pytest.approx(0.01)
    assert without.overall is not None and without.overall.rp_mm == pytest.approx(0.01)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("a,b\n1,2\n", "header"),
        ("trial,axis,reading_mm\n1,w,0.1\n2,x,0.1\n", "row 2"),
        ("trial,x,y,z\n1,0,0,zero\n2,0,0,0\n", "row 2: z must be a number"),
        ("trial,axis,reading_mm\n1,x,0.1\n", "at least two"),
        ("trial,homing,x,y,z\n1,maybe,0,0,0\n", "homing must be yes/no"),
    ],
)
def test_bad_logs_name_file_and_row(tmp_path, text, match):
    log = tmp_path / "bad.csv"
    log.write_text(text)
    with pytest.raises(ConfigurationError, match=match) as info:
        analyse_log(log)
    assert str(log) in str(info.value)


def test_calibrate_repeatability_command(tmp_path, capsys):
    log = tmp_path / "log.csv"
    log.write_text("trial,x,y,z\n1,0.1,0,0\n2,-0.1,0,0\n3,0.1,0,0\n4,-0.1,0,0\n")
    assert main(["calibrate", "repeatability", str(log), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["groups"][0]["per_axis"]["x"]["rp_mm"] == pytest.approx(0.1)
    assert main(["calibrate", "repeatability", str(tmp_path / "missing.csv")]) == 2


def test_hw_arm_repeat_sim_writes_a_log_the_calibration_reads(tmp_path, capsys):
    log = tmp_path / "repeat.csv"
    argv = [
        "hw",
        "arm",
        "repeat",
        "--sim",
        "--sim-speed",
        "4",
        "--trials",
        "2",
        "--homing",
        "no",
        "--point",
        "60",
        "60",
        "60",
        "--away-mm",
        "20",
        "--out",
        str(log),
    ]
    assert main(argv) == 0
    capsys.readouterr()
    (result,) = analyse_log(log)
    assert result.homing is False and result.per_axis["x"].trials == 2
    # The emulated transmission error is a fraction of a millimetre.
    assert all(f.rp_mm < 0.5 for f in result.per_axis.values())
