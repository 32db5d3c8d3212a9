"""``visslam compare``: Monte Carlo studies of the filter variants side by side, and the
Monte Carlo file read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from visslam.cli.main import main
from visslam.eval.montecarlo import load_montecarlo

NEAR_FIELD = Path(__file__).resolve().parent / "data" / "mc_near_field.toml"
PREDICT = Path(__file__).resolve().parent / "data" / "mc_predict.toml"


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    d = tmp_path_factory.mktemp("mc")
    paths = []
    for v in ("ekf", "inekf"):
        p = d / f"{v}.npz"
        assert main(["montecarlo", str(NEAR_FIELD), "--runs", "3", "--mode", "slam", "--filter", v, "--workers", "1",
                     "--no-progress", "--out", str(p)]) == 0
        paths.append(p)
    return paths


@pytest.mark.slow
def test_montecarlo_file_round_trip_keeps_the_filter(studies):
    mc = load_montecarlo(studies[1])
    assert mc.n_runs == 3 and mc.mode == "slam" and mc.info["filter"] == "inekf"
    assert mc.pose_nees.shape[:2] == (3, 3) and np.isfinite(mc.pose_nees).all()


@pytest.mark.slow
def test_compare_prints_one_column_per_study_and_plots(studies, tmp_path, capsys):
    png = tmp_path / "cmp.png"
    assert main(["compare", *map(str, studies), "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "ekf+idp (3 runs)" in out and "inekf+idp (3 runs)" in out
    rows = {line.split()[0]: line for line in out.splitlines()[2:] if line.strip()}
    assert {"pose", "position", "rotation", "landmark", "nis"} <= set(rows)
    assert len(rows["pose"].split()) >= 2 + 2 * 2  # quantity, dof, then ANEES + verdict per study
    assert png.stat().st_size > 10_000


def test_compare_bad_inputs_are_one_line(studies, tmp_path, capsys):
    assert main(["compare", str(tmp_path / "missing.npz")]) == 2
    assert "missing.npz: no such file" in capsys.readouterr().err
    junk = tmp_path / "junk.npz"
    np.savez(junk, a=np.zeros(2))
    assert main(["compare", str(junk)]) == 2
    err = capsys.readouterr().err
    assert "junk.npz" in err and "missing key" in err and len(err.strip().splitlines()) == 1
    other = tmp_path / "p.npz"
    assert main(["montecarlo", str(PREDICT), "--runs", "2", "--mode", "predict", "--workers", "1", "--no-progress",
                 "--out", str(other)]) == 0
    capsys.readouterr()
    assert main(["compare", str(studies[0]), str(other)]) == 0  # two scenarios: one block each
    out = capsys.readouterr().out
    assert out.startswith("mc_near_field: 1 studies;") and "\n\nmc_predict: 1 studies;" in out
