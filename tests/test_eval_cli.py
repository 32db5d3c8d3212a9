"""``visslam eval`` on a synthetic run whose errors are drawn from its own covariances."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from visslam.cli.main import main
from visslam.core import se3
from visslam.core.stereo import StereoCamera
from visslam.eval.run_eval import evaluate_run
from visslam.filter.result import FilterResult
from visslam.io.dataset import Dataset, GroundTruth, Observations
from visslam.io.npz import save_dataset
from visslam.io.results import save_result, save_tum

N, M = 120, 40


def _truth(rng: np.random.Generator, n_frames: int = N) -> Dataset:
    N = n_frames
    tau = 0.1
    v = np.tile([5.0, 0.0, 0.0], (N, 1))
    w = np.tile([0.0, 0.0, 0.05], (N, 1))
    T = [np.eye(4)]
    for k in range(N - 1):
        T.append(T[-1] @ se3.exp(tau * np.r_[v[k], w[k]]))
    T = np.array(T)
    m = rng.uniform(-20, 60, (M, 3))
    obs = Observations.from_arrays(np.arange(M), np.arange(M), rng.uniform(100, 200, (M, 4)), N, M)
    cam = StereoCamera(np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]), 0.5, np.eye(4))
    gt = GroundTruth(T, m, v, w, np.zeros(M, bool))
    return Dataset(np.arange(N) * tau, v, w, cam, obs, ground_truth=gt)


def _result(rng: np.random.Generator, truth: GroundTruth, scale_claimed: float) -> FilterResult:
    """Estimates whose errors follow P (growing with time); the result claims scale_claimed * P."""
    k = np.arange(N)[:, None, None]
    A = rng.normal(size=(6, 6))
    P = (A @ A.T + np.eye(6)) * 1e-4 * (1 + k)
    xi = np.einsum("nij,nj->ni", np.linalg.cholesky(P), rng.normal(size=(N, 6)))
    est = truth.world_T_imu @ se3.inverse(se3.exp(xi))  # log(est^-1 T_true) = xi
    Pl = np.tile(np.diag([0.04, 0.09, 0.25]), (M, 1, 1))
    m = truth.m_world - rng.normal(size=(M, 3)) * np.sqrt([0.04, 0.09, 0.25])
    nis = rng.chisquare(4, 500)
    zeros = np.zeros(N, np.int64)
    return FilterResult("slam", np.arange(N) * 0.1, est, scale_claimed * P, m, scale_claimed * Pl,
                        np.ones(M, bool), zeros, zeros, zeros, zeros, nis, np.zeros(500, np.int64),
                        np.zeros(500, np.int64), np.zeros(N), 0.1, {"gate_probability": "1.0"})


@pytest.mark.parametrize("scale,expected", [(1.0, "consistent"), (0.1, "optimistic"), (10.0, "pessimistic")])
def test_single_run_verdicts(scale, expected):
    rng = np.random.default_rng(11)
    ds = _truth(rng)
    ev = evaluate_run(_result(rng, ds.ground_truth, scale), ds.ground_truth)
    verdicts = {c.quantity: c.verdict for c in ev.checks}
    assert verdicts["landmark"] == expected
    assert verdicts["nis"] == "consistent"
    # one run tests each checkpoint against chi2(n) itself: overconfidence by 10x is caught,
    # underconfidence mostly is not (that needs Monte Carlo), but it is never called optimistic
    if expected == "pessimistic":
        assert verdicts["pose"] in ("pessimistic", "consistent")
    else:
        assert verdicts["pose"] == expected


@pytest.mark.slow
def test_eval_cli_prints_table_and_writes_plots(tmp_path, capsys):
    rng = np.random.default_rng(12)
    ds = _truth(rng)
    save_dataset(ds, tmp_path / "data.npz")
    res = _result(rng, ds.ground_truth, 1.0)
    out = tmp_path / "run"
    save_result(res, out / "results.npz")
    save_tum(out / "trajectory.tum", res.timestamps_s, res.world_T_imu)
    assert main(["eval", str(out), "--truth", str(tmp_path / "data.npz"), "--segments", "10,20"]) == 0
    text = capsys.readouterr().out
    assert "ATE" in text and "RPE" in text and "10m" in text and "landmark" in text
    assert "consistent" in text
    for name in ("pose_errors.png", "nees.png", "nis.png", "landmark_errors.png"):
        assert (out / name).stat().st_size > 1000
    assert not list(out.glob(".*tmp*")) and not list(out.glob(".*png"))


def test_eval_cli_bad_input_is_one_line(tmp_path, capsys):
    rng = np.random.default_rng(13)
    ds = _truth(rng)
    save_dataset(ds, tmp_path / "data.npz")
    assert main(["eval", str(tmp_path / "missing"), "--truth", str(tmp_path / "data.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing" in err
    (tmp_path / "run").mkdir()
    save_result(_result(rng, ds.ground_truth, 1.0), tmp_path / "run" / "results.npz")
    assert main(["eval", str(tmp_path / "run"), "--truth", str(tmp_path / "nothere.npz")]) == 2
    assert "nothere.npz" in capsys.readouterr().err


def test_eval_cli_frame_deltas_option(tmp_path, capsys):
    rng = np.random.default_rng(14)
    ds = _truth(rng)
    save_dataset(ds, tmp_path / "data.npz")
    save_result(_result(rng, ds.ground_truth, 1.0), tmp_path / "run" / "results.npz")
    assert main(["eval", str(tmp_path / "run"), "--truth", str(tmp_path / "data.npz"), "--deltas", "3,7",
                 "--no-plots"]) == 0
    rows = [line.split()[0] for line in capsys.readouterr().out.splitlines() if line.startswith("  ")]
    assert "3f" in rows and "7f" in rows and "1f" not in rows


@pytest.mark.parametrize("case", ["no_truth", "other_length", "bad_results", "plots_under_a_file"])
def test_eval_cli_bad_inputs_are_one_line_exit_2(tmp_path, capsys, case):
    rng = np.random.default_rng(15)
    ds = _truth(rng)
    save_dataset(ds, tmp_path / "data.npz")
    save_result(_result(rng, ds.ground_truth, 1.0), tmp_path / "run" / "results.npz")
    argv = ["eval", str(tmp_path / "run"), "--truth", str(tmp_path / "data.npz")]
    needle = "data.npz"
    if case == "no_truth":
        save_dataset(replace(ds, ground_truth=None), tmp_path / "data.npz")
        needle = "ground truth"
    elif case == "other_length":
        save_dataset(_truth(rng, n_frames=80), tmp_path / "data.npz")
        needle = f"{N} frames but the truth has 80"
    elif case == "bad_results":
        (tmp_path / "run" / "results.npz").write_bytes(b"not an npz")
        needle = "results.npz"
    else:
        (tmp_path / "afile").write_text("x")
        argv += ["--plots", str(tmp_path / "afile" / "plots")]
        needle = "--plots"
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err and "Traceback" not in err


@pytest.mark.slow
def test_generate_run_eval_end_to_end(tmp_path, capsys, caplog):
    """generate -> run -> eval works, and a successful run shows the user no warnings (numpy's,
    or matplotlib's logged ones)."""
    import logging
    import warnings
    from pathlib import Path

    from simgen.plugin import generate

    scenario = Path(__file__).resolve().parent / "data" / "mc_near_field.toml"
    save_dataset(generate(str(scenario), seed=3), tmp_path / "nf.npz")
    with warnings.catch_warnings(record=True) as caught, caplog.at_level(logging.WARNING):
        warnings.simplefilter("always")
        assert main(["run", str(tmp_path / "nf.npz"), "--mode", "slam", "--out", str(tmp_path / "run"), "--quiet",
                     "--fix-extrinsic", "none"]) == 0
        capsys.readouterr()
        assert main(["eval", str(tmp_path / "run"), "--truth", str(tmp_path / "nf.npz"), "--segments", "10"]) == 0
    assert [str(w.message) for w in caught] == [] and caplog.records == []
    text = capsys.readouterr().out
    quantities = [line.split()[0] for line in text.splitlines()
                  if line.split()[:1] and line.split()[0] in ("pose", "position", "rotation", "landmark", "nis")
                  and "[" in line]
    assert quantities == ["pose", "position", "rotation", "landmark", "nis"]
    for name in ("pose_errors.png", "nees.png", "nis.png", "landmark_errors.png"):
        assert (tmp_path / "run" / name).stat().st_size > 1000
