"""The single covariance algebra (kalman_update) against a dense textbook update, with noise per
observation; the Gate and RobustWeights components; the state Layout's blocks."""

from __future__ import annotations

import numpy as np
import pytest

from visslam.filter.gate import ChiSquareGate, RobustWeights, mahalanobis
from visslam.filter.layout import Layout
from visslam.filter.measurement import MeasurementPrediction
from visslam.filter.update import gated_update, innovation_covariance, kalman_update


def random_problem(seed: int, n_landmarks: int = 5, n_obs: int = 3, n_clones: int = 0):
    rng = np.random.default_rng(seed)
    layout = Layout(n_landmarks, n_clones)
    n = layout.size
    X = rng.normal(size=(n, n))
    P = X @ X.T / n + 0.1 * np.eye(n)
    slots = rng.choice(n_landmarks, n_obs, replace=False)
    shared = slice(0, layout.clones.stop)  # pose and clones: contiguous
    k = shared.stop
    pred = MeasurementPrediction(z_hat=np.zeros((n_obs, 3)), H_shared=rng.normal(size=(n_obs, 3, k)), shared=shared,
                                 H_own=rng.normal(size=(n_obs, 3, 3)), own_cols=layout.landmark_columns(slots),
                                 R=rng.uniform(0.5, 3.0, size=(n_obs, 3)))
    r = rng.normal(size=(n_obs, 3))
    return P, pred, r


def dense(P, pred):
    """The dense H (3L, n) of a block prediction."""
    L, n = pred.n_obs, P.shape[0]
    H = np.zeros((3 * L, n))
    for i in range(L):
        H[3 * i:3 * i + 3, pred.shared] = pred.H_shared[i]
        H[3 * i:3 * i + 3, pred.own_cols[i]] = pred.H_own[i]
    return H


def textbook(P, pred, r):
    H = dense(P, pred)
    R = np.diag(pred.R.ravel())
    S = H @ P @ H.T + R  # S = H P H' + R
    K = P @ H.T @ np.linalg.inv(S)  # K = P H' S^-1
    return K @ r.ravel(), P - K @ S @ K.T


@pytest.mark.parametrize("form", ["symmetric", "joseph"])
@pytest.mark.parametrize("n_clones", [0, 2])
@pytest.mark.parametrize("seed", range(3))
def test_kalman_update_with_noise_per_observation_equals_the_dense_textbook_update(seed, form, n_clones):
    P, pred, r = random_problem(seed, n_clones=n_clones)
    dx, P_new = kalman_update(P, pred, r, form)
    dx_ref, P_ref = textbook(P, pred, r)
    assert np.allclose(dx, dx_ref, rtol=1e-10, atol=1e-12)
    assert np.allclose(P_new, P_ref, rtol=1e-10, atol=1e-12)


def test_companion_per_observation_noise_is_used_not_a_shared_one():
    """Swapping two observations' noise changes the update: R per observation reaches S."""
    P, pred, r = random_problem(7)
    swapped = pred.with_noise(pred.R[[1, 0, 2]])
    dx, _ = kalman_update(P, pred, r)
    dx_s, _ = kalman_update(P, swapped, r)
    assert np.abs(dx - dx_s).max() > 1e-6


class Halves(RobustWeights):
    def weights(self, nis, dof):
        return np.full(nis.shape, 0.5)


def test_robust_weights_scale_the_noise_of_the_accepted_observations():
    P, pred, r = random_problem(3)
    gate = ChiSquareGate(np.inf)
    dx_w, P_w, out_w = gated_update(P, pred, r, np.zeros(pred.n_obs), gate, robust=Halves())
    dx_2, P_2, out_2 = gated_update(P, pred.with_noise(2.0 * pred.R), r, np.zeros(pred.n_obs), gate)
    dx_1, _, out_1 = gated_update(P, pred, r, np.zeros(pred.n_obs), gate)
    assert np.allclose(dx_w, dx_2, rtol=1e-12) and np.allclose(P_w, P_2, rtol=1e-12)
    assert np.abs(dx_w - dx_1).max() > 1e-6  # the companion: the weights did something
    assert np.array_equal(out_w.nis, out_1.nis)  # the NIS is the gate's, at the nominal noise
    assert not np.allclose(out_2.nis, out_1.nis)


def test_chi_square_gate_rejects_above_its_quantile_and_non_finite_nis():
    gate = ChiSquareGate.from_probability(0.999, dof=4)
    assert gate.threshold == pytest.approx(18.4668, abs=1e-3)  # chi2.ppf(0.999, 4)
    assert list(gate.accept(np.array([0.0, 18.4, 18.5, np.inf, np.nan]))) == [True, True, False, False, False]
    assert ChiSquareGate.from_probability(1.0).threshold == np.inf


def test_gated_update_with_a_rejecting_gate_changes_nothing():
    P, pred, r = random_problem(4)
    dx, P_new, out = gated_update(P, pred, r, np.zeros(pred.n_obs), ChiSquareGate(0.0))
    assert dx is None and P_new is P and not out.accepted.any()
    inn = innovation_covariance(P, pred)
    assert np.allclose(out.nis, mahalanobis(r, inn.blocks()))


def test_layout_blocks_tile_the_state():
    lay = Layout(n_landmarks=4, n_clones=3)
    assert (lay.pose.slice, lay.clones.slice, lay.landmarks.slice, lay.size) == \
        (slice(0, 6), slice(6, 24), slice(24, 36), 36)
    assert lay.landmark_columns(np.array([2])).tolist() == [[30, 31, 32]]
    kept, cols = lay.keep_landmarks(np.array([3, 0]))
    assert kept == Layout(2, 3) and cols.tolist() == list(range(24)) + [33, 34, 35, 24, 25, 26]
    assert Layout.filling(6 + 3 * 5) == Layout(5)
    with pytest.raises(ValueError):
        Layout.filling(10)


def test_a_state_with_clones_keeps_them_between_the_pose_and_its_landmarks():
    from visslam.filter.state import JointState

    n = Layout(3, 2).size
    P = np.diag(np.arange(1.0, n + 1))
    s = JointState(np.eye(4), np.arange(3), np.zeros((3, 3)), P, clones=np.stack([np.eye(4)] * 2))
    assert s.layout == Layout(3, 2) and s.landmark_blocks()[0].diagonal().tolist() == [19.0, 20.0, 21.0]
    kept = s.keep(np.array([False, True, True]))
    assert kept.layout == Layout(2, 2) and kept.P.diagonal().tolist() == list(range(1, 19)) + list(range(22, 28))
