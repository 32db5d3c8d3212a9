"""ATE/RPE agree with evo (APE/RPE translation and rotation-angle parts) on the same TUM files.

evo is in the ``test`` extra (``pip install -e .[test]``); without it the test skips, and
test_eval_metrics.py checks the same definitions against direct formulas.
"""

from __future__ import annotations

import numpy as np
import pytest

from visslam.core import se3
from visslam.eval import metrics
from visslam.io.results import save_tum

evo_metrics = pytest.importorskip("evo.core.metrics")
file_interface = pytest.importorskip("evo.tools.file_interface")


def _pair(tmp_path):
    rng = np.random.default_rng(21)
    T = [np.eye(4)]
    for _ in range(149):
        T.append(T[-1] @ se3.exp(np.r_[1.0, rng.normal(0, 0.05, 2), rng.normal(0, 0.03, 3)]))
    gt = np.array(T)
    est = se3.exp(np.array([0.5, -0.3, 0.2, 0.02, -0.01, 0.1])) @ gt @ se3.exp(rng.normal(0, 0.02, (150, 6)))
    t = np.arange(150) * 0.1
    save_tum(tmp_path / "gt.tum", t, gt)
    save_tum(tmp_path / "est.tum", t, est)
    # compare on what the files hold (9 decimals), as evo sees them
    from visslam.io.results import load_tum
    return load_tum(tmp_path / "gt.tum")[1], load_tum(tmp_path / "est.tum")[1]


def _evo(tmp_path, relation, align, rpe_delta=None):
    ref = file_interface.read_tum_trajectory_file(str(tmp_path / "gt.tum"))
    est = file_interface.read_tum_trajectory_file(str(tmp_path / "est.tum"))
    if align:
        est.align(ref, correct_scale=False)
    if rpe_delta is None:
        m = evo_metrics.APE(relation)
    else:
        m = evo_metrics.RPE(relation, delta=rpe_delta, delta_unit=evo_metrics.Unit.frames, all_pairs=True)
    m.process_data((ref, est))
    return m.get_statistic(evo_metrics.StatisticsType.rmse)


@pytest.mark.parametrize("align", [False, True])
def test_ate_matches_evo_ape(tmp_path, align):
    gt, est = _pair(tmp_path)
    ours = metrics.ate(est, gt, "se3" if align else "none")
    assert ours.position_rmse_m == pytest.approx(_evo(tmp_path, evo_metrics.PoseRelation.translation_part, align), rel=1e-6)
    assert ours.rotation_rmse_deg == pytest.approx(_evo(tmp_path, evo_metrics.PoseRelation.rotation_angle_deg, align), rel=1e-6)


@pytest.mark.parametrize("delta", [1, 7])
def test_rpe_matches_evo_rpe(tmp_path, delta):
    gt, est = _pair(tmp_path)
    (ours,) = metrics.rpe(est, gt, segments_m=(), frame_deltas=(delta,))
    assert ours.translation_rmse_m == pytest.approx(
        _evo(tmp_path, evo_metrics.PoseRelation.translation_part, False, delta), rel=1e-6)
    assert ours.rotation_rmse_deg == pytest.approx(
        _evo(tmp_path, evo_metrics.PoseRelation.rotation_angle_deg, False, delta), rel=1e-6)


# --- external truth: the whole `visslam eval --truth FILE.tum` path against evo_ape / evo_rpe ---

main_ape = pytest.importorskip("evo.main_ape")
main_rpe = pytest.importorskip("evo.main_rpe")
sync = pytest.importorskip("evo.core.sync")


def _external_pair(tmp_path, scale: float = 1.0):
    """A run (stamps every 0.1 s) and a truth file in another world frame whose stamps are
    jittered by up to 4 ms, start later, end earlier and miss a stretch: what evo associates."""
    from visslam.filter.result import FilterResult

    rng = np.random.default_rng(22)
    n = 200
    T = [np.eye(4)]
    for _ in range(n - 1):
        T.append(T[-1] @ se3.exp(np.r_[1.0, rng.normal(0, 0.05, 2), rng.normal(0, 0.03, 3)]))
    gt = np.array(T)
    t = 1317386425.0 + np.arange(n) * 0.1
    keep = np.r_[5:90, 110:190]
    t_truth = t[keep] + rng.uniform(-0.004, 0.004, keep.size)
    world_T_gtworld = se3.exp(np.array([10.0, -4.0, 2.0, 0.3, -0.2, 1.0]))
    save_tum(tmp_path / "gt.tum", t_truth, world_T_gtworld @ gt[keep])
    est = gt @ se3.exp(np.cumsum(rng.normal(0, 0.01, (n, 6)), axis=0))
    est[:, :3, 3] *= scale
    save_tum(tmp_path / "est.tum", t, est)
    zeros = np.zeros(n, np.int64)
    res = FilterResult("predict", t, est, np.tile(np.eye(6) * 1e-2, (n, 1, 1)), np.zeros((0, 3)),
                       np.zeros((0, 3, 3)), np.zeros(0, bool), zeros, zeros, zeros, zeros, np.zeros(0),
                       np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(n), 0.0, {}, imu_T_cam=np.eye(4))
    return res


def _evo_external(tmp_path, fn, relation, align, **kw):
    ref = file_interface.read_tum_trajectory_file(str(tmp_path / "gt.tum"))
    est = file_interface.read_tum_trajectory_file(str(tmp_path / "est.tum"))
    ref, est = sync.associate_trajectories(ref, est, max_diff=0.01)
    flags = {"none": dict(align_origin=True), "se3": dict(align=True), "sim3": dict(align=True, correct_scale=True)}
    return fn(ref, est, relation, **flags[align], **kw).stats["rmse"]


@pytest.mark.parametrize("align,scale", [("none", 1.0), ("se3", 1.0), ("sim3", 1.7)])
def test_external_truth_ate_matches_evo_ape(tmp_path, align, scale):
    from visslam.eval.external_truth import evaluate_against_poses, pair_truth
    from visslam.io.trajectory_files import read_pose_file

    res = _external_pair(tmp_path, scale)
    # on what the files hold (9 decimals), as evo sees them
    res = type(res)(**{**res.__dict__, "world_T_imu": load_tum_poses(tmp_path / "est.tum")})
    truth = pair_truth(read_pose_file(tmp_path / "gt.tum"), res.timestamps_s, max_dt_s=0.01)
    assert truth.n_pairs == 165 and truth.n_left_out == 35
    ev = evaluate_against_poses(res, truth, alignment=align)
    ours = ev.ate if align == "none" else ev.ate_aligned
    PR = evo_metrics.PoseRelation
    assert ours.position_rmse_m == pytest.approx(_evo_external(tmp_path, main_ape.ape, PR.translation_part, align),
                                                 rel=1e-6)
    assert ours.rotation_rmse_deg == pytest.approx(
        _evo_external(tmp_path, main_ape.ape, PR.rotation_angle_deg, align), rel=1e-6)


@pytest.mark.parametrize("delta", [1, 7])
def test_external_truth_rpe_matches_evo_rpe(tmp_path, delta):
    from visslam.eval.external_truth import evaluate_against_poses, pair_truth
    from visslam.io.trajectory_files import read_pose_file

    res = _external_pair(tmp_path)
    res = type(res)(**{**res.__dict__, "world_T_imu": load_tum_poses(tmp_path / "est.tum")})
    truth = pair_truth(read_pose_file(tmp_path / "gt.tum"), res.timestamps_s, max_dt_s=0.01)
    ev = evaluate_against_poses(res, truth, alignment="none", segments_m=(), frame_deltas=(delta,))
    (ours,) = ev.rpe
    PR = evo_metrics.PoseRelation
    kw = dict(delta=delta, delta_unit=evo_metrics.Unit.frames, all_pairs=True)
    assert ours.translation_rmse_m == pytest.approx(
        _evo_external(tmp_path, main_rpe.rpe, PR.translation_part, "none", **kw), rel=1e-6)
    assert ours.rotation_rmse_deg == pytest.approx(
        _evo_external(tmp_path, main_rpe.rpe, PR.rotation_angle_deg, "none", **kw), rel=1e-6)


def load_tum_poses(path):
    from visslam.io.results import load_tum

    return load_tum(path)[1]
