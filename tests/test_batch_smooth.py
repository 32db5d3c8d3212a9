"""``visslam smooth``: the GTSAM batch reference (conventions, noiseless truth, beats the filter, CLI)."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

gtsam = pytest.importorskip("gtsam")

from simgen.generate import generate  # noqa: E402
from simgen.scenario import load_scenario, override  # noqa: E402
from visslam.batch import stereo3  # noqa: E402
from visslam.batch.graph import TO_GTSAM, between_covariances  # noqa: E402
from visslam.batch.landmarks import initialize_landmarks  # noqa: E402
from visslam.batch.marginals import from_gtsam_pose_covariance  # noqa: E402
from visslam.batch.problem import make_problem  # noqa: E402
from visslam.batch.smoother import SmoothOptions, smooth  # noqa: E402
from visslam.cli.main import main  # noqa: E402
from visslam.core import se3  # noqa: E402
from visslam.core.stereo import observe  # noqa: E402
from visslam.eval.metrics import ate  # noqa: E402
from visslam.filter.config import FilterConfig  # noqa: E402
from visslam.filter.noise import from_dataset  # noqa: E402
from visslam.filter.predict import dead_reckoning  # noqa: E402
from visslam.filter.run import initial_pose, run_filter  # noqa: E402
from visslam.io.npz import save_dataset  # noqa: E402
from visslam.io.results import load_result, save_result  # noqa: E402

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "loop_small.toml"
KITTI = SCENARIO.with_name("kitti03_like.toml")
NO_MARGINALS = SmoothOptions(marginals="none")


@pytest.fixture(scope="module")
def noiseless():
    sc = override(load_scenario(SCENARIO), trajectory__n_frames=120, camera__noise_sigma_px=0.0,
                  camera__outlier_fraction=0.0, imu__noise_sigma_v=[0.0] * 3, imu__noise_sigma_w=[0.0] * 3)
    return generate(sc, seed=7)


@pytest.fixture(scope="module")
def noisy():
    """loop_small, 250 frames, with 1 % outliers so the gate has work."""
    return generate(override(load_scenario(SCENARIO), trajectory__n_frames=250, camera__outlier_fraction=0.01), seed=2)


@pytest.fixture(scope="module")
def kitti_short():
    """The first 200 frames of kitti03_like (seed 3, its default): far, low-disparity scenery."""
    return generate(override(load_scenario(KITTI), trajectory__n_frames=200), seed=3)


@pytest.fixture(scope="module")
def noisy_file(noisy, tmp_path_factory):
    return save_dataset(noisy, tmp_path_factory.mktemp("batch") / "noisy.npz")


def config_of(ds) -> FilterConfig:
    return FilterConfig(noise=from_dataset(ds))


# --- conventions ------------------------------------------------------------------------

def test_gtsam_tangent_order_and_stereo_model_match_the_project(noisy):
    rng = np.random.default_rng(0)
    u = rng.normal(size=(5, 6))
    for x in u:
        assert np.allclose(gtsam.Pose3.Expmap(x[TO_GTSAM]).matrix(), se3.exp(x), atol=1e-12)
    gt = noisy.ground_truth
    o = noisy.observations
    c_T_w = stereo3.cam_T_world(noisy.camera, gt.world_T_imu)[o.frame]
    pred = stereo3.predict(noisy.camera, c_T_w, gt.m_world[o.landmark])
    assert np.allclose(pred.z3, stereo3.measurement3(observe(noisy.camera, gt.world_T_imu[o.frame],
                                                             gt.m_world[o.landmark])), atol=1e-8)
    K, cam = noisy.camera.K, noisy.camera
    stereo_cam = gtsam.StereoCamera(gtsam.Pose3(gt.world_T_imu[o.frame[0]] @ cam.imu_T_cam),
                                    gtsam.Cal3_S2Stereo(K[0, 0], K[1, 1], 0.0, K[0, 2], K[1, 2], cam.baseline_m))
    sp = stereo_cam.project(gt.m_world[o.landmark[0]])
    assert np.allclose([sp.uL(), sp.uR(), sp.v()], pred.z3[0], atol=1e-8)
    # point Jacobian against finite differences
    m = gt.m_world[o.landmark[:3]]
    h = 1e-5
    for i in range(3):
        d = np.zeros(3)
        d[i] = h
        fd = (stereo3.predict(cam, c_T_w[:3], m + d).z3 - stereo3.predict(cam, c_T_w[:3], m - d).z3) / (2 * h)
        assert np.allclose(fd, pred.H_point[:3, :, i], rtol=1e-5, atol=1e-6)


def test_covariance_conversions(noisy):
    P = np.arange(36.0).reshape(6, 6)
    P = P @ P.T
    ours = from_gtsam_pose_covariance(P)
    assert np.allclose(ours[np.ix_(TO_GTSAM, TO_GTSAM)], P)
    problem = make_problem(noisy, from_dataset(noisy), initial_pose(noisy), 1e-6)
    C = between_covariances(problem)
    s = problem.step_sigma[0][TO_GTSAM]
    assert np.allclose(np.diag(C[0]), s**2, rtol=0.05)  # J is close to I for a small step
    assert np.all(np.linalg.eigvalsh(C) > 0)


def test_single_frame_landmarks_are_not_unknowns(noisy):
    problem = make_problem(noisy, from_dataset(noisy), initial_pose(noisy), 1e-6)
    o = noisy.observations
    frames_per_landmark = np.array([np.unique(o.frame[o.landmark == j]).size for j in range(noisy.n_landmarks)])
    assert np.array_equal(problem.kept, frames_per_landmark >= 2)
    assert set(np.unique(problem.landmark)) == set(np.flatnonzero(problem.kept))


# --- estimates --------------------------------------------------------------------------

def test_landmark_initialization_is_exact_on_noiseless_data(noiseless):
    gt = noiseless.ground_truth
    problem = make_problem(noiseless, from_dataset(noiseless), initial_pose(noiseless), 1e-6)
    li = initialize_landmarks(problem.camera, gt.world_T_imu, problem.frame, problem.landmark, problem.z3,
                              problem.sigma3, noiseless.n_landmarks)
    assert np.array_equal(li.initialized, problem.kept)
    assert np.abs(li.m_world[li.initialized] - gt.m_world[li.initialized]).max() < 1e-6


@pytest.mark.slow
def test_noiseless_batch_recovers_the_truth(noiseless):
    gt = noiseless.ground_truth
    r = smooth(noiseless, config_of(noiseless), SmoothOptions(marginals="poses"))
    assert r.mode == "batch"
    assert np.abs(r.world_T_imu[:, :3, 3] - gt.world_T_imu[:, :3, 3]).max() < 1e-6
    assert np.abs(r.world_T_imu[:, :3, :3] - gt.world_T_imu[:, :3, :3]).max() < 1e-8
    ok = r.landmark_initialized
    assert ok.sum() > 0.8 * noiseless.n_landmarks
    assert np.abs(r.m_world[ok] - gt.m_world[ok]).max() < 1e-6
    assert np.all(np.isnan(r.m_world[~ok]))
    assert int(r.info["rejected"]) == 0 and r.info["gate_converged"] == "True"
    total = r.n_updates + r.n_rejected + r.n_skipped + r.n_initialized
    assert np.array_equal(total, noiseless.observations.per_frame_counts())
    assert np.all(np.isfinite(r.pose_covariance)) and np.all(np.isnan(r.landmark_covariance))


@pytest.mark.slow
def test_noisy_batch_beats_dead_reckoning_and_the_filter(kitti_short):
    """On kitti03_like's first 200 frames the batch beat the course's standard EKF (Cartesian
    landmarks) on each of seeds 1-8 (unaligned ATE 0.05-0.22 m against 0.16-0.63 m; its
    low-disparity drift). The default filter (invariant, inverse depth) is not 2x off the batch
    (seed 3: 0.126 m against 0.072 m), so it is not the comparison here. On
    loop_small the two are within the batch's own uncertainty (250 frames: the batch won on 6
    of 8 seeds), so a single-seed comparison there would test luck, not the estimator."""
    ds = kitti_short
    gt = ds.ground_truth
    config = config_of(ds)
    r = smooth(ds, config, SmoothOptions(marginals="poses"))
    dr = dead_reckoning(initial_pose(ds), ds.twists_imu, ds.tau_s)
    slam = run_filter(ds, "slam", replace(config, variant="ekf", landmark_chart="cartesian"))
    for align in ("none", "se3"):
        e_batch = ate(r.world_T_imu, gt.world_T_imu, align).position_rmse_m
        e_dr = ate(dr, gt.world_T_imu, align).position_rmse_m
        e_slam = ate(slam.world_T_imu, gt.world_T_imu, align).position_rmse_m
        assert e_batch < 0.5 * e_dr and e_batch < 0.5 * e_slam, (align, e_batch, e_dr, e_slam)
    # the gate removes every mismatch that made it into the problem (and few inliers)
    o = ds.observations
    in_graph = r.landmark_initialized[o.landmark]
    n_out = int(gt.outlier[in_graph].sum())
    assert n_out > 0 and n_out <= int(r.info["rejected"]) < 2 * n_out
    # pose marginals: NEES (6 dof) of the right order, neither wildly optimistic nor pessimistic
    from visslam.eval.consistency import pose_nees

    nees = pose_nees(r.world_T_imu, gt.world_T_imu, r.pose_covariance)[1:]
    assert 2 < np.nanmean(nees) < 15
    # starting from the filter reaches the same optimum (the objective does not depend on the start)
    r_f = smooth(ds, config, NO_MARGINALS, init=slam, init_name="slam")
    assert np.abs(r_f.world_T_imu[:, :3, 3] - r.world_T_imu[:, :3, 3]).max() < 1e-6
    assert "slam" in r_f.info["init"]


# --- command line -----------------------------------------------------------------------

@pytest.mark.slow
def test_cli_writes_results_that_eval_reads(noisy_file, tmp_path, capsys):
    out = tmp_path / "batch"
    assert main(["smooth", str(noisy_file), "--out", str(out), "--marginals", "poses", "--fix-extrinsic", "none"]) == 0
    cap = capsys.readouterr()
    assert "mode batch" in cap.out and "gate round" in cap.out and "ATE position RMSE" in cap.out
    assert "visslam smooth: round:" in cap.err
    r = load_result(out / "results.npz")
    for key in ("solver", "iterations", "final_cost", "rejected", "time_s"):
        assert key in r.info
    assert (out / "trajectory.tum").is_file() and (out / "topview.png").is_file()
    assert main(["eval", str(out), "--truth", str(noisy_file), "--no-plots"]) == 0
    ev = capsys.readouterr().out
    assert "mode batch" in ev and "align none" in ev and "pose " in ev


@pytest.mark.slow
def test_eval_copes_without_marginals(noisy, noisy_file, tmp_path, capsys):
    r = smooth(noisy, config_of(noisy), NO_MARGINALS)
    assert np.all(np.isnan(r.pose_covariance))
    save_result(r, tmp_path / "results.npz")
    assert main(["eval", str(tmp_path), "--truth", str(noisy_file), "--plots", str(tmp_path / "p")]) == 0
    assert "align se3" in capsys.readouterr().out


@pytest.mark.slow
def test_cli_init_from_a_filter_run(noisy_file, tmp_path, capsys):
    run_dir = tmp_path / "run"
    assert main(["run", str(noisy_file), "--out", str(run_dir), "--quiet", "--fix-extrinsic", "none"]) == 0
    assert main(["smooth", str(noisy_file), "--init", str(run_dir), "--marginals", "none", "--quiet",
                 "--fix-extrinsic", "none", "--sigma-px", "1.5"]) == 0
    out = capsys.readouterr().out
    assert "init " + str(run_dir / "results.npz") in out and "sigma_px=1.5" in out


@pytest.mark.parametrize("args,needle", [
    (["smooth", "{tmp}/missing.npz"], "missing.npz"),
    (["smooth", "{tmp}/garbage.npz"], "garbage.npz"),
    (["smooth", "{file}", "--init", "{tmp}/nothing_here"], "nothing_here"),
    (["smooth", "{file}", "--init", "{short}"], "frames"),
    (["smooth", "{file}", "--config", "{tmp}/bad.toml"], "bad.toml"),
])
def test_cli_bad_input_is_one_line_exit_2(noisy, noisy_file, tmp_path, capsys, args, needle):
    (tmp_path / "garbage.npz").write_bytes(b"not an npz")
    (tmp_path / "bad.toml").write_text("[noise]\nsigma_pixel = 'x'\n")
    short = tmp_path / "short"
    short.mkdir()
    cut = generate(override(load_scenario(SCENARIO), trajectory__n_frames=20), seed=2)
    save_result(run_filter(cut, "predict", config_of(cut)), short / "results.npz")
    argv = [a.format(tmp=tmp_path, file=noisy_file, short=short) for a in args]
    assert main(argv + ["--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err and "Traceback" not in err


def test_missing_gtsam_is_one_line(noisy_file, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "gtsam", None)  # import fails as if not installed
    assert main(["smooth", str(noisy_file)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install '.[batch]'" in err


@pytest.mark.slow
def test_solver_failure_is_one_line(noisy_file, monkeypatch, capsys):
    from visslam.batch import solve as solve_module

    class Failing:
        def __init__(self, *args):
            pass

        def optimize(self):
            raise RuntimeError("Indeterminant linear system detected while working near variable 7\nmore text")

    monkeypatch.setattr(solve_module.gtsam, "LevenbergMarquardtOptimizer", Failing)
    assert main(["smooth", str(noisy_file), "--quiet", "--fix-extrinsic", "none"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Indeterminant" in err and "round 1" in err


def test_unknown_mode_in_a_results_file_is_named(noisy, tmp_path):
    r = run_filter(noisy, "predict", config_of(noisy))
    save_result(replace(r, mode="bogus"), tmp_path / "results.npz")
    from visslam.errors import DatasetError

    with pytest.raises(DatasetError, match="mode"):
        load_result(tmp_path / "results.npz")
