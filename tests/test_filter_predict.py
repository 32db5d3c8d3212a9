"""EKF prediction covariances, deterministically: ``P <- F P F' + W`` with the textbook
``F = expm(-tau ad(u))``, for dead reckoning (predict mode) and for the joint SLAM state."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.linalg

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.core import se3
from visslam.filter.config import FilterConfig
from visslam.filter.noise import NoiseConfig
from visslam.filter.predict import predict_covariances, predict_joint_covariance
from visslam.filter.run import run_filter

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "loop_small.toml"

NOISE = NoiseConfig(sigma_linear_velocity=[0.1, 0.2, 0.05], sigma_angular_velocity=[0.01, 0.02, 0.005])


def textbook_transition(u: np.ndarray, tau: float) -> np.ndarray:
    """(6, 6) ``F = expm(-tau ad(u))`` by the matrix exponential (not the closed form under test)."""
    return scipy.linalg.expm(-tau * se3.curlyhat(u))


def twists(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(n, 6) twists of a car-like motion and (n,) irregular steps around 0.1 s."""
    u = np.column_stack([rng.uniform(3, 8, n), rng.normal(0, 0.2, (n, 2)), rng.normal(0, 0.05, (n, 2)),
                         rng.normal(0, 0.3, n)])
    return u, rng.uniform(0.08, 0.12, n)


def test_dead_reckoning_covariance_from_zero_is_the_propagated_process_noise():
    """From ``P0 = 0``: ``P1 = W0`` exactly and ``Pk = sum_j (F_{k-1} .. F_{j+1}) W_j (..)'``."""
    rng = np.random.default_rng(0)
    u, tau = twists(rng, 6)
    W = np.stack([NOISE.process_noise(t) for t in tau])
    P = predict_covariances(np.zeros((6, 6)), u, tau, W)
    np.testing.assert_array_equal(P[0], np.zeros((6, 6)))
    np.testing.assert_allclose(P[1], W[0], rtol=1e-12, atol=0)
    expected = np.zeros((6, 6))
    for k in range(1, 6):
        F = textbook_transition(u[k - 1], tau[k - 1])
        expected = F @ expected @ F.T + W[k - 1]
        np.testing.assert_allclose(P[k], expected, rtol=1e-9, atol=1e-15)


def test_dead_reckoning_covariance_with_a_prior_adds_w_at_every_step():
    rng = np.random.default_rng(1)
    u, tau = twists(rng, 5)
    A = rng.normal(size=(6, 6))
    P0 = 1e-4 * (A @ A.T + np.eye(6))
    W = np.stack([NOISE.process_noise(t) for t in tau])
    P = predict_covariances(P0, u, tau, W)
    noiseless = predict_covariances(P0, u, tau, np.zeros_like(W))
    for k in range(1, 5):
        F = textbook_transition(u[k - 1], tau[k - 1])
        np.testing.assert_allclose(P[k], F @ P[k - 1] @ F.T + W[k - 1], rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(noiseless[k], F @ noiseless[k - 1] @ F.T, rtol=1e-9, atol=1e-15)
    assert np.all(np.diag(P[-1]) > np.diag(noiseless[-1]))


def test_joint_prediction_adds_w_to_the_pose_block_and_moves_only_the_pose_rows():
    """``P_pp <- F P_pp F' + W``, ``P_pl <- F P_pl``, ``P_ll`` unchanged."""
    rng = np.random.default_rng(2)
    n = 6 + 3 * 4
    A = rng.normal(size=(n, n))
    P = 1e-2 * (A @ A.T + np.eye(n))
    u, tau = twists(rng, 1)
    W = NOISE.process_noise(tau[0])
    out = predict_joint_covariance(P, u[0], tau[0], W)
    F = textbook_transition(u[0], tau[0])
    np.testing.assert_allclose(out[:6, :6], F @ P[:6, :6] @ F.T + W, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(out[:6, 6:], F @ P[:6, 6:], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(out[6:, :6], (F @ P[:6, 6:]).T, rtol=1e-9, atol=1e-15)
    np.testing.assert_array_equal(out[6:, 6:], P[6:, 6:])
    np.testing.assert_array_equal(out, out.T)


def test_predict_mode_covariance_is_the_process_noise_of_the_files_steps():
    """``visslam run --mode predict`` end to end: with an exact initial pose, the covariance of
    frame 1 is ``W(tau_0)`` and every later one follows the textbook recursion."""
    sc = override(load_scenario(SCENARIO), trajectory__n_frames=12, trajectory__timestamp_jitter_s=0.01)
    ds = generate(sc, seed=4)
    r = run_filter(ds, "predict", FilterConfig(noise=NOISE, initial_pose_sigma=0.0))
    P = r.pose_covariance
    np.testing.assert_array_equal(P[0], np.zeros((6, 6)))
    np.testing.assert_allclose(P[1], NOISE.process_noise(ds.tau_s[0]), rtol=1e-12, atol=0)
    for k in range(2, ds.n_frames):
        F = textbook_transition(ds.twists_imu[k - 1], ds.tau_s[k - 1])
        np.testing.assert_allclose(P[k], F @ P[k - 1] @ F.T + NOISE.process_noise(ds.tau_s[k - 1]),
                                   rtol=1e-9, atol=1e-15)
