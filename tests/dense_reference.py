"""Test oracles of the filter: a dense joint EKF over the pose and ALL landmarks (6 + 3M),
never marginalizing, and :func:`joint_update`, one update of the standard EKF's joint state.

The dense EKF is the textbook filter the marginalizing one must reproduce (poses equal
to round-off). Written plainly, with full matrices, so it shares no bookkeeping with
:mod:`visslam.filter.slam`; it applies the same rules (same skip, gate, initialization and
update order per frame). Cost grows with M^3 per frame: small datasets only.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from visslam.core import se3
from visslam.core.stereo import StereoCamera, camera_points, observation_jacobians, observation_jacobians_homogeneous, triangulate_world
from visslam.filter.config import FilterConfig
from visslam.filter.gate import ChiSquareGate
from visslam.filter.layout import POSE, Layout
from visslam.filter.measurement import StereoMeasurement
from visslam.filter.threads import single_threaded_blas
from visslam.filter.update import UpdateOutcome, gated_update
from visslam.io.dataset import Dataset


def run_dense_reference(
    dataset: Dataset, config: FilterConfig, world_T_imu0: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Run the dense SLAM EKF.

    Returns
    -------
    world_T_imu : (N, 4, 4) pose means, pose_covariance : (N, 6, 6),
    m_world : (M, 3) final landmark means (NaN where never initialized),
    P : (6 + 3M, 6 + 3M) final joint covariance
    """
    with single_threaded_blas():
        return _run(dataset, config, world_T_imu0)


def _run(dataset: Dataset, config: FilterConfig, world_T_imu0: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    ds, cam = dataset, dataset.camera
    N, M = ds.n_frames, ds.n_landmarks
    n = 6 + 3 * M
    V = config.noise.pixel_noise()
    gate = config.gate_threshold
    mu = np.array(world_T_imu0, dtype=float)
    m = np.full((M, 3), np.nan)
    init = np.zeros(M, bool)
    P = np.zeros((n, n))
    P[:6, :6] = config.initial_pose_sigma**2 * np.eye(6)
    poses, covs = np.empty((N, 4, 4)), np.empty((N, 6, 6))
    twists, tau = ds.twists_imu, ds.tau_s
    for k in range(N):
        if k > 0:
            u, t = twists[k - 1], float(tau[k - 1])
            mu = mu @ se3.exp(t * u)
            F = np.eye(n)
            F[:6, :6] = se3.transition(u, t)
            Q = np.zeros((n, n))
            Q[:6, :6] = config.noise.process_noise(t)
            P = F @ P @ F.T + Q  # P = F P F' + Q
        lm, z = ds.observations.at_frame(k)
        usable = np.all(np.isfinite(z), axis=1) & (z[:, 0] - z[:, 2] > config.min_disparity_px)

        # update with landmarks already in the state
        cand = [i for i in range(lm.size) if usable[i] and init[lm[i]]]
        cand = [i for i in cand if camera_points(cam, mu, m[lm[i]])[2] > config.min_depth_m]
        accepted = []
        rows_H, rows_r = [], []
        for i in cand:
            j = lm[i]
            zh, Hp, Hl = observation_jacobians(cam, mu, m[j][None])
            H = np.zeros((4, n))
            H[:, :6] = Hp[0]
            H[:, 6 + 3 * j:9 + 3 * j] = Hl[0]
            r = z[i] - zh[0]
            S_i = H @ P @ H.T + V
            if r @ np.linalg.solve(S_i, r) <= gate:
                accepted.append(i)
                rows_H.append(H)
                rows_r.append(r)
        if accepted:
            H = np.vstack(rows_H)
            r = np.concatenate(rows_r)
            R = np.kron(np.eye(len(accepted)), V)
            S = H @ P @ H.T + R  # S = H P H' + R
            K = P @ H.T @ np.linalg.inv(S)  # K = P H' S^-1
            A = np.eye(n) - K @ H
            P = A @ P @ A.T + K @ R @ K.T  # Joseph form
            P = 0.5 * (P + P.T)
            dx = K @ r
            mu = mu @ se3.exp(dx[:6])
            m[init] = m[init] + dx[6:].reshape(M, 3)[init]

        # initialize new landmarks, augmenting P with the cross-covariance with the pose
        for i in range(lm.size):
            j = lm[i]
            if not usable[i] or init[j]:
                continue
            mw, Gp, Gz, valid = triangulate_world(cam, mu, z[i][None], config.min_disparity_px)
            if not valid[0] or not np.all(np.isfinite(mw)):
                continue
            G = np.zeros((3, n))
            G[:, :6] = Gp[0]
            c = slice(6 + 3 * j, 9 + 3 * j)
            P[c, :] = G @ P
            P[:, c] = P[c, :].T
            P[c, c] = Gp[0] @ P[:6, :6] @ Gp[0].T + Gz[0] @ V @ Gz[0].T
            m[j] = mw[0]
            init[j] = True
        poses[k], covs[k] = mu, P[:6, :6]
    return poses, covs, m, P


def run_dense_invariant_reference(
    dataset: Dataset, config: FilterConfig, world_T_imu0: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The default SLAM filter written densely (6 + 3M, never marginalizing): invariant pose
    error ``T = exp(xi^) T_hat``, anchored inverse-depth landmarks ``theta = (a, b, rho)`` whose
    errors the pose error carries (``m = exp(xi^) A [a, b, 1] / rho``), the 4-row update in
    Joseph form. Plain code with full matrices, sharing no bookkeeping with the filter.

    Returns
    -------
    world_T_imu : (N, 4, 4) pose means, pose_covariance : (N, 6, 6) in the harness's
    convention ``Ad(mu^-1) P_pp Ad(mu^-1)'``, theta : (M, 3) each landmark's chart coordinates
    after the frame it was last observed in (what a marginalizing filter keeps; the dense one
    goes on correcting it through its correlations)
    """
    with single_threaded_blas():
        return _run_invariant(dataset, config, world_T_imu0)


def _h(theta: NDArray) -> NDArray:
    return np.array([theta[0], theta[1], 1.0, theta[2]])


def _dtheta_dh(h: NDArray) -> NDArray:
    """Jacobian of ``(h0/h2, h1/h2, h3/h2)``."""
    return np.array([[1 / h[2], 0, -h[0] / h[2] ** 2, 0], [0, 1 / h[2], -h[1] / h[2] ** 2, 0],
                     [0, 0, -h[3] / h[2] ** 2, 1 / h[2]]])


def _run_invariant(dataset: Dataset, config: FilterConfig, world_T_imu0: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    ds, cam = dataset, dataset.camera
    N, M = ds.n_frames, ds.n_landmarks
    n = 6 + 3 * M
    V = config.noise.pixel_noise()
    gate = config.gate_threshold
    K, B = cam.K, cam.baseline_m
    fsu, fsv, cu, cv = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    mu = np.array(world_T_imu0, dtype=float)
    theta = np.full((M, 3), np.nan)
    A = np.full((M, 4, 4), np.nan)
    init = np.zeros(M, bool)
    P = np.zeros((n, n))
    P[:6, :6] = config.initial_pose_sigma**2 * np.eye(6)
    poses, covs = np.empty((N, 4, 4)), np.empty((N, 6, 6))
    twists, tau = ds.twists_imu, ds.tau_s
    last = np.full(M, -1)
    last[ds.observations.landmark] = ds.observations.frame
    theta_kept = np.full((M, 3), np.nan)
    for k in range(N):
        if k > 0:
            u, t = twists[k - 1], float(tau[k - 1])
            mu = mu @ se3.exp(t * u)
            G = np.zeros((n, 6))
            G[:6] = se3.adjoint(mu)
            for j in np.flatnonzero(init):  # a landmark's error moves against the pose noise
                h = _h(theta[j])
                motion = _dtheta_dh(h) @ np.linalg.inv(A[j]) @ se3.odot(A[j] @ h)
                G[6 + 3 * j:9 + 3 * j] = -motion @ G[:6]
            P = P + G @ config.noise.process_noise(t) @ G.T  # P = P + G W G' (F = I)
        lm, z = ds.observations.at_frame(k)
        usable = np.all(np.isfinite(z), axis=1) & (z[:, 0] - z[:, 2] > config.min_disparity_px)

        cand = []
        for i in range(lm.size):
            j = lm[i]
            if not (usable[i] and init[j]):
                continue
            s = A[j] @ _h(theta[j])
            q = cam.cam_T_imu @ se3.inverse(mu) @ s
            if q[2] > 0 and (s[3] <= 0 or q[2] > config.min_depth_m * s[3]):
                cand.append(i)
        accepted, rows_H, rows_r = [], [], []
        for i in cand:
            j = lm[i]
            zh, _, H_s = observation_jacobians_homogeneous(cam, mu, (A[j] @ _h(theta[j]))[None])
            H = np.zeros((4, n))
            H[:, 6 + 3 * j:9 + 3 * j] = H_s[0] @ A[j][:, [0, 1, 3]]  # dz/dtheta; dz/dxi = 0
            r = z[i] - zh[0]
            if r @ np.linalg.solve(H @ P @ H.T + V, r) <= gate:
                accepted.append(i)
                rows_H.append(H)
                rows_r.append(r)
        if accepted:
            H, r = np.vstack(rows_H), np.concatenate(rows_r)
            R = np.kron(np.eye(len(accepted)), V)
            S = H @ P @ H.T + R  # S = H P H' + R
            Kg = P @ H.T @ np.linalg.inv(S)  # K = P H' S^-1
            I_KH = np.eye(n) - Kg @ H
            P = I_KH @ P @ I_KH.T + Kg @ R @ Kg.T  # Joseph form
            P = 0.5 * (P + P.T)
            dx = Kg @ r
            E = se3.exp(dx[:6])
            mu = E @ mu  # T = exp((K r)^) T
            for j in np.flatnonzero(init):  # landmarks move with the pose correction
                q = np.linalg.inv(A[j]) @ E @ A[j] @ _h(theta[j] + dx[6 + 3 * j:9 + 3 * j])
                theta[j] = q[[0, 1, 3]] / q[2]

        for i in range(lm.size):  # initialize: exact in the anchor, uncorrelated with the state
            j = lm[i]
            if not usable[i] or init[j]:
                continue
            zi = z[i]
            A[j] = mu @ cam.imu_T_cam
            theta[j] = [(zi[0] - cu) / fsu, (0.5 * (zi[1] + zi[3]) - cv) / fsv, (zi[0] - zi[2]) / (fsu * B)]
            Gz = np.array([[1 / fsu, 0, 0, 0], [0, 0.5 / fsv, 0, 0.5 / fsv], [1 / (fsu * B), 0, -1 / (fsu * B), 0]])
            c = slice(6 + 3 * j, 9 + 3 * j)
            P[c, :] = 0.0
            P[:, c] = 0.0
            P[c, c] = Gz @ V @ Gz.T
            init[j] = True
        Ai = se3.adjoint(se3.inverse(mu))
        poses[k], covs[k] = mu, Ai @ P[:6, :6] @ Ai.T
        theta_kept[last == k] = theta[last == k]
    return poses, covs, theta_kept


def joint_update(
    camera: StereoCamera,
    mu: NDArray[np.float64],
    m_world: NDArray[np.float64],
    P: NDArray[np.float64],
    slots: NDArray[np.int64],
    z: NDArray[np.float64],
    pixel_variance: NDArray[np.float64],
    gate_threshold: float,
    covariance_form: str = "symmetric",
) -> tuple[NDArray, NDArray, NDArray, UpdateOutcome]:
    """One batched update of the standard EKF's joint state ``[pose; landmarks]`` with L observations.

    Jacobians at the current means, right-perturbation pose error; the vL and vR rows are
    fused first (exact, see :func:`visslam.filter.measurement.fuse_rows`); see :func:`gated_update`.

    Parameters
    ----------
    camera : StereoCamera
    mu : (4, 4) pose mean
    m_world : (A, 3) active landmark means
    P : (n, n) joint covariance ``[pose; landmarks]``
    slots : (L,) distinct indices into the active landmarks, one per observation
    z : (L, 4) observations
    pixel_variance : (4,) diagonal of V
    gate_threshold : NIS bound of the per-landmark gate (a chi-square quantile)
    covariance_form : "symmetric" (default) or "joseph"

    Returns
    -------
    mu : (4, 4), m_world : (A, 3), P : (n, n) new arrays, and an UpdateOutcome
    """
    layout = Layout(m_world.shape[0])
    model = StereoMeasurement(pixel_variance)
    pred = model.prediction(*observation_jacobians(camera, mu, m_world[slots]), layout, slots)
    r, nis_row = model.residual(z, pred)
    dx, P_new, out = gated_update(P, pred, r, nis_row, ChiSquareGate(gate_threshold), covariance_form)
    if dx is None:
        return mu, m_world, P, out
    mu_new = mu @ se3.exp(dx[POSE])  # mu = mu exp((K r)^)
    m_new = m_world + dx[layout.landmarks.slice].reshape(-1, 3)  # landmarks are additive
    return mu_new, m_new, P_new, out
