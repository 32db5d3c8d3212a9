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
