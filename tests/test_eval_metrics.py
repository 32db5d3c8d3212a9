"""ATE/RPE/map-error metrics against direct formulas and known transforms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from visslam.core import se3
from visslam.errors import ConfigError
from visslam.eval import metrics


def _trajectory(rng: np.random.Generator, n: int = 60) -> np.ndarray:
    """A random smooth-ish trajectory: accumulated small twists."""
    T = [np.eye(4)]
    for _ in range(n - 1):
        T.append(T[-1] @ se3.exp(np.r_[rng.normal(1.0, 0.2, 1), rng.normal(0, 0.1, 2), rng.normal(0, 0.05, 3)]))
    return np.array(T)


def test_ate_of_known_offset():
    gt = _trajectory(np.random.default_rng(1))
    est = gt.copy()
    est[:, :3, 3] += np.array([0.3, -0.4, 0.0])  # 0.5 m everywhere
    err = metrics.ate(est, gt)
    assert err.position_rmse_m == pytest.approx(0.5, abs=1e-12)
    assert err.rotation_rmse_deg == pytest.approx(0.0, abs=1e-9)
    # a pure translation is removed by any alignment
    assert metrics.ate(est, gt, "se3").position_rmse_m == pytest.approx(0.0, abs=1e-9)
    assert metrics.ate(est, gt, "posyaw").position_rmse_m == pytest.approx(0.0, abs=1e-9)


def test_ate_rotation_matches_direct_formula():
    rng = np.random.default_rng(2)
    gt = _trajectory(rng)
    est = gt @ se3.exp(rng.normal(0, 0.05, (gt.shape[0], 6)))
    err = metrics.ate(est, gt)
    direct = [np.degrees(Rotation.from_matrix(g[:3, :3].T @ e[:3, :3]).magnitude()) for g, e in zip(gt, est)]
    np.testing.assert_allclose(err.rotation_error_deg, direct, atol=1e-9)
    assert err.rotation_rmse_deg == pytest.approx(np.sqrt(np.mean(np.square(direct))))
    np.testing.assert_allclose(err.position_error_m, np.linalg.norm(est[:, :3, 3] - gt[:, :3, 3], axis=1))


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=6, max_size=6), st.integers(0, 2**31))
def test_umeyama_recovers_known_transform(u, seed):
    gt = _trajectory(np.random.default_rng(seed), 30)
    T = se3.exp(np.array(u))
    est = np.linalg.inv(T) @ gt  # estimate in a frame displaced by T
    A = metrics.umeyama_alignment(est[:, :3, 3], gt[:, :3, 3], "se3")
    np.testing.assert_allclose(A, T, atol=1e-7)
    assert metrics.ate(est, gt, "se3").rotation_rmse_deg == pytest.approx(0.0, abs=1e-6)


@settings(max_examples=25, deadline=None)
@given(st.floats(-np.pi + 1e-3, np.pi - 1e-3), st.lists(st.floats(-5, 5), min_size=3, max_size=3),
       st.integers(0, 2**31))
def test_posyaw_recovers_yaw_and_translation(yaw, t, seed):
    gt = _trajectory(np.random.default_rng(seed), 30)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", yaw).as_matrix()
    T[:3, 3] = t
    est = np.linalg.inv(T) @ gt
    np.testing.assert_allclose(metrics.umeyama_alignment(est[:, :3, 3], gt[:, :3, 3], "posyaw"), T, atol=1e-7)


def test_posyaw_cannot_remove_roll():
    gt = _trajectory(np.random.default_rng(3))
    T = se3.exp(np.array([0, 0, 0, 0.2, 0, 0]))  # roll: unobservable to posyaw
    est = T @ gt
    assert metrics.ate(est, gt, "posyaw").rotation_rmse_deg > 5.0
    assert metrics.ate(est, gt, "se3").rotation_rmse_deg < 1e-6


def test_rpe_frame_delta_matches_direct_formula():
    rng = np.random.default_rng(4)
    gt = _trajectory(rng)
    est = gt @ se3.exp(rng.normal(0, 0.02, (gt.shape[0], 6)))
    (r,) = metrics.rpe(est, gt, segments_m=(), frame_deltas=(3,))
    i = np.arange(gt.shape[0] - 3)
    E = [np.linalg.inv(np.linalg.inv(gt[a]) @ gt[a + 3]) @ (np.linalg.inv(est[a]) @ est[a + 3]) for a in i]
    t = np.array([np.linalg.norm(e[:3, 3]) for e in E])
    assert r.n_pairs == i.size
    assert r.translation_rmse_m == pytest.approx(np.sqrt(np.mean(t**2)))


def test_rpe_is_zero_under_global_transform_and_pairs_reach_the_distance():
    gt = _trajectory(np.random.default_rng(5), 80)
    est = se3.exp(np.array([5, -2, 1, 0.3, -0.2, 1.0])) @ gt
    for r in metrics.rpe(est, gt, segments_m=(10.0, 20.0), frame_deltas=(1,)):
        assert r.n_pairs > 0
        assert r.translation_rmse_m < 1e-9 and r.rotation_rmse_deg < 1e-6
    s = metrics.path_length_m(gt)
    i, j = metrics.distance_pairs(gt, 10.0)
    assert np.all(s[j] - s[i] >= 10.0) and np.all(s[j - 1] - s[i] < 10.0)


def test_rpe_segment_longer_than_path_is_empty():
    gt = _trajectory(np.random.default_rng(6), 10)
    (r,) = metrics.rpe(gt, gt, segments_m=(1e6,), frame_deltas=())
    assert r.n_pairs == 0 and np.isnan(r.translation_rmse_m)


def test_map_error_ignores_uninitialized():
    true = np.arange(12.0).reshape(4, 3)
    est = true + np.array([[1, 0, 0], [0, 2, 0], [0, 0, 0], [np.nan] * 3])
    init = np.array([True, True, False, False])
    e = metrics.map_error(est, true, init)
    assert e.n_mapped == 2
    np.testing.assert_allclose(e.error_m[:2], [1, 2])
    assert np.isnan(e.error_m[2:]).all()
    assert e.rmse_m == pytest.approx(np.sqrt(2.5))


def test_bad_inputs_raise_config_error():
    with pytest.raises(ConfigError, match="alignment"):
        metrics.ate(np.tile(np.eye(4), (3, 1, 1)), np.tile(np.eye(4), (3, 1, 1)), "sim3")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="poses"):
        metrics.ate(np.eye(4), np.eye(4))


def test_align_trajectory_applies_the_ate_alignment():
    rng = np.random.default_rng(7)
    gt = _trajectory(rng)
    est = se3.exp(np.array([2.0, -1.0, 0.5, 0.1, 0.0, 0.4])) @ gt @ se3.exp(rng.normal(0, 0.01, (gt.shape[0], 6)))
    before = est.copy()
    aligned = metrics.align_trajectory(est, gt, "se3")
    np.testing.assert_array_equal(est, before)  # a new array; the input is untouched
    np.testing.assert_allclose(aligned, metrics.ate(est, gt, "se3").align_T @ est)
    assert np.sqrt(np.mean(np.sum((aligned[:, :3, 3] - gt[:, :3, 3]) ** 2, axis=1))) < 0.1
