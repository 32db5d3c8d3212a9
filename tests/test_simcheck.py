"""``simgen simcheck``: a generated file against its own twin agrees (ratios ~1, same ranking);
a deliberately wrong twin (ten times the pixel noise) is flagged."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from simgen import simcheck as S
from simgen.cli import main as simgen_main
from simgen.generate import generate
from simgen.scenario import load_scenario, override
from simgen.twin import build_twin
from visslam.eval.benchmark import RowScore
from visslam.io.npz import load_dataset, save_dataset
from visslam.io.results import save_tum

pytestmark = pytest.mark.slow  # twins generated and run against their files

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
ROWS = "predict,inekf-inverse_depth,course-ekf"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A small generated 'real' file, its truth as TUM and its twin scenario."""
    d = tmp_path_factory.mktemp("simcheck")
    sc = override(load_scenario(SCENARIOS / "loop_small.toml"), trajectory__n_frames=200,
                  imu__noise_sigma_v=[0.3, 0.3, 0.3], imu__noise_sigma_w=[0.02, 0.02, 0.02])
    real = generate(sc, seed=2)
    save_dataset(real, d / "real.npz")
    save_tum(d / "gt.tum", real.timestamps_s, real.ground_truth.world_T_imu)
    twin = build_twin(load_dataset(d / "real.npz"), S.twin_truth(real), seed=0, iterations=3)
    (d / "twin.toml").write_text(twin.text)
    wrong = twin.text.replace("[camera]", "[camera]\nnoise_sigma_px = [3.0, 3.0, 3.0, 3.0]", 1)
    wrong = "\n".join(line for line in wrong.splitlines()
                      if not line.startswith("noise_sigma_px") or "3.0, 3.0" in line)
    (d / "wrong.toml").write_text(wrong + "\n")
    return d


def _run(files, twin: str, capsys) -> list[dict]:
    out = files / f"out_{twin}"
    code = simgen_main(["simcheck", str(files / "real.npz"), "--twin", str(files / twin), "--truth",
                        str(files / "gt.tum"), "--out", str(out), "--rows", ROWS, "--seeds", "4", "-q"])
    assert code == 0, capsys.readouterr().err
    lines = (out / "simcheck.csv").read_text().splitlines()
    keys = lines[0].split(",")
    return [dict(zip(keys, line.split(","))) for line in lines[1:]]


def test_twin_of_a_generated_file_agrees_with_it(files, capsys):
    rows = _run(files, "twin.toml", capsys)
    assert [r["row"] for r in rows] == ROWS.split(",")
    for r in rows:  # the ATE; a single short run's final drift is too noisy to hold to these bounds
        assert 0.67 <= float(r["ate_ratio"]) <= 1.5, r
    assert "same order: yes" in capsys.readouterr().out


def test_a_wrong_twin_is_flagged(files, capsys):
    rows = _run(files, "wrong.toml", capsys)
    slam = [r for r in rows if r["row"] != "predict"]
    assert all(r["agrees"] == "false" and float(r["ate_ratio"]) < 0.67 for r in slam), slam
    assert "does NOT stand in" in capsys.readouterr().out


def _score(name: str, ate: float, drift: float) -> RowScore:
    nan = float("nan")
    return RowScore(name, "slam", "", "", "", 10, ate, ate, nan, nan, nan, nan, 0, nan, drift, nan, nan, nan,
                    "n/a", 0, nan, nan, nan, nan)


def test_ranking_and_ratios():
    real = [_score("a", 1.0, 1.0), _score("b", 2.0, 2.0), _score("c", 3.0, 3.0)]
    twins = [[_score("a", 1.1, 1.0), _score("b", 1.9, 2.0), _score("c", 3.1, 9.0)],
             [_score("a", 0.9, 1.0), _score("b", 2.1, 2.0), _score("c", 2.9, 9.0)]]
    rows = S.combine(real, twins)
    assert [r.ate_twin_m for r in rows] == pytest.approx([1.0, 2.0, 3.0])
    assert rows[0].agrees and not rows[2].agrees  # c's drift ratio is 1/3
    rk = S.ranking(rows)
    assert rk.same_order and rk.tau == pytest.approx(1.0)
    inverted = S.ranking(S.combine(real, [[_score("a", 3.0, 1), _score("b", 2.0, 1), _score("c", 1.0, 1)]]))
    assert not inverted.same_order and inverted.tau == pytest.approx(-1.0)
    assert math.isnan(S.combine([_score("a", 1.0, 1.0)], [[_score("a", 0.0, 1.0)]])[0].ate_ratio)


def test_simcheck_bad_input_is_one_line(files, tmp_path, capsys):
    base = ["simcheck", str(files / "real.npz"), "--twin", str(files / "twin.toml"), "--out", str(tmp_path / "o")]
    for extra, message in ((["--truth", str(files / "missing.tum")], "missing.tum"),
                           ([], "--truth FILE: required"),
                           (["--truth", str(files / "gt.tum"), "--rows", "nope"], "--rows: unknown row 'nope'")):
        assert simgen_main(base + extra) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()
    missing_twin = ["simcheck", str(files / "real.npz"), "--twin", str(tmp_path / "no.toml"), "--truth",
                    str(files / "gt.tum"), "--out", str(tmp_path / "o")]
    assert simgen_main(missing_twin) == 2
    assert "no.toml" in capsys.readouterr().err
