"""Observability of the linearized SLAM system each filter variant actually uses.

The true system (body-frame twists, stereo points, no gravity) has a 6-dimensional
unobservable subspace: global translation and global rotation. From the transitions
``F_k`` and Jacobians ``H_k`` a variant applies over a window, the observability matrix
``O = [H_0; H_1 Phi(1,0); ...]`` (``Phi`` the product of transitions) must keep those 6
directions in its nullspace. The invariant EKF and first-estimate Jacobians keep exactly 6;
the standard EKF, linearized at estimates that move with every update, loses some of them:
the spurious information behind its optimism. No Monte Carlo needed.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from visslam.core import se3
from visslam.core.stereo import StereoCamera, observe
from visslam.filter.gate import ChiSquareGate
from visslam.filter.state import JointState
from visslam.filter.variants import get_variant

R_IMU_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # optical z = IMU x (forward)
NULL_TOL = 1e-9  # singular values below this fraction of the largest count as zero


def camera() -> StereoCamera:
    imu_T_cam = np.eye(4)
    imu_T_cam[:3, :3], imu_T_cam[:3, 3] = R_IMU_CAM, [0.1, 0.05, 0.2]
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    return StereoCamera(K, 0.5, imu_T_cam)


def simulate_window(seed: int, n_frames: int, n_landmarks: int, sigma_px: float, sigma_twist: float):
    """Truth and noisy measurements: a short drive with every landmark seen in every frame."""
    rng = np.random.default_rng(seed)
    tau = 0.1
    u_true = np.column_stack([rng.uniform(2, 6, n_frames), rng.normal(0, 0.3, (n_frames, 2)),
                              rng.normal(0, 0.05, (n_frames, 3))])
    T = [se3.exp(np.r_[0.0, 0.0, 0.0, rng.normal(0, 0.05, 3)])]
    for k in range(1, n_frames):
        T.append(T[-1] @ se3.exp(tau * u_true[k - 1]))
    # landmarks ahead of the whole window: x in [6, 25] m beyond the last position (disparity > 8 px)
    ahead = np.column_stack([rng.uniform(6, 25, n_landmarks), rng.uniform(-8, 8, n_landmarks),
                             rng.uniform(-3, 3, n_landmarks)])
    m_true = ahead @ T[0][:3, :3].T + T[0][:3, 3] + [tau * 6 * n_frames, 0, 0] @ T[0][:3, :3].T
    cam = camera()
    z = np.stack([observe(cam, Tk, m_true) for Tk in T]) + rng.normal(0, sigma_px, (n_frames, n_landmarks, 4))
    z[..., 3] = z[..., 1] + rng.normal(0, 0.1 * sigma_px, z[..., 1].shape)  # near-equal rows, as rectified
    u_meas = u_true + rng.normal(0, sigma_twist, u_true.shape) * [1, 1, 1, 0.1, 0.1, 0.1]
    W = tau**2 * np.diag([sigma_twist**2] * 3 + [(0.1 * sigma_twist) ** 2] * 3)
    return cam, T, m_true, z, u_meas, tau, W


def linearized_system(name: str, seed: int, n_frames: int, n_landmarks: int, sigma_px: float, sigma_twist: float):
    """Run the variant over the window, recording the F_k and H_k it uses.

    Returns the observability matrix O (rows of every frame after the first), the state
    after initialization at frame 0 (for the analytic nullspace) and the variant.
    """
    cam, T, m_true, z, u, tau, W = simulate_window(seed, n_frames, n_landmarks, sigma_px, sigma_twist)
    var = get_variant(*name.split(":"))  # filter:chart
    V = np.full(4, sigma_px**2)
    s = var.start(JointState.initial(T[0], 1e-12 * np.eye(6)))
    s, valid = var.initialize(cam, s, np.arange(n_landmarks), z[0], V, 1.0)
    assert valid.all()
    s0 = s
    n = s.P.shape[0]
    slots = np.arange(n_landmarks)
    Phi = np.eye(6)  # pose block of the product of transitions since frame 0
    rows = []
    for k in range(1, n_frames):
        F = var.pose_transition(s, u[k - 1], tau)
        s = var.predict(s, u[k - 1], tau, W)
        Phi = F @ Phi
        _, H_pose, H_lm = var.observation_model(cam, s, slots)
        H = np.zeros((4 * n_landmarks, n))
        for j in range(n_landmarks):
            H[4 * j:4 * j + 4, :6] = H_pose[j] @ Phi
            H[4 * j:4 * j + 4, 6 + 3 * j:9 + 3 * j] = H_lm[j]
        rows.append(H)
        s, _ = var.update(cam, s, slots, z[k], V, ChiSquareGate(np.inf), "symmetric")
    return np.vstack(rows), s0, var


def nullspace_dimension(O: np.ndarray) -> int:
    sv = np.linalg.svd(O, compute_uv=False)
    return int(O.shape[1] - np.count_nonzero(sv > NULL_TOL * sv[0]))


def analytic_nullspace(name: str, s0: JointState, var) -> np.ndarray:
    """(n, 6) global translation and rotation at frame 0 in the variant's error coordinates."""
    A = s0.n_active
    N = np.zeros((6 + 3 * A, 6))
    if name == "inekf:cartesian":  # right-invariant error: (t, 0, t) and (0, phi, 0), at any estimate
        N[:3, :3] = np.eye(3)
        N[3:6, 3:] = np.eye(3)
        N[6:, :3] = np.tile(np.eye(3), (A, 1))
        return N
    if name == "inekf:inverse_depth":  # landmark errors carried by the pose error: [I; 0]
        N[:6] = np.eye(6)
        return N
    T_lin = s0.pose_data.get("world_T_imu_lin", s0.world_T_imu)  # fej's linearization points
    m_lin = s0.landmark_data.get("m_lin", s0.m_world)
    N[:6] = se3.adjoint(se3.inverse(T_lin))  # body-frame image of world [t; phi]
    N[6:] = var.chart.motion_jacobian(m_lin, s0.anchors).reshape(-1, 6)  # how a world motion moves theta
    return N


windows = st.tuples(st.integers(0, 2**31 - 1), st.integers(4, 9), st.integers(3, 7),
                    st.floats(0.3, 2.0), st.floats(0.05, 0.5))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["inekf:cartesian", "fej:cartesian", "inekf:inverse_depth", "fej:inverse_depth"])
@settings(max_examples=25)
@given(windows)
def test_consistent_variants_keep_exactly_the_six_unobservable_directions(name, w):
    O, s0, var = linearized_system(name, *w)
    assert nullspace_dimension(O) == 6
    N = analytic_nullspace(name, s0, var)
    assert np.linalg.norm(O @ N) <= 1e-9 * np.linalg.norm(O) * np.linalg.norm(N)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ekf:cartesian", "ekf:inverse_depth"])
@settings(max_examples=25)
@given(windows)
def test_standard_ekf_gains_spurious_information(name, w):
    """The companion: the same data through the standard EKF (either chart) leaves fewer than 6."""
    O, s0, var = linearized_system(name, *w)
    assert nullspace_dimension(O) < 6
    N = analytic_nullspace(name, s0, var)
    assert np.linalg.norm(O @ N) > 1e-6 * np.linalg.norm(O) * np.linalg.norm(N)


def test_noiseless_window_leaves_every_variant_six_directions():
    """Without noise the estimates never move off the truth, so even the EKF keeps 6: the
    loss above comes from linearizing at moving estimates, not from the test's construction."""
    for name in ("ekf:cartesian", "fej:cartesian", "inekf:cartesian", "ekf:inverse_depth", "inekf:inverse_depth"):
        O, _, _ = linearized_system(name, 5, 6, 5, 1e-9, 1e-9)
        assert nullspace_dimension(O) == 6, name


def test_ekf_nullspace_dimensions_measured():
    """The figures quoted in docs/consistency.md: nullspace dimension per variant on one window."""
    names = [f"{v}:{c}" for c in ("cartesian", "inverse_depth") for v in ("ekf", "fej", "inekf")]
    dims = {name: nullspace_dimension(linearized_system(name, 11, 8, 6, 1.0, 0.2)[0]) for name in names}
    assert all(dims[n] == 6 for n in names if not n.startswith("ekf")), dims
    assert dims["ekf:cartesian"] == dims["ekf:inverse_depth"] == 0, dims  # all six gain spurious information


def msckf_linearized_system(seed: int, n_frames: int, n_landmarks: int, sigma_px: float, sigma_twist: float):
    """Run ``msckf`` over the window (its prediction, clones and updates), recording the feature
    Jacobians ``[H_x, H_f]`` it linearizes at when a track ends (landmark j's at frame
    ``2 + j mod (n_frames - 2)``, so the estimates move between them).

    Returns the observability matrix over ``[xi_0; e_1..e_L]`` (the clones' errors are
    ``Phi(c, 0) xi_0``, ``Phi`` the product of the variant's pose transitions) and the analytic
    null space at the estimates used: every clone ``xi_0``, feature j ``[I, -m_j^] xi_0``.
    """
    from types import SimpleNamespace

    from visslam.core import so3
    from visslam.filter.config import FilterConfig
    from visslam.filter.msckf import features
    from visslam.filter.noise import NoiseConfig
    from visslam.filter.slam import FrameCounts

    cam, T, m_true, z, u, tau, W = simulate_window(seed, n_frames, n_landmarks, sigma_px, sigma_twist)
    var = get_variant("msckf")
    policy = var.frame_policy()
    policy.window, policy.min_track = n_frames, 2
    cfg = FilterConfig(noise=NoiseConfig(sigma_pixel=sigma_px), gate_probability=1.0, variant="msckf")
    flt = SimpleNamespace(cfg=cfg, counts=FrameCounts(n_frames), ds=SimpleNamespace(camera=cam))
    V = np.full(4, sigma_px**2)
    s = var.start(JointState.initial(T[0], 1e-12 * np.eye(6)))
    end = 2 + np.arange(n_landmarks) % (n_frames - 2)
    Phi = [np.eye(6)]  # Phi(c, 0) per clone
    rows, N_rows = [], {}
    for k in range(n_frames):
        if k > 0:
            Phi.append(var.pose_transition(s, u[k - 1], tau) @ Phi[-1])
            s = var.predict(s, u[k - 1], tau, W)
        s = s.add_clone()
        policy.frames = np.arange(k + 1)
        for j in np.flatnonzero(end == k):
            pos = np.arange(k + 1)[None]
            Zj, mask = z[:k + 1, j][None], np.ones((1, k + 1), bool)
            m, _, _ = features.triangulate_track(cam, s.clones[pos], Zj, mask, np.sqrt(V), 1.0)
            _, H_x, H_f, _ = features.feature_jacobians(cam, s.clones[pos], m, Zj, mask, V)
            H = np.zeros((H_x.shape[1], 6 + 3 * n_landmarks))
            Hc = features.clone_jacobian(H_x, pos, k + 1)[0]
            H[:, :6] = sum(Hc[:, 6 * c:6 * c + 6] @ Phi[c] for c in range(k + 1))
            H[:, 6 + 3 * j:9 + 3 * j] = H_f[0]
            rows.append(H)
            N_rows[j] = np.hstack([np.eye(3), -so3.hat(m[0])])
            s = policy.update(flt, k, s, np.full(k + 1, j), np.arange(k + 1), z[:k + 1, j])  # the filter's update
    return np.vstack(rows), np.vstack([np.eye(6)] + [N_rows[j] for j in range(n_landmarks)])


@pytest.mark.slow
@settings(max_examples=25, deadline=None)
@given(windows)
def test_msckf_keeps_exactly_the_six_unobservable_directions(w):
    """The sliding window's right-invariant clones: 6 at every estimate, no first estimates."""
    O, N = msckf_linearized_system(*w)
    assert nullspace_dimension(O) == 6
    assert np.linalg.norm(O @ N) <= 1e-9 * np.linalg.norm(O) * np.linalg.norm(N)


def test_msckf_nullspace_dimension_measured():
    O, N = msckf_linearized_system(11, 8, 6, 1.0, 0.2)
    assert nullspace_dimension(O) == 6
    assert np.linalg.norm(O @ N) <= 1e-9 * np.linalg.norm(O) * np.linalg.norm(N)
