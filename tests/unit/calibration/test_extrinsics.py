"""Extrinsic calibration: recover a known transform from noisy pairs; refuse degenerate input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from calibration.extrinsics import (
    SAMPLE_FILE,
    fit_extrinsic,
    generate_pairs,
    read_pairs,
    write_pairs,
)
from harvestbot.cli import main
from harvestbot.config import load_config
from harvestbot.config.loader import DEFAULT_CONFIG
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.geometry import RigidTransform


def test_recovers_a_known_transform_from_noisy_pairs():
    truth = RigidTransform.from_rpy([610.0, -570.0, 295.0], math.radians(-88), 0.02, -0.03)
    cam, arm = generate_pairs(truth, count=20, noise_mm=1.0, seed=11)
    fit = fit_extrinsic(cam, arm)
    assert np.allclose(fit.arm_from_camera.translation, truth.translation, atol=2.0)
    assert np.allclose(fit.arm_from_camera.rotation, truth.rotation, atol=0.005)
    assert fit.rms_mm < 2.0 and len(fit.residuals_mm) == 20
    assert fit.rpy_deg[0] == pytest.approx(-88.0, abs=0.3)


def test_refuses_fewer_than_three_pairs():
    cam = np.array([[0.0, 0, 800], [100, 0, 800]])
    with pytest.raises(ConfigurationError, match="at least 3"):
        fit_extrinsic(cam, cam)


def test_refuses_collinear_points():
    line = np.array([[float(k) * 50, 0.0, 800.0] for k in range(6)])
    with pytest.raises(ConfigurationError, match="collinear"):
        fit_extrinsic(line, line + 5.0)


def test_bad_pair_file(tmp_path):
    p = tmp_path / "p.csv"
    p.write_text("cx,cy,cz,ax,ay\n1,2,3,4,5\n")
    with pytest.raises(ConfigurationError, match="header"):
        read_pairs(p)


def test_cli_prints_residuals_and_updates_the_config(tmp_path, capsys):
    config = tmp_path / "robot.toml"
    config.write_text(DEFAULT_CONFIG.read_text())
    truth = RigidTransform.from_rpy([620.0, -560.0, 310.0], math.radians(-90), 0.0, 0.01)
    cam, arm = generate_pairs(truth, count=10, noise_mm=0.5, seed=2)
    pairs = tmp_path / "pairs.csv"
    write_pairs(cam, arm, pairs)
    code = main(["calibrate", "extrinsics", str(pairs), "--out", str(tmp_path / "e.toml"),
                 "--update-config", str(config), "--json"])  # fmt: skip
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert len(result["residuals_mm"]) == 10 and result["rms_mm"] < 1.5
    got = load_config(config).camera.extrinsic.arm_from_camera()
    # What matters is where camera points land in the arm frame.
    assert np.abs(got.apply(cam) - truth.apply(cam)).max() < 2.5
    assert main(["calibrate", "extrinsics", str(SAMPLE_FILE), "--out",
                 str(tmp_path / "x.toml")]) == 0  # fmt: skip
