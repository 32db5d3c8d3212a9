"""Filter variants (ekf, fej, inekf) behind one interface: covariance conversion to the
harness's convention, prediction, noiseless recovery, and the options that choose them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.core import se3
from visslam.errors import ConfigError
from visslam.filter.config import FilterConfig, load_config
from visslam.filter.noise import from_dataset
from visslam.filter.run import initial_pose, run_filter
from visslam.filter.slam import SlamFilter
from visslam.filter.variants import VARIANTS, get_variant

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "loop_small.toml"
# the variants with landmarks in their state, filter[:chart] (msckf has none: tests/test_msckf.py)
NAMES = tuple(v for v in VARIANTS if v != "msckf") + ("ekf:inverse_depth", "fej:inverse_depth", "inekf:inverse_depth")


def config(dataset, name: str, **kw) -> FilterConfig:
    variant, _, chart = name.partition(":")
    return FilterConfig(noise=from_dataset(dataset), variant=variant, landmark_chart=chart or "cartesian", **kw)


@pytest.fixture(scope="module")
def noisy():
    return generate(override(load_scenario(SCENARIO), trajectory__n_frames=80), seed=5)


@pytest.fixture(scope="module")
def noiseless():
    sc = override(load_scenario(SCENARIO), trajectory__n_frames=120, camera__noise_sigma_px=0.0,
                  camera__outlier_fraction=0.0, imu__noise_sigma_v=[0.0] * 3, imu__noise_sigma_w=[0.0] * 3)
    return generate(sc, seed=7)


def filter_after(dataset, name: str, n_frames: int) -> SlamFilter:
    flt = SlamFilter(dataset, config(dataset, name), initial_pose(dataset))
    for k in range(n_frames):
        flt.step(k)
    return flt


def harness_errors(variant, state, dx):
    """The harness's errors of the state that ``dx`` (the variant's own error) describes."""
    true = variant.correct(state, dx, state.P)
    xi = se3.log(se3.inverse(state.world_T_imu) @ true.world_T_imu)  # xi = log(mu^-1 T_true)
    return xi, variant.landmark_points(true) - variant.landmark_points(state)


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_converted_covariance_reproduces_sampled_errors(noisy, name):
    """Sample the variant's own error from its P, map each sample to a true state with the
    variant's retraction, and measure the errors the harness would see: their covariance is
    the one the variant reports (first order: the samples are scaled to stay in the linear
    regime, and the covariances compared at the same scale)."""
    flt = filter_after(noisy, name, 40)
    var, s = flt.variant, flt.state
    assert s.n_active > 5
    scale = 1e-2  # errors 100x smaller than the filter's: second-order terms 1e-4 relative
    rng = np.random.default_rng(0)
    L = np.linalg.cholesky(s.P + 1e-18 * np.eye(s.P.shape[0]))
    n_samples = 4000
    xi = np.empty((n_samples, 6))
    e = np.empty((n_samples, s.n_active, 3))
    for i in range(n_samples):
        xi[i], e[i] = harness_errors(var, s, scale * (L @ rng.normal(size=L.shape[0])))
    P_pose = var.pose_covariance(s) * scale**2
    P_lm = var.landmark_covariances(s) * scale**2
    # whitened sample covariance of the pose error ~ I: Wishart spread ~ sqrt(2/n) = 0.022
    Lp = np.linalg.cholesky(P_pose)
    white = np.linalg.solve(Lp, xi.T)
    assert np.abs(np.cov(white) - np.eye(6)).max() < 0.12
    for j in range(0, s.n_active, max(1, s.n_active // 6)):
        Lm = np.linalg.cholesky(P_lm[j])
        wj = np.linalg.solve(Lm, e[:, j].T)
        assert np.abs(np.cov(wj) - np.eye(3)).max() < 0.12, j


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in NAMES if "inverse_depth" in n])
def test_chart_covariance_reproduces_sampled_chart_errors(noisy, name):
    """The covariance of ``theta(m_true) - theta`` (the harness's 'lm (chart)' NEES), by the same
    sampling: the variant's own error through its retraction, read back in the chart."""
    flt = filter_after(noisy, name, 40)
    var, s = flt.variant, flt.state
    rng = np.random.default_rng(1)
    L = np.linalg.cholesky(s.P + 1e-18 * np.eye(s.P.shape[0]))
    e = np.array([var.chart.coordinates(var.landmark_points(var.correct(s, 1e-2 * (L @ rng.normal(size=L.shape[0])),
                                                                      s.P)), s.anchors) - s.m_world
                  for _ in range(3000)])
    C = var.landmark_chart_covariances(s) * 1e-4
    for j in range(0, s.n_active, max(1, s.n_active // 6)):
        w = np.linalg.solve(np.linalg.cholesky(C[j]), e[:, j].T)
        assert np.abs(np.cov(w) - np.eye(3)).max() < 0.15, j


@pytest.mark.slow
def test_companion_conversion_check_catches_an_unconverted_invariant_covariance(noisy):
    """Reporting the invariant filter's raw pose block (no adjoint) fails the same check."""
    flt = filter_after(noisy, "inekf", 40)
    var, s = flt.variant, flt.state
    rng = np.random.default_rng(0)
    L = np.linalg.cholesky(s.P + 1e-18 * np.eye(s.P.shape[0]))
    xi = np.array([harness_errors(var, s, 1e-2 * (L @ rng.normal(size=L.shape[0])))[0] for _ in range(2000)])
    white = np.linalg.solve(np.linalg.cholesky(s.P[:6, :6] * 1e-4), xi.T)
    assert np.abs(np.cov(white) - np.eye(6)).max() > 0.5


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_prediction_applies_the_transition_it_reports(noisy, name):
    """With W = 0, P <- Phi P Phi' with Phi = blockdiag(pose_transition, I); W adds G W G'
    (G = [I; 0] in the body chart, the pose columns of Ad(X) for the invariant filter)."""
    flt = filter_after(noisy, name, 30)
    var, s = flt.variant, flt.state
    u, tau = noisy.twists_imu[30], float(noisy.tau_s[30])
    n = s.P.shape[0]
    Phi = np.eye(n)
    Phi[:6, :6] = var.pose_transition(s, u, tau)
    P0 = var.predict(s, u, tau, np.zeros((6, 6))).P
    assert np.allclose(P0, Phi @ s.P @ Phi.T, rtol=1e-12, atol=1e-15)
    W = np.diag([1e-2, 2e-2, 3e-2, 1e-4, 2e-4, 3e-4])
    after = var.predict(s, u, tau, W)
    if name == "inekf":
        from visslam.core import sek3

        G = sek3.adjoint_pose_columns(after.world_T_imu, after.m_world)
    elif name.startswith("inekf:"):  # the pose columns of Ad, and each landmark moved against them
        G = np.zeros((n, 6))
        G[:6] = se3.adjoint(after.world_T_imu)
        G[6:] = -(var.chart.motion_jacobian(s.m_world, s.anchors) @ G[:6]).reshape(-1, 6)
    else:
        G = np.zeros((n, 6))
        G[:6] = np.eye(6)
    assert np.allclose(after.P - P0, G @ W @ G.T, rtol=1e-10, atol=1e-14)
    assert np.allclose(after.world_T_imu, s.world_T_imu @ se3.exp(tau * u))  # mu exp(tau u^) for every variant


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_noiseless_slam_recovers_the_truth(noiseless, name):
    gt = noiseless.ground_truth
    r = run_filter(noiseless, "slam", config(noiseless, name))
    assert np.abs(r.positions_xyz - gt.world_T_imu[:, :3, 3]).max() < 1e-6
    ok = r.landmark_initialized
    assert ok.sum() > 0.9 * noiseless.n_landmarks
    assert np.linalg.norm(r.m_world[ok] - gt.m_world[ok], axis=1).max() < 1e-6
    assert r.n_rejected.sum() == 0 and r.info["filter"] == name.split(":")[0]


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_every_variant_keeps_a_positive_definite_covariance_and_counts(noisy, name):
    flt = SlamFilter(noisy, config(noisy, name), initial_pose(noisy))
    for k in range(noisy.n_frames):
        flt.step(k)
        P = flt.state.P
        assert np.array_equal(P, P.T)
        assert np.linalg.eigvalsh(flt.pose_covariance()).min() > 0
        if k % 20 == 0:
            assert np.linalg.eigvalsh(P).min() > -1e-12 * np.abs(P).max()
    c = flt.counts
    assert np.array_equal(c.n_updates + c.n_rejected + c.n_skipped + c.n_initialized,
                          noisy.observations.per_frame_counts())


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_joseph_and_symmetric_forms_agree(noisy, name):
    a = run_filter(noisy, "slam", config(noisy, name))
    b = run_filter(noisy, "slam", config(noisy, name, covariance_update="joseph"))
    assert np.abs(a.world_T_imu - b.world_T_imu).max() < 1e-8
    assert np.abs(a.pose_covariance - b.pose_covariance).max() < 1e-9 * np.abs(a.pose_covariance).max()


@pytest.mark.slow
def test_variants_differ_on_noisy_data(noisy):
    """The three are different filters (the comparison above is not vacuous)."""
    poses = {n: run_filter(noisy, "slam", config(noisy, n)).world_T_imu for n in NAMES}
    for a in NAMES:
        for b in NAMES:
            assert a == b or np.abs(poses[a] - poses[b]).max() > 1e-4, (a, b)


def test_variant_from_config_file_and_bad_names(tmp_path):
    p = tmp_path / "f.toml"
    p.write_text('[filter]\nvariant = "inekf"\ncovariance_update = "joseph"\n')
    cfg = load_config(p, FilterConfig())
    assert cfg.variant == "inekf" and cfg.covariance_update == "joseph"
    p.write_text('[filter]\nvariant = "ukf"\n')
    with pytest.raises(ConfigError, match=r"f\.toml.*variant.*ukf"):
        load_config(p, FilterConfig())
    with pytest.raises(ConfigError, match="covariance_update"):
        FilterConfig(covariance_update="short")
    with pytest.raises(ConfigError, match="filter variant must be one of"):
        get_variant("ukf")
