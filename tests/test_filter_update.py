"""EKF update components, deterministically: the gate on the full 4-dof NIS, the covariance
forms under round-off, and the mapping update against the information form."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from scipy.stats import chi2

from visslam.core import se3, stereo
from visslam.core.stereo import StereoCamera
from visslam.filter.measurement import fuse_rows
from tests.dense_reference import joint_update
from visslam.filter.update import landmark_update

GATE = float(chi2.ppf(0.999, 4))  # the default gate (gate_probability 0.999)
EPS = np.finfo(np.float64).eps


def rig() -> StereoCamera:
    """K and b of the real 03.npz; optical z along IMU +x, x along -y, y along -z."""
    K = np.array([[552.554261, 0.0, 682.049453], [0.0, 552.554261, 238.769549], [0.0, 0.0, 1.0]])
    imu_T_cam = np.eye(4)
    imu_T_cam[:3, :3] = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
    return StereoCamera(K, 0.6, imu_T_cam)


def landmarks_in_front(rng: np.random.Generator, camera: StereoCamera, mu: np.ndarray, n: int) -> np.ndarray:
    """(n, 3) world points 5-40 m in front of the left camera of pose ``mu``."""
    q = np.column_stack([rng.uniform(-8, 8, n), rng.uniform(-3, 3, n), rng.uniform(5, 40, n), np.ones(n)])
    return (mu @ camera.imu_T_cam @ q.T).T[:, :3]


def random_pose(rng: np.random.Generator) -> np.ndarray:
    return se3.exp(rng.normal(scale=[1, 1, 0.2, 0.05, 0.05, 0.3]))


def spd(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    X = rng.normal(size=(n, n))
    return scale**2 * (X @ X.T / n + np.eye(n))


# --- the gate sees the whole 4-dof NIS, row difference included -----------------------------

VAR_ROWS = np.array([1.0, 0.09, 1.0, 2.25])  # pixel sigma [1, 0.3, 1, 1.5]: var(vL) != var(vR)


def rows_apart(z_hat: np.ndarray, d: float, var: np.ndarray) -> np.ndarray:
    """``z_hat`` with ``vL - vR = d`` and the precision-weighted mean of vL, vR left unchanged:
    the fused 3-row innovation is exactly zero, so ``(vL - vR)^2 / (var_vL + var_vR)`` is the
    whole NIS."""
    z = np.array(z_hat, dtype=np.float64)
    z[1] += d * var[1] / (var[1] + var[3])
    z[3] -= d * var[3] / (var[1] + var[3])
    return z


def textbook_nis(camera, mu, m, P_pose_landmark, z, var) -> float:
    """``r' S^-1 r`` with all 4 rows: ``S = H P H' + V``, H over ``[pose; landmark]``."""
    z_hat, Hp, Hl = stereo.observation_jacobians(camera, mu, m[None])
    H = np.hstack([Hp[0], Hl[0]])
    S = H @ P_pose_landmark @ H.T + np.diag(var)
    r = z - z_hat[0]
    return float(r @ np.linalg.solve(S, r))


@pytest.fixture()
def two_landmarks():
    """A pose with two landmarks in its joint state; the first one's rows disagree by 1.5x the
    gate's quantile alone, the second one's by half of it."""
    rng = np.random.default_rng(0)
    cam, mu = rig(), random_pose(rng)
    m = landmarks_in_front(rng, cam, mu, 2)
    P = spd(rng, 12, 0.1)
    z_hat = stereo.observe(cam, mu, m)
    d_reject = np.sqrt(1.5 * GATE * (VAR_ROWS[1] + VAR_ROWS[3]))
    d_accept = np.sqrt(0.5 * GATE * (VAR_ROWS[1] + VAR_ROWS[3]))
    z = np.stack([rows_apart(z_hat[0], d_reject, VAR_ROWS), rows_apart(z_hat[1], d_accept, VAR_ROWS)])
    return cam, mu, m, P, z


def test_joint_update_gate_rejects_an_observation_whose_row_difference_alone_exceeds_the_quantile(
        two_landmarks):
    cam, mu, m, P, z = two_landmarks
    assert np.allclose(fuse_rows(z, VAR_ROWS)[0], stereo.observe(cam, mu, m)[:, :3])  # fused part: exact
    mu_new, m_new, P_new, out = joint_update(cam, mu, m, P, np.arange(2), z, VAR_ROWS, GATE)
    np.testing.assert_array_equal(out.accepted, [False, True])
    np.testing.assert_allclose(out.nis, [1.5 * GATE, 0.5 * GATE], rtol=1e-9)
    for i in range(2):  # the 4-dof NIS of the textbook 4-row update
        block = np.ix_(np.r_[0:6, 6 + 3 * i:9 + 3 * i], np.r_[0:6, 6 + 3 * i:9 + 3 * i])
        assert out.nis[i] == pytest.approx(textbook_nis(cam, mu, m[i], P[block], z[i], VAR_ROWS), rel=1e-8)
    # the state is updated by the accepted observation alone
    mu_1, m_1, P_1, _ = joint_update(cam, mu, m, P, np.array([1]), z[1:], VAR_ROWS, GATE)
    np.testing.assert_allclose(mu_new, mu_1, atol=1e-12)
    np.testing.assert_allclose(m_new, m_1, atol=1e-12)
    np.testing.assert_allclose(P_new, P_1, atol=1e-12)
    assert not np.allclose(P_new, P)


def test_mapping_update_gate_rejects_an_observation_whose_row_difference_alone_exceeds_the_quantile(
        two_landmarks):
    cam, mu, m, P, z = two_landmarks
    Sigma = np.stack([P[6:9, 6:9], P[9:12, 9:12]])
    m_new, Sigma_new, out = landmark_update(cam, mu, m, Sigma, z, VAR_ROWS, GATE)
    np.testing.assert_array_equal(out.accepted, [False, True])
    np.testing.assert_allclose(out.nis, [1.5 * GATE, 0.5 * GATE], rtol=1e-9)
    np.testing.assert_array_equal(m_new[0], m[0])
    np.testing.assert_array_equal(Sigma_new[0], Sigma[0])
    assert np.trace(Sigma_new[1]) < np.trace(Sigma[1])


# --- covariance forms under round-off: a vague prior meets very precise pixels ------------------

ROUND_OFF_SEEDS = range(20)
PRIOR_SIGMA = 100.0  # vague: m and rad
PIXEL_SIGMA = 1e-4  # px, all four channels
N_LANDMARKS, PER_UPDATE = 6, 2  # three updates, each of two landmarks not seen before


def joseph_update(camera, mu, m_world, P, slots, z, pixel_variance):
    """The production joint update in its Joseph covariance form, ungated.

    The one place that selects the form under test (the default is the cheaper symmetric form).
    """
    return joint_update(camera, mu, m_world, P, slots, z, pixel_variance, np.inf, covariance_form="joseph")


def symmetric_update(camera, mu, m_world, P, slots, z, pixel_variance):
    """The production joint update in its default symmetric form ``P - (L^-1 C')'(L^-1 C')``."""
    return joint_update(camera, mu, m_world, P, slots, z, pixel_variance, np.inf, covariance_form="symmetric")


def short_form_update(camera, mu, m_world, P, slots, z, pixel_variance):
    """The same fused 3-row update with the short form ``P <- (I - K H) P`` (the companion)."""
    z_hat, Hp, Hl = stereo.observation_jacobians(camera, mu, m_world[slots])
    z3, var3, _ = fuse_rows(z, pixel_variance)
    n, L = P.shape[0], slots.size
    H = np.zeros((3 * L, n))
    for i, s in enumerate(slots):
        H[3 * i:3 * i + 3, :6] = Hp[i, :3]
        H[3 * i:3 * i + 3, 6 + 3 * s:9 + 3 * s] = Hl[i, :3]
    S = H @ P @ H.T + np.diag(np.tile(var3, L))
    K = scipy.linalg.cho_solve(scipy.linalg.cho_factor(S), H @ P).T  # K = P H' S^-1
    dx = K @ (z3 - z_hat[:, :3]).ravel()
    P_new = (np.eye(n) - K @ H) @ P
    return mu @ se3.exp(dx[:6]), m_world + dx[6:].reshape(-1, 3), 0.5 * (P_new + P_new.T)


def round_off_sequence(update, seed: int) -> list[float]:
    """``lambda_min / lambda_max`` of the covariance after each of the updates of one seed.

    The prior is vague (std ``PRIOR_SIGMA`` on pose and landmarks, correlated), the pixels very
    precise; each update observes landmarks not observed before, so each adds information in
    new directions and the covariance spans about 15 orders of magnitude at the end.
    """
    rng = np.random.default_rng(seed)
    cam, mu_true = rig(), random_pose(rng)
    m_true = landmarks_in_front(rng, cam, mu_true, N_LANDMARKS)
    mu, m, P = mu_true, m_true, spd(rng, 6 + 3 * N_LANDMARKS, PRIOR_SIGMA)
    var = np.full(4, PIXEL_SIGMA**2)
    ratios = []
    for slots in np.split(rng.permutation(N_LANDMARKS), N_LANDMARKS // PER_UPDATE):
        z = stereo.observe(cam, mu_true, m_true[slots]) + rng.normal(scale=PIXEL_SIGMA, size=(slots.size, 4))
        trace_before = np.trace(P)
        out = update(cam, mu, m, P, slots, z, var)
        mu, m, P = out[:3]
        if len(out) == 4:
            assert out[3].accepted.all()  # an update that was skipped would prove nothing
        assert np.array_equal(P, P.T)
        w = np.linalg.eigvalsh(P)
        ratios.append(float(w[0] / w[-1]))
        assert np.trace(P) < trace_before  # the update did act
    return ratios


def round_off_bound(n: int) -> float:
    """PSD to round-off: ``lambda_min >= -10 n eps lambda_max`` (eigenvalues of a symmetric n x n
    matrix are only known to about ``n eps |P|``)."""
    return -10 * n * EPS


@pytest.mark.slow
def test_joseph_form_stays_positive_semidefinite_to_round_off_under_a_vague_prior_and_precise_pixels():
    bound = round_off_bound(6 + 3 * N_LANDMARKS)
    worst = {seed: min(round_off_sequence(joseph_update, seed)) for seed in ROUND_OFF_SEEDS}
    violations = {seed: f"{r:.1e}" for seed, r in worst.items() if r < bound}
    assert not violations, f"lambda_min / lambda_max below {bound:.1e} (seed: ratio) {violations}"


@pytest.mark.slow
@pytest.mark.parametrize("update", [short_form_update, symmetric_update], ids=["short", "symmetric"])
def test_companion_the_short_form_loses_positive_semidefiniteness_on_the_same_updates(update):
    """The short form, and the default symmetric form ``P - (L^-1 C')'(L^-1 C')`` (which
    subtracts like it; measured: median ratio -7e-11, worst -1.4e-9, 19 of 20 seeds below
    the bound), lose positive semi-definiteness here: for covariances spanning ~15 orders of
    magnitude, ``--covariance-update joseph`` is the robust choice."""
    bound = round_off_bound(6 + 3 * N_LANDMARKS)
    worst = np.array([min(round_off_sequence(update, seed)) for seed in ROUND_OFF_SEEDS])
    assert np.mean(worst < bound) > 0.5  # most seeds, not a lucky one
    assert np.median(worst) < 100 * bound  # and by orders of magnitude, not at the edge


# --- mapping: the landmark update against the information form -----------------------------

def test_mapping_update_equals_the_information_form():
    """``Sigma+ = (Sigma^-1 + H' V^-1 H)^-1`` and ``m+ = m + Sigma+ H' V^-1 r``: the textbook
    posterior of one linearized update, which the Joseph form's ``K V K'`` term is needed for."""
    rng = np.random.default_rng(1)
    cam, mu = rig(), random_pose(rng)
    L = 8
    m = landmarks_in_front(rng, cam, mu, L)
    Sigma = np.stack([spd(rng, 3, 0.3) for _ in range(L)])
    var = np.array([1.0, 0.09, 1.0, 2.25])
    z = stereo.observe(cam, mu, m + rng.normal(scale=0.2, size=(L, 3)))
    z += rng.normal(size=(L, 4)) * np.sqrt(var)
    m_new, Sigma_new, out = landmark_update(cam, mu, m, Sigma, z, var, np.inf)
    assert out.accepted.all()
    z_hat, _, H = stereo.observation_jacobians(cam, mu, m)
    V_inv = np.diag(1.0 / var)
    for i in range(L):
        info = np.linalg.inv(Sigma[i]) + H[i].T @ V_inv @ H[i]
        posterior = np.linalg.inv(info)
        np.testing.assert_allclose(Sigma_new[i], posterior, rtol=1e-8, atol=1e-12 * np.abs(posterior).max())
        np.testing.assert_allclose(m_new[i], m[i] + posterior @ H[i].T @ V_inv @ (z[i] - z_hat[i]), rtol=1e-9)


def test_mapping_update_with_a_singular_innovation_covariance_rejects_instead_of_raising():
    """Noise-free rows make S = H Sigma H' + V singular (the vL and vR rows of H are equal; with
    1e-4 px pixels and a vague prior it is so to round-off): the update rejects such a landmark
    and keeps the others, it does not raise."""
    rng = np.random.default_rng(3)
    cam, mu = rig(), random_pose(rng)
    m = landmarks_in_front(rng, cam, mu, 4)
    Sigma = np.stack([1e4 * np.eye(3)] * 4)
    var = np.array([1e-8, 0.0, 1e-8, 0.0])  # vL and vR exact: rows 2 and 4 of S are equal
    z = stereo.observe(cam, mu, m)
    m_new, Sigma_new, out = landmark_update(cam, mu, m, Sigma, z, var, np.inf)
    assert np.all(np.isfinite(m_new)) and np.all(np.isfinite(Sigma_new))
    assert not out.accepted.all() and np.array_equal(m_new[~out.accepted], m[~out.accepted])
