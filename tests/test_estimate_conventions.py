"""Pose-covariance conventions of other filters (visslam.core.perturbation): the Jacobian maps
each error exactly (or to first order) onto the harness's ``xi = log(mu^-1 T_true)``, and the
converted covariance reproduces sampled errors; an unconverted one does not."""

from __future__ import annotations

import numpy as np
import pytest

from visslam.core import se3
from visslam.core.perturbation import CONVENTIONS, covariance_to_right, retract, to_right_jacobian
from visslam.io.estimate import CovarianceConvention, Estimate

EXACT = ("right", "left", "right-wv", "left-wv")
FIRST_ORDER = ("position-world-rotation-body", "openvins")


def mean_pose(rng: np.random.Generator) -> np.ndarray:
    """A pose far from the origin and turned, so that Ad(mu^-1) and R' differ much from I."""
    return se3.exp(np.r_[rng.uniform(-60, 60, 3), rng.normal(size=3)])


def covariance(rng: np.random.Generator, sigma_v: float = 0.05, sigma_w: float = 0.01) -> np.ndarray:
    """A correlated, anisotropic 6x6 covariance in the convention's own order (first half
    position-like, second half rotation-like, swapped for the [w; v] orders by the caller)."""
    L = np.tril(rng.normal(size=(6, 6)), -1) * 0.3 + np.diag(rng.uniform(0.5, 2.0, 6))
    D = np.diag([0.2 * sigma_v, sigma_v, 4 * sigma_v, sigma_w, 2 * sigma_w, 0.5 * sigma_w])
    return D @ L @ L.T @ D


def own_order(convention: str, P: np.ndarray) -> np.ndarray:
    """``P`` (position half first) reordered to the convention's own order."""
    if convention in ("right-wv", "left-wv", "openvins"):
        idx = [3, 4, 5, 0, 1, 2]
        return P[np.ix_(idx, idx)]
    return P


def harness_error(mu: np.ndarray, T_true: np.ndarray) -> np.ndarray:
    return se3.log(se3.inverse(mu) @ T_true)


@pytest.mark.parametrize("convention", EXACT)
def test_exact_conventions_are_linear_maps_even_for_large_errors(convention):
    """xi = A e for errors of 0.5 rad and several metres: no first-order approximation."""
    rng = np.random.default_rng(1)
    mu = mean_pose(rng)
    scale = np.r_[[2.0] * 3, [0.5] * 3]  # m, rad
    e = rng.normal(size=(50, 6)) * (scale[[3, 4, 5, 0, 1, 2]] if "wv" in convention else scale)
    xi = harness_error(mu, retract(convention, mu, e))
    A = to_right_jacobian(convention, mu)
    np.testing.assert_allclose(xi, e @ A.T, atol=1e-9)


@pytest.mark.parametrize("convention", FIRST_ORDER)
def test_position_in_world_conventions_are_first_order_with_exact_rotation(convention):
    """The rotation part of xi is exactly dth; the position part's residual is second order
    (it shrinks 100x when the error shrinks 10x)."""
    rng = np.random.default_rng(2)
    mu = mean_pose(rng)
    A = to_right_jacobian(convention, mu)
    e = rng.normal(size=(50, 6))
    residual = []
    for scale in (1e-2, 1e-3):
        xi = harness_error(mu, retract(convention, mu, scale * e))
        d = xi - scale * e @ A.T
        np.testing.assert_allclose(d[:, 3:], 0.0, atol=1e-12)
        residual.append(np.abs(d).max())
    assert 50 < residual[0] / residual[1] < 200


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_converted_covariance_reproduces_sampled_errors(convention):
    """Draw e ~ N(0, P) in the convention, map every sample to the true pose by the convention's
    definition, read the harness's xi: its covariance is the converted one (whitened ~ I;
    Wishart spread sqrt(2/n) = 0.016 at n = 8000, the bound 0.08 is 5 of them)."""
    rng = np.random.default_rng(3)
    mu = mean_pose(rng)
    P = own_order(convention, covariance(rng))
    e = rng.multivariate_normal(np.zeros(6), P, size=8000)
    xi = harness_error(mu, retract(convention, mu, e))
    P_right = covariance_to_right(convention, mu, P)
    white = np.linalg.solve(np.linalg.cholesky(P_right), xi.T)
    assert np.abs(np.cov(white) - np.eye(6)).max() < 0.08


@pytest.mark.parametrize("convention", [c for c in CONVENTIONS if c != "right"])
def test_companion_unconverted_covariance_fails_the_sampling_check(convention):
    """Reading the convention's covariance as if it were the harness's (no conversion) fails
    the same check by far: the check can tell the conventions apart."""
    rng = np.random.default_rng(3)
    mu = mean_pose(rng)
    P = own_order(convention, covariance(rng))
    e = rng.multivariate_normal(np.zeros(6), P, size=8000)
    xi = harness_error(mu, retract(convention, mu, e))
    white = np.linalg.solve(np.linalg.cholesky(P), xi.T)
    assert np.abs(np.cov(white) - np.eye(6)).max() > 0.5


def test_small_covariance_law_is_the_exact_linear_map():
    """With P tiny, the sampled covariance of xi matches A P A' (not just the whitened test):
    relative error within the sampling spread, for every convention."""
    rng = np.random.default_rng(4)
    mu = mean_pose(rng)
    for convention in CONVENTIONS:
        P = own_order(convention, covariance(rng, 1e-4, 1e-5))
        e = rng.multivariate_normal(np.zeros(6), P, size=6000)
        xi = harness_error(mu, retract(convention, mu, e))
        expected = covariance_to_right(convention, mu, P)
        d = np.sqrt(np.diag(expected))
        corr_err = (np.cov(xi.T) - expected) / np.outer(d, d)
        assert np.abs(corr_err).max() < 0.08, convention  # spread ~ 1/sqrt(6000) = 0.013


def jpl_rotation(q: np.ndarray) -> np.ndarray:
    """JPL quaternion [qx, qy, qz, qw] -> R (Trawny & Roumeliotis 2005, eq. 62), as OpenVINS'
    quat_2_Rot: (2 q4^2 - 1) I - 2 q4 hat(q) + 2 q q'."""
    v, q4 = q[:3], q[3]
    return (2 * q4**2 - 1) * np.eye(3) - 2 * q4 * se3.so3.hat(v) + 2 * np.outer(v, v)


def jpl_multiply(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """JPL product q (x) p = L(q) p (Trawny eq. 9) as OpenVINS' quat_multiply computes it:
    L = [[q4 I - hat(q), q], [-q', q4]] (its doc comment shows + hat(q); its code, and
    Trawny, have -), so that R(q (x) p) = R(q) R(p)."""
    L = np.zeros((4, 4))
    L[:3, :3] = q[3] * np.eye(3) - se3.so3.hat(q[:3])
    L[:3, 3] = q[:3]
    L[3, :3] = -q[:3]
    L[3, 3] = q[3]
    return L @ p


def test_openvins_convention_is_openvins_update():
    """OpenVINS' PoseJPL update of dx = [dth; dp] (q <- normalize([dth/2; 1]) (x) q, JPL, on
    q_GtoI; p_IinG <- p + dp), coded here from Trawny's equations, gives the pose that the
    ``openvins`` convention's definition gives (to third order in dth: JPL's [dth/2, 1] is not
    exactly exp); the opposite rotation sign would be off by 2 |dth|."""
    rng = np.random.default_rng(5)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    R_GtoI = jpl_rotation(q)
    mu = np.eye(4)
    mu[:3, :3] = R_GtoI.T  # world_R_imu = R_ItoG
    mu[:3, 3] = rng.normal(size=3) * 10
    assert abs(np.linalg.det(R_GtoI) - 1) < 1e-12
    p = rng.normal(size=4)
    p /= np.linalg.norm(p)  # the product law the oracle relies on
    np.testing.assert_allclose(jpl_rotation(jpl_multiply(p, q)), jpl_rotation(p) @ R_GtoI, atol=1e-12)
    dx = np.r_[rng.normal(size=3) * 1e-4, rng.normal(size=3)]
    dq = np.r_[0.5 * dx[:3], 1.0]
    q_new = jpl_multiply(dq / np.linalg.norm(dq), q)
    T_openvins = np.eye(4)
    T_openvins[:3, :3] = jpl_rotation(q_new).T
    T_openvins[:3, 3] = mu[:3, 3] + dx[3:]
    T_ours = retract("openvins", mu, dx)
    assert np.abs(T_ours - T_openvins).max() < 1e-10
    T_wrong = retract("openvins", mu, np.r_[-dx[:3], dx[3:]])
    assert np.abs(T_wrong - T_openvins).max() > 1e-4


def test_estimate_to_right_converts_every_pose_and_keeps_the_rest():
    rng = np.random.default_rng(6)
    N = 4
    T = np.stack([mean_pose(rng) for _ in range(N)])
    P = np.stack([covariance(rng) for _ in range(N)])
    est = Estimate(np.arange(N) * 0.1, np.moveaxis(T, 0, -1), np.moveaxis(P, 0, -1), CovarianceConvention.LEFT,
                   nis=np.ones(3))
    r = est.to_right()
    assert r.covariance_convention is CovarianceConvention.RIGHT
    for k in range(N):
        A = se3.adjoint(se3.inverse(T[k]))
        np.testing.assert_allclose(r.pose_covariances[k], A @ P[k] @ A.T, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(r.world_T_imu, est.world_T_imu)
    np.testing.assert_array_equal(r.nis, est.nis)
    assert est.in_harness_convention().covariance_convention is CovarianceConvention.RIGHT
    same = Estimate(est.time_stamps, est.world_T_imu, est.pose_covariance)
    assert same.to_right().pose_covariance is same.pose_covariance
