"""The extrinsic doctor: mirrored on 03.npz, fine on 0027.npz, and right on synthetic data
whose extrinsic is correct by construction (and mirrored once flipped)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.cli.main import main
from visslam.diagnostics.extrinsic import FIX, diagnose, kabsch_trimmed
from visslam.filter.run import flip_extrinsic
from visslam.io.npz import load_dataset

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "loop_small.toml"


@pytest.fixture(scope="module")
def synthetic():
    return generate(override(load_scenario(SCENARIO), trajectory__n_frames=200), seed=2)


@pytest.mark.slow
def test_real_03_is_mirrored(real_data_dir):
    r = diagnose(load_dataset(real_data_dir / "03.npz"))
    assert r.verdict == "mirrored" and -1.3 < r.slope < -0.5 and r.fix == FIX


@pytest.mark.slow
def test_real_0027_is_fine(real_data_dir):
    r = diagnose(load_dataset(real_data_dir / "0027.npz"))
    assert r.verdict == "fine" and r.slope > 0.5 and r.fix == ""


def test_synthetic_fine_and_flipped_mirrored(synthetic):
    good = diagnose(synthetic)
    assert good.verdict == "fine" and abs(good.slope - 1.0) < 0.1
    bad = diagnose(flip_extrinsic(synthetic))
    assert bad.verdict == "mirrored" and abs(bad.slope + 1.0) < 0.1


def test_straight_line_is_inconclusive(synthetic):
    """Without turns (gyro z constant) there is nothing to judge by: no verdict, no fix."""
    still = dataclasses.replace(synthetic, angular_velocity_imu=np.zeros_like(synthetic.angular_velocity_imu))
    report = diagnose(still)
    assert report.verdict == "inconclusive" and report.fix == ""
    assert "fix: cannot tell" in report.describe() and "nan" not in report.describe()


def test_trimmed_kabsch_ignores_outliers():
    rng = np.random.default_rng(0)
    b = rng.normal(size=(40, 3)) * 10
    R = np.array([[np.cos(0.2), -np.sin(0.2), 0], [np.sin(0.2), np.cos(0.2), 0], [0, 0, 1]])
    a = b @ R.T + [1, 2, 3]
    a[:8] += rng.normal(size=(8, 3)) * 50  # mismatches
    assert np.abs(kabsch_trimmed(a, b) - R).max() < 1e-9


@pytest.mark.slow
def test_doctor_cli(real_data_dir, capsys):
    """Verdict, slope and fix on both real files."""
    assert main(["doctor", str(real_data_dir / "03.npz")]) == 0
    out = capsys.readouterr().out
    assert "extrinsic rotation: mirrored" in out and f"fix: {FIX}" in out and "--fix-extrinsic flip" in out
    assert float(out.split("gyro z: ")[1].split()[0]) < -0.5  # the slope is printed
    assert main(["doctor", str(real_data_dir / "0027.npz")]) == 0
    out = capsys.readouterr().out
    assert "extrinsic rotation: fine" in out and "fix: none needed" in out and float(out.split("gyro z: ")[1].split()[0]) > 0.5


def test_doctor_cli_bad_file(tmp_path, capsys):
    assert main(["doctor", str(tmp_path / "missing.npz")]) == 2
    err = capsys.readouterr().err
    assert "missing.npz" in err and "Traceback" not in err
