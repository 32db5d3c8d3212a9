"""The MSCKF (``msckf``): clone helpers, its feature maths, a noiseless run, the window options.

Observability is in tests/test_filter_observability.py, Monte Carlo consistency in
tests/test_consistency_variants.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from visslam.core import se3
from visslam.errors import ConfigError
from visslam.filter.config import FilterConfig, load_config
from visslam.filter.layout import POSE, Layout
from visslam.filter.msckf import features
from visslam.filter.state import JointState
from visslam.filter.variants import get_variant
from visslam.filter.variants.ekf import StandardEKF
from visslam.filter.variants.invariant_pose import InvariantPoseEKF
from tests.test_filter_observability import simulate_window

ROOT = Path(__file__).resolve().parents[1]


def random_state(rng, n_landmarks: int, n_clones: int) -> JointState:
    n = Layout.of(n_landmarks, n_clones).size
    A = rng.normal(size=(n, n))
    T = se3.exp(rng.normal(0, 0.5, (n_clones + 1, 6)))
    return JointState(T[0], np.arange(n_landmarks), rng.normal(0, 5, (n_landmarks, 3)), A @ A.T + n * np.eye(n),
                      clones=T[1:])


# --- clone helpers (layout and state) --------------------------------------------------------
@pytest.mark.parametrize("n_landmarks,n_clones", [(0, 0), (0, 3), (2, 0), (3, 2)])
def test_clone_insert_is_the_augmentation_with_the_pose_error(n_landmarks, n_clones):
    """The new clone's error is the pose error: ``P' = J P J'`` with ``J`` the identity plus the
    pose rows at the end of the clone block, landmarks after it."""
    rng = np.random.default_rng(n_landmarks * 10 + n_clones)
    s = random_state(rng, n_landmarks, n_clones)
    s2 = s.add_clone()
    L = s.layout
    n = L.size
    J = np.zeros((n + 6, n))
    J[:L.clones.stop, :L.clones.stop] = np.eye(L.clones.stop)
    J[L.clones.stop:L.clones.stop + 6, POSE] = np.eye(6)
    J[L.clones.stop + 6:, L.landmarks.slice] = np.eye(L.landmarks.size)
    assert np.array_equal(s2.P, J @ s.P @ J.T)
    assert s2.layout == Layout.of(n_landmarks, n_clones + 1)
    assert np.array_equal(s2.clones[-1], s.world_T_imu)
    assert np.linalg.matrix_rank(s2.P) == n  # exactly one copy of the pose error: rank unchanged


def test_clone_drop_is_marginalization_and_undoes_insert():
    rng = np.random.default_rng(1)
    s = random_state(rng, 2, 4)
    assert np.array_equal(s.add_clone().keep_clones(np.arange(5) < 4).P, s.P)  # insert then drop the newest
    kept = s.drop_oldest_clones(2)
    L = s.layout
    cols = np.r_[0:6, L.clones.columns(np.array([2, 3])).ravel(), L.landmarks.start:L.size]
    assert np.array_equal(kept.P, s.P[np.ix_(cols, cols)])  # marginal of a Gaussian: its rows and columns
    assert np.array_equal(kept.clones, s.clones[2:]) and kept.layout == Layout.of(2, 2)
    assert s.drop_oldest_clones(4) is s and s.keep_clones(np.ones(4, bool)) is s
    assert np.array_equal(kept.m_world, s.m_world)  # landmarks untouched


def test_landmark_operations_keep_the_clones():
    rng = np.random.default_rng(2)
    s = random_state(rng, 3, 2)
    k = s.keep(np.array([True, False, True]))
    assert np.array_equal(k.clones, s.clones) and k.layout == Layout.of(2, 2)
    cols = np.r_[0:6 + 12, 18:21, 24:27]
    assert np.array_equal(k.P, s.P[np.ix_(cols, cols)])


def test_prediction_moves_the_pose_clone_cross_covariance_with_F():
    """Clones are static: ``P_cc`` unchanged, ``P_pc <- F P_pc`` (right-perturbation chart)."""
    rng = np.random.default_rng(3)
    s = random_state(rng, 2, 3)
    u, tau, W = np.array([3.0, 0.2, 0.1, 0.05, 0.1, 0.2]), 0.1, 1e-3 * np.eye(6)
    p = StandardEKF().predict(s, u, tau, W)
    F, C = se3.transition(u, tau), s.layout.clones.slice
    assert np.array_equal(p.P[C, C], s.P[C, C])
    assert np.allclose(p.P[POSE, C], F @ s.P[POSE, C])
    assert np.allclose(p.P[POSE, POSE], F @ s.P[POSE, POSE] @ F.T + W)
    assert np.array_equal(p.clones, s.clones)


def test_msckf_prediction_is_the_invariant_one():
    """Right-invariant errors: ``F = I``, noise ``Ad(mu') W Ad(mu')'`` on the pose block only."""
    rng = np.random.default_rng(4)
    s = random_state(rng, 0, 3)
    u, tau, W = np.array([3.0, 0.2, 0.1, 0.05, 0.1, 0.2]), 0.1, np.diag([1e-3] * 3 + [1e-5] * 3)
    p = get_variant("msckf").predict(s, u, tau, W)
    A = se3.adjoint(s.world_T_imu @ se3.exp(tau * u))
    D = p.P - s.P
    assert np.allclose(D[POSE, POSE], A @ W @ A.T) and np.count_nonzero(D[6:]) == 0 == np.count_nonzero(D[:, 6:])


def test_invariant_pose_noise_jacobian_leaves_the_clones_alone():
    """The twist noise does not move past poses: the clone rows of G are zero (they were never set)."""
    rng = np.random.default_rng(5)
    var = InvariantPoseEKF("inverse_depth")
    s = random_state(rng, 0, 3)
    s = JointState(s.world_T_imu, s.ids, s.m_world, s.P, {"anchors": np.zeros((0, 4, 4))}, clones=s.clones)
    G = var.noise_jacobian(s.world_T_imu, s)
    assert np.array_equal(G[s.layout.clones.slice], np.zeros((18, 6))) and np.allclose(G[POSE], se3.adjoint(s.world_T_imu))


# --- feature maths -----------------------------------------------------------------------------
def feature_window(seed: int, sigma_px: float = 0.0, n_frames: int = 6, n_landmarks: int = 5):
    cam, T, m_true, z, _, _, _ = simulate_window(seed, n_frames, n_landmarks, max(sigma_px, 1e-300), 0.1)
    Tf = np.broadcast_to(np.stack(T), (n_landmarks, n_frames, 4, 4))
    return cam, Tf, m_true, np.swapaxes(z, 0, 1)


def test_triangulation_recovers_noiseless_points():
    cam, T, m_true, z = feature_window(0)
    mask = np.ones(z.shape[:2], bool)
    m, cost, valid = features.triangulate_track(cam, T, z, mask, np.ones(4), 1.0)
    assert valid.all() and np.abs(m - m_true).max() < 1e-9 and cost.max() < 1e-12


def test_triangulation_ignores_padding():
    """Observations beyond a track's length (mask False) have weight 0, whatever their values."""
    rng = np.random.default_rng(6)
    cam, T, m_true, z = feature_window(1, sigma_px=1.0)
    mask = np.ones(z.shape[:2], bool)
    mask[:, 4:] = False
    zp = z.copy()
    zp[:, 4:] += rng.normal(0, 50, zp[:, 4:].shape)
    a = features.triangulate_track(cam, T, z, mask, np.ones(4), 1.0)
    b = features.triangulate_track(cam, T, zp, mask, np.ones(4), 1.0)
    c = features.triangulate_track(cam, T[:, :4], z[:, :4], mask[:, :4], np.ones(4), 1.0)
    assert np.allclose(a[0], b[0], atol=1e-12, rtol=0) and np.allclose(a[0], c[0], atol=1e-12, rtol=0)


def projected(seed: int, n_pad: int = 0):
    cam, T, m_true, z = feature_window(seed, sigma_px=1.0)
    mask = np.ones(z.shape[:2], bool)
    if n_pad:
        mask[:, -n_pad:] = False
    m, _, _ = features.triangulate_track(cam, T, z, mask, np.ones(4), 1.0)
    r, H_x, H_f, _ = features.feature_jacobians(cam, T, m, z, mask, np.ones(4))
    H_x = features.clone_jacobian(H_x, np.broadcast_to(np.arange(z.shape[1]), z.shape[:2]), z.shape[1])
    return r, H_x, H_f, features.project_out(H_f, H_x, r), mask


def test_projection_is_orthogonal_to_the_feature_jacobian():
    r, H_x, H_f, (H_o, r_o), _ = projected(2)
    scale = np.linalg.norm(H_f) * np.linalg.norm(H_x)
    assert np.abs(np.swapaxes(H_f, 1, 2) @ H_o).max() < 1e-12 * scale
    assert np.abs(np.einsum("fmi,fm->fi", H_f, r_o)).max() < 1e-12 * np.linalg.norm(H_f) * np.linalg.norm(r)
    assert np.linalg.matrix_rank(H_o[0], tol=1e-9 * np.linalg.norm(H_o[0])) == H_o.shape[1] - 3  # 3n - 3 rows


def test_projection_annihilates_a_common_motion_of_every_clone():
    """A global motion moves every clone by the same right-invariant error and the feature with
    it; projected, the rows cannot see it: the 6 unobservable directions."""
    r, H_x, H_f, (H_o, r_o), _ = projected(8)
    N = np.tile(np.eye(6), (H_x.shape[2] // 6, 1))  # the same xi for every clone
    assert np.abs(H_o @ N).max() < 1e-10 * np.abs(H_o).max()


def test_projection_carries_the_left_null_space_information_and_nis():
    """Against an independent basis of the left null space (scipy's SVD): ``Q2' H`` and
    ``Q2' r`` give the same information ``H'H``, ``H'r`` and NIS as the projected rows."""
    r, H_x, H_f, (H_o, r_o), _ = projected(3)
    P = np.diag(np.linspace(0.1, 2.0, H_x.shape[2]))
    for f in range(H_f.shape[0]):
        Q2 = scipy.linalg.null_space(H_f[f].T)  # (m, m - 3), Q2' H_f = 0
        A, b = Q2.T @ H_x[f], Q2.T @ r[f]
        assert np.allclose(H_o[f].T @ H_o[f], A.T @ A, rtol=1e-10, atol=1e-10 * np.abs(A.T @ A).max())
        assert np.allclose(H_o[f].T @ r_o[f], A.T @ b, rtol=1e-10, atol=1e-10 * np.abs(A.T @ b).max())
        nis_ref = b @ np.linalg.solve(A @ P @ A.T + np.eye(A.shape[0]), b)
        nis = r_o[f] @ np.linalg.solve(H_o[f] @ P @ H_o[f].T + np.eye(H_o.shape[1]), r_o[f])
        assert np.isclose(nis, nis_ref, rtol=1e-9)


def test_padding_rows_stay_zero_through_the_projection():
    _, _, _, (H_o, r_o), mask = projected(4, n_pad=2)
    pad = ~np.repeat(mask, 3, axis=1)
    assert np.count_nonzero(H_o[pad]) == 0 and np.count_nonzero(r_o[pad]) == 0


@pytest.mark.parametrize("n_pad", [0, 2])
def test_gate_covariance_matches_the_dense_product(n_pad):
    """:func:`features.projected_covariance` (rows of ``P`` per observation, no projected rows
    formed) against ``(Pi H) P (Pi H)' + I`` over a window of more clones than the track, in
    shuffled order, with a dense ``P``."""
    rng = np.random.default_rng(6)
    cam, T, m_true, z = feature_window(5, sigma_px=1.0)
    F, N = z.shape[:2]
    C = N + 3
    mask = np.ones((F, N), bool)
    if n_pad:
        mask[:, -n_pad:] = False
    pos = np.stack([rng.permutation(C)[:N] for _ in range(F)])
    m, _, _ = features.triangulate_track(cam, T, z, mask, np.ones(4), 1.0)
    r, H_x, H_f, _ = features.feature_jacobians(cam, T, m, z, mask, np.ones(4))
    H = features.clone_jacobian(H_x, pos, C)
    H_o, _ = features.project_out(H_f, H, r)
    A = rng.normal(size=(6 * C, 6 * C))
    P = A @ A.T / C + np.eye(6 * C)
    Q1 = features.column_space(H_f)
    S = features.projected_covariance(H_x, H, Q1, P, pos)
    S_dense = H_o @ P @ np.swapaxes(H_o, 1, 2) + np.eye(3 * N)
    scale = np.abs(S_dense).max()
    assert np.allclose(S, S_dense, rtol=0, atol=1e-11 * scale)
    broken = features.projected_covariance(H_x, H, Q1, P, pos[:, ::-1])  # the rows of the wrong clones
    assert not np.allclose(broken, S_dense, rtol=0, atol=1e-3 * scale)


def test_feature_jacobians_match_finite_differences():
    """``H_x`` (right-invariant clone error ``T = exp(xi^) T_hat``) and ``H_f`` by central differences."""
    cam, T, m_true, z = feature_window(5, n_landmarks=1)
    mask = np.ones(z.shape[:2], bool)
    V = np.array([1.0, 0.3, 1.0, 0.3])
    r0, H_x, H_f, _ = features.feature_jacobians(cam, T, m_true, z, mask, V)
    h = 1e-6
    for i in range(6):
        d = np.zeros(6)
        d[i] = h
        Tp, Tm = T.copy(), T.copy()
        Tp[0, 2], Tm[0, 2] = se3.exp(d) @ T[0, 2], se3.exp(-d) @ T[0, 2]  # perturb clone 2
        num = -(features.feature_jacobians(cam, Tp, m_true, z, mask, V)[0]
                - features.feature_jacobians(cam, Tm, m_true, z, mask, V)[0]) / (2 * h)  # r = z - h
        assert np.allclose(num[0, 6:9], H_x[0, 6:9, i], rtol=1e-5, atol=1e-5 * np.abs(H_x).max())
    for i in range(3):
        d = np.zeros(3)
        d[i] = h
        num = -(features.feature_jacobians(cam, T, m_true + d, z, mask, V)[0]
                - features.feature_jacobians(cam, T, m_true - d, z, mask, V)[0]) / (2 * h)
        assert np.allclose(num[0], H_f[0, :, i], rtol=1e-5, atol=1e-5 * np.abs(H_f).max())


def test_compression_keeps_the_information():
    rng = np.random.default_rng(7)
    H, r = rng.normal(size=(40, 12)), rng.normal(size=40)
    T, b = features.compress(H, r)
    assert T.shape == (12, 12) and np.allclose(T.T @ T, H.T @ H) and np.allclose(T.T @ b, H.T @ r)
    Hd = H.copy()
    Hd[:, 3] = 0.0  # rank deficient (an unobserved clone): still the same information
    T, b = features.compress(Hd, r)
    assert np.allclose(T.T @ T, Hd.T @ Hd) and np.allclose(T.T @ b, Hd.T @ r)
    assert features.compress(H[:5], r[:5])[0] is not None and features.compress(H[:5], r[:5])[0].shape == (5, 12)


# --- runs and options --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def noiseless():
    from simgen.generate import generate
    from simgen.scenario import load_scenario, override

    sc = override(load_scenario(ROOT / "scenarios" / "loop_small.toml"), trajectory__n_frames=100,
                  camera__noise_sigma_px=0.0, camera__outlier_fraction=0.0, imu__noise_sigma_v=[0.0] * 3,
                  imu__noise_sigma_w=[0.0] * 3)
    return generate(sc, seed=7)


@pytest.mark.slow
def test_noiseless_run_tracks_the_truth(noiseless):
    """Noiseless data, a filter assuming noise (with no process noise every clone is an exact copy
    of the pose, the clone block's covariance singular, and the update refuses it)."""
    from visslam.filter.noise import NoiseConfig
    from visslam.filter.run import run_filter

    gt = noiseless.ground_truth
    noise = NoiseConfig(sigma_linear_velocity=0.1, sigma_angular_velocity=0.01, sigma_pixel=0.5)
    r = run_filter(noiseless, "slam", FilterConfig(noise=noise, variant="msckf"))
    assert np.linalg.norm(r.positions_xyz - gt.world_T_imu[:, :3, 3], axis=1).max() < 1e-6
    assert np.linalg.norm(r.world_T_imu[:, :3, :3] - gt.world_T_imu[:, :3, :3], axis=(1, 2)).max() < 1e-8
    assert r.n_updates.sum() > 0.5 * noiseless.observations.per_frame_counts().sum() and r.n_rejected.sum() == 0
    assert not r.landmark_initialized.any()  # no map: reported as such, like predict mode
    total = r.n_updates + r.n_rejected + r.n_skipped
    assert np.all(total <= noiseless.observations.per_frame_counts().cumsum())  # each observation used once


def test_window_options_are_checked(tmp_path):
    for bad in (1, 101, 2.5, True, "10"):
        with pytest.raises(ConfigError, match="msckf_window"):
            FilterConfig(msckf_window=bad)
        with pytest.raises(ConfigError, match="msckf_min_track"):
            FilterConfig(msckf_min_track=bad)
    with pytest.raises(ConfigError, match="msckf_min_track must be at most msckf_window"):
        FilterConfig(msckf_window=4, msckf_min_track=6)  # no track could ever be used
    assert FilterConfig(msckf_window=4, msckf_min_track=5).msckf_min_track == 5
    f = tmp_path / "c.toml"
    f.write_text('[filter]\nvariant = "msckf"\nmsckf_window = 5\nmsckf_min_track = 4\n')
    cfg = load_config(f, FilterConfig())
    assert (cfg.variant, cfg.msckf_window, cfg.msckf_min_track) == ("msckf", 5, 4)
    f.write_text('[filter]\nmsckf_window = 1\n')
    with pytest.raises(ConfigError, match=r"c\.toml.*msckf_window"):
        load_config(f, FilterConfig())


def test_msckf_refuses_another_measurement_model():
    from visslam.core.stereo import observation_jacobians

    with pytest.raises(ConfigError, match="msckf"):
        get_variant("msckf", "inverse_depth", observation_jacobians)


def test_example_config_file_loads():
    cfg = load_config(ROOT / "docs" / "msckf.toml", FilterConfig())
    assert cfg.variant == "msckf"


@pytest.mark.slow
def test_results_file_records_the_window_options(tmp_path):
    """``info`` carries ``msckf_window`` and ``msckf_min_track``, through the results file, into
    ``visslam eval``'s description and a study label; a file written without them reads as before."""
    from dataclasses import replace

    from simgen.generate import generate
    from simgen.scenario import load_scenario, override
    from visslam.cli.eval import _describe
    from visslam.filter.msckf.options import label_suffix, options_info
    from visslam.filter.run import run_filter
    from visslam.io.results import load_result, save_result

    ds = generate(override(load_scenario(ROOT / "scenarios" / "loop_small.toml"), trajectory__n_frames=12), seed=2)
    r = run_filter(ds, "slam", FilterConfig(variant="msckf", msckf_window=5, msckf_min_track=4))
    back = load_result(save_result(r, tmp_path / "msckf.npz"))
    assert (back.info["msckf_window"], back.info["msckf_min_track"]) == ("5", "4")
    assert ", window 5 clones, min track 4," in _describe(back, tmp_path) and label_suffix(back.info) == "(w5,t4)"
    old = replace(r, info={k: v for k, v in r.info.items() if not k.startswith("msckf_")})
    old_back = load_result(save_result(old, tmp_path / "old.npz"))
    assert "window" not in _describe(old_back, tmp_path) and label_suffix(old_back.info) == ""
    assert options_info(FilterConfig()) == {}  # the other variants record no msckf keys


def test_cartesian_inekf_handles_clones():
    """``inekf`` with world points on a state with clones: the step's noise leaves the clone rows
    alone (pose and landmark blocks as without clones), and the correction moves each clone by its
    own right-invariant error, the pose and landmarks as without clones."""
    from visslam.filter.variants.inekf import RightInvariantEKF

    rng = np.random.default_rng(9)
    var = RightInvariantEKF()
    s = random_state(rng, 2, 3)
    keep = np.r_[0:6, 24:30]  # pose and landmark columns
    bare = JointState(s.world_T_imu, s.ids, s.m_world, s.P[np.ix_(keep, keep)])
    u, tau, W = np.array([3.0, 0.2, 0.1, 0.05, 0.1, 0.2]), 0.1, np.diag([1e-3] * 3 + [1e-5] * 3)
    p, p_bare = var.predict(s, u, tau, W), var.predict(bare, u, tau, W)
    D = p.P - s.P
    assert np.count_nonzero(D[6:24]) == 0 == np.count_nonzero(D[:, 6:24])
    assert np.allclose(p.P[np.ix_(keep, keep)], p_bare.P, rtol=0, atol=1e-12)
    dx = rng.normal(0, 0.1, s.P.shape[0])
    c, c_bare = var.correct(p, dx, p.P), var.correct(p_bare, dx[keep], p_bare.P)
    assert np.allclose(c.world_T_imu, c_bare.world_T_imu) and np.allclose(c.m_world, c_bare.m_world)
    assert np.allclose(c.clones, se3.exp(dx[6:24].reshape(3, 6)) @ s.clones)
