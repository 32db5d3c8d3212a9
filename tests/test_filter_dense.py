"""The marginalizing joint EKF equals a dense EKF that never marginalizes; its covariance
stays symmetric positive definite; its state holds exactly the active landmarks."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.core import se3, stereo
from visslam.filter.config import FilterConfig
from tests.dense_reference import run_dense_reference
from visslam.filter.initialize import augment
from visslam.filter.noise import from_dataset
from visslam.filter.run import initial_pose, run_filter
from visslam.filter.slam import SlamFilter, last_observed_frame
from tests.dense_reference import joint_update
from visslam.io.dataset import Observations

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "loop_small.toml"


@pytest.fixture(scope="module")
def small():
    # short, with outliers so the gate acts too; track dropouts end tracks early
    sc = override(load_scenario(SCENARIO), trajectory__n_frames=60, camera__outlier_fraction=0.05)
    return generate(sc, seed=3)


@pytest.mark.slow
def test_marginalizing_filter_equals_dense_reference(small):
    # the dense reference is the standard EKF, which keeps a landmark whatever its gate says
    # (and initializes every landmark at its first observation: landmark_init immediate)
    cfg = FilterConfig(noise=from_dataset(small), variant="ekf", landmark_chart="cartesian", track_policy="keep",
                       landmark_init="immediate")
    r = run_filter(small, "slam", cfg)
    T, C, _, _ = run_dense_reference(small, cfg, initial_pose(small))
    assert r.n_rejected.sum() > 0  # the gate was exercised, identically in both
    assert np.abs(T - r.world_T_imu).max() < 1e-8
    assert np.abs(C - r.pose_covariance).max() < 1e-8 * max(1.0, np.abs(C).max())


@pytest.mark.slow
def test_companion_dense_comparison_detects_a_different_filter(small):
    """The comparison is sensitive: a filter with a slightly different V does not match."""
    cfg = FilterConfig(noise=from_dataset(small), variant="ekf", landmark_chart="cartesian")
    noise = cfg.noise.with_overrides({"sigma_pixel": 1.01 * np.asarray(cfg.noise.sigma_pixel)}, "test")
    r = run_filter(small, "slam", FilterConfig(noise=noise, variant="ekf", landmark_chart="cartesian"))
    T, _, _, _ = run_dense_reference(small, cfg, initial_pose(small))
    assert np.abs(T - r.world_T_imu).max() > 1e-6


@pytest.mark.slow
def test_covariance_symmetric_pd_and_state_is_the_active_set(small):
    flt = SlamFilter(small, FilterConfig(noise=from_dataset(small), track_policy="keep"), initial_pose(small))
    obs = small.observations
    first = np.full(small.n_landmarks, -1)
    first[obs.landmark[::-1]] = obs.frame[::-1]  # first observed frame
    last = last_observed_frame(small)
    max_active = 0
    for k in range(small.n_frames):
        flt.step(k)
        P = flt.state.P
        assert np.array_equal(P, P.T)
        assert np.linalg.eigvalsh(P).min() > 0
        expected = np.flatnonzero(flt.initialized & (first <= k) & (last >= k))
        assert np.array_equal(np.sort(flt.state.ids), expected)  # ended tracks marginalized
        max_active = max(max_active, flt.state.n_active)
    assert max_active < 0.5 * small.n_landmarks  # cost per frame depends on the active set, not M


@pytest.mark.slow
def test_unobserved_landmark_columns_cost_nothing(small):
    """Ten times more landmark columns that are never observed: identical run, same state sizes."""
    o = small.observations
    wide = replace(small, observations=Observations.from_arrays(o.frame, o.landmark, o.z_px, o.n_frames,
                                                                10 * o.n_landmarks))
    cfg = FilterConfig(noise=from_dataset(small))
    a, b = SlamFilter(small, cfg, initial_pose(small)), SlamFilter(wide, cfg, initial_pose(small))
    for k in range(small.n_frames):
        a.step(k)
        b.step(k)
        assert a.state.P.shape == b.state.P.shape
    assert np.array_equal(a.state.world_T_imu, b.state.world_T_imu)


def test_augmentation_is_the_linearized_joint_covariance():
    """augment(P) == J blockdiag(P, V) J' with J = [[I, 0], [G_pose (on the pose), G_z]]."""
    rng = np.random.default_rng(0)
    n, L = 6 + 3 * 4, 3
    X = rng.normal(size=(n, n))
    P = X @ X.T + np.eye(n)
    G_pose, G_z = rng.normal(size=(L, 3, 6)), rng.normal(size=(L, 3, 4))
    var = np.array([1.0, 2.0, 3.0, 4.0])
    J = np.zeros((n + 3 * L, n + 4 * L))
    J[:n, :n] = np.eye(n)
    for i in range(L):
        J[n + 3 * i:n + 3 * i + 3, :6] = G_pose[i]
        J[n + 3 * i:n + 3 * i + 3, n + 4 * i:n + 4 * i + 4] = G_z[i]
    big = np.zeros((n + 4 * L, n + 4 * L))
    big[:n, :n] = P
    big[n:, n:] = np.diag(np.tile(var, L))
    assert np.allclose(augment(P, G_pose, G_z, var), J @ big @ J.T, rtol=1e-12, atol=1e-10)


@pytest.mark.slow
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_lm=st.integers(1, 6))
def test_joint_update_equals_textbook_four_row_update_on_noisy_rows_of_unequal_variance(seed, n_lm):
    """The fused 3-row batched update equals K = P H' S^-1 with all 4 rows and the Joseph form,
    for noisy observations whose vL and vR disagree and have unequal variances (with vL = vR or
    equal variances the weights of the row fusion could be swapped unnoticed)."""
    rng = np.random.default_rng(seed)
    cam = generate(override(load_scenario(SCENARIO), trajectory__n_frames=2), seed=0).camera
    mu = se3.exp(rng.normal(scale=[1, 1, 0.2, 0.05, 0.05, 0.3]))
    q = np.column_stack([rng.uniform(-8, 8, n_lm), rng.uniform(-3, 3, n_lm), rng.uniform(5, 40, n_lm), np.ones(n_lm)])
    m = (mu @ cam.imu_T_cam @ q.T).T[:, :3]  # points in front of the camera
    n = 6 + 3 * n_lm
    X = rng.normal(size=(n, n)) * 0.1
    P = X @ X.T + 0.01 * np.eye(n)
    var = rng.uniform([0.5, 0.05, 0.5, 1.0], [2.0, 0.3, 2.0, 3.0])  # var(vL) < var(vR) / 3
    slots = rng.permutation(n_lm)
    z = stereo.observe(cam, mu, m[slots] + rng.normal(scale=0.1, size=(n_lm, 3)))
    z += rng.normal(size=(n_lm, 4)) * np.sqrt(var)  # pixel noise on every channel
    z[:, 3] = z[:, 1] + rng.choice([-1.0, 1.0], n_lm) * rng.uniform(0.5, 3.0, n_lm)  # rows 0.5-3 px apart
    mu_new, m_new, P_new, out = joint_update(cam, mu, m, P, slots, z, var, np.inf)

    z_hat, Hp, Hl = stereo.observation_jacobians(cam, mu, m[slots])
    H = np.zeros((4 * n_lm, n))
    for i, s in enumerate(slots):
        H[4 * i:4 * i + 4, :6] = Hp[i]
        H[4 * i:4 * i + 4, 6 + 3 * s:9 + 3 * s] = Hl[i]
    R = np.diag(np.tile(var, n_lm))
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    A = np.eye(n) - K @ H
    dx = K @ (z - z_hat).ravel()
    r = (z - z_hat).ravel()
    assert np.allclose(P_new, A @ P @ A.T + K @ R @ K.T, atol=1e-9)
    assert np.allclose(mu_new, mu @ se3.exp(dx[:6]), atol=1e-9)
    assert np.allclose(m_new, m + dx[6:].reshape(-1, 3), atol=1e-9)
    blocks = [S[4 * i:4 * i + 4, 4 * i:4 * i + 4] for i in range(n_lm)]
    expected_nis = [r[4 * i:4 * i + 4] @ np.linalg.solve(blocks[i], r[4 * i:4 * i + 4]) for i in range(n_lm)]
    assert np.allclose(out.nis, expected_nis, rtol=1e-8)


@pytest.mark.slow
def test_default_filter_equals_its_dense_reference(small):
    """The default filter (invariant pose error, inverse-depth landmarks, marginalizing, fused
    rows, symmetric covariance form) against the same filter written densely over every
    landmark with 4-row updates in Joseph form. The references keep one landmark per column, so
    the track policy is ``keep`` here (its ``split`` bookkeeping: tests/test_track_policy.py) and
    every landmark enters at its first observation (``landmark_init`` immediate; the default
    two-view drops a landmark whose first update is rejected: tests/test_robust_observations.py)."""
    from tests.dense_reference import run_dense_invariant_reference

    cfg = FilterConfig(noise=from_dataset(small), track_policy="keep", landmark_init="immediate")
    assert (cfg.variant, cfg.landmark_chart) == ("inekf", "inverse_depth")
    r = run_filter(small, "slam", cfg)
    T, C, theta = run_dense_invariant_reference(small, cfg, initial_pose(small))
    assert r.n_rejected.sum() > 0
    assert np.abs(T - r.world_T_imu).max() < 1e-8
    assert np.abs(C - r.pose_covariance).max() < 1e-8 * max(1.0, np.abs(C).max())
    ok = r.landmark_initialized  # each landmark as of its last observation, as the filter keeps it
    assert np.abs(theta[ok] - r.landmark_chart_coordinates[ok]).max() < 1e-8


@pytest.mark.slow
def test_companion_dense_invariant_comparison_detects_a_different_filter(small):
    from tests.dense_reference import run_dense_invariant_reference

    cfg = FilterConfig(noise=from_dataset(small))
    noise = cfg.noise.with_overrides({"sigma_pixel": 1.01 * np.asarray(cfg.noise.sigma_pixel)}, "test")
    r = run_filter(small, "slam", FilterConfig(noise=noise))
    T, _, _ = run_dense_invariant_reference(small, cfg, initial_pose(small))
    assert np.abs(T - r.world_T_imu).max() > 1e-6
