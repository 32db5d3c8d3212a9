"""Camera motion between two frames from their stereo observations alone (no IMU, no extrinsic).

For each frame pair (k, k+g) the landmarks seen in both give a two-view stereo bundle
adjustment: the motion ``cam_k T cam_k+g = [R, t]`` and one point per landmark, anchored in
frame k+g in inverse depth, ``s = [x/z, y/z, 1, 1/z]``, minimize the pixel residuals of all
eight channels (``z_k+g = M s``, ``z_k = M pi([R, t] s)``, the course's stereo model) with
per-channel weights. In this chart the point's measurements at its anchor are linear in its
coordinates, so the fit has no triangulation bias (``E[1/d] != 1/E[d]``, which would scale a
translation from triangulated 3-D points by ~(sigma_d / d)^2, 5 % on ``kitti03_like``) and no
weights that depend on a noisy depth. Gauss-Newton with the points eliminated (Schur
complement), batched over every pair and point at once; Huber weights on the point's
chi-square (5 dof), then a hard cut at its 99.9 % quantile. It starts at no motion (a Kabsch fit
of triangulated points is a worse start: far points' depths are metres off and a near mismatch
dominates it). Pairs whose features repeat the previous frame's exactly are left out.

Pixel noise: after each round the per-channel sigma is re-estimated from the inliers'
residuals, ``sigma_c^2 = median(r_c^2 / (1 - h_c)) / median(chi2_1)`` (``h_c`` the leverage of
the point's own fit), and the next round weights by it. Metric scale comes from the baseline:
the translation measures the IMU's velocity scale and lever arm (:mod:`.motion_fit`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from visslam.core import se3, so3
from visslam.core.stereo import StereoCamera
from visslam.filter.threads import single_threaded_blas
from visslam.io.dataset import Dataset

MIN_POINTS = 8  # landmarks seen in both frames needed for a pair
CHI2_1_MEDIAN = 0.45493642311957283  # median of chi-square, 1 dof
CHI2_5_MEDIAN = 4.351460191095526  # ... 5 dof (8 pixels minus 3 point coordinates)
CHI2_5_CUT = 20.515005652432873  # 99.9 % quantile of chi-square, 5 dof: the final inliers
HUBER_K = 3.0  # Huber threshold on sqrt(chi-square / scale)
SIGMA_FLOOR_PX = 1e-6  # the estimated pixel sigma is kept above this (noiseless data)
POINT = [0, 1, 3]  # the free coordinates of s = [a, b, 1, rho]


@dataclass(frozen=True)
class PairMotions:
    """Camera motion between frames k and k+gap for every pair with enough shared points.

    Attributes
    ----------
    frame : (F,) int64, k of each pair
    gap : frames between the two of a pair
    cam_R_cam : (F, 3, 3) rotation ``cam_k R cam_k+gap``
    cam_t_cam : (F, 3) translation of ``cam_k T cam_k+gap`` (m): camera k+gap's position in camera k
    cov_theta_t : (F, 6, 6) covariance of ``[dtheta; dt]`` (``R = R_hat exp(dtheta^)``, ``t = t_hat + dt``)
        at the estimated pixel noise
    n_inliers : (F,) landmarks inside the final cut
    sigma_px : (4,) per-channel pixel noise std ``uL, vL, uR, vR`` estimated from the residuals
    n_points : landmarks in the estimate of ``sigma_px``
    n_frozen : pairs left out because frame k+1 repeats frame k's pixels (see :func:`frozen_pairs`)
    """

    frame: NDArray[np.int64]
    gap: int
    cam_R_cam: NDArray[np.float64]
    cam_t_cam: NDArray[np.float64]
    cov_theta_t: NDArray[np.float64]
    n_inliers: NDArray[np.int64]
    sigma_px: NDArray[np.float64]
    n_points: int
    n_frozen: int

    def __len__(self) -> int:
        return int(self.frame.shape[0])


def shared_observations(dataset: Dataset, gap: int = 1) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Rows of the observations of each landmark seen in frames k and k+gap.

    Returns
    -------
    row_k, row_kg : (P,) int64 rows of ``dataset.observations`` at k and at k+gap, sorted by k
    """
    obs = dataset.observations
    if len(obs) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    M = max(obs.n_landmarks, 1)
    key = obs.frame * M + obs.landmark  # sorted: observations are ordered by (frame, landmark)
    target = key + gap * M
    nxt = np.searchsorted(key, target)
    found = (nxt < key.size) & (key[np.minimum(nxt, key.size - 1)] == target)
    rows = np.flatnonzero(found)
    return rows, nxt[rows]


def frozen_pairs(dataset: Dataset, share: float = 0.5) -> NDArray[np.int64]:
    """Frames k whose features at k+1 repeat frame k's pixels exactly (more than ``share`` of those seen in both).

    The real course files have such pairs (0027.npz: 91 of 1105, 03.npz: 153 of 1009): every
    tracked feature keeps its pixel while the vehicle moves, so the pair would say "no motion".
    """
    row_k, row_k1 = shared_observations(dataset, 1)
    z = dataset.observations.z_px
    same = np.all(z[row_k] == z[row_k1], axis=1)
    frame = dataset.observations.frame[row_k]
    n = np.bincount(frame, minlength=dataset.n_frames)
    n_same = np.bincount(frame, weights=same.astype(float), minlength=dataset.n_frames)
    return np.flatnonzero(n_same > share * np.maximum(n, 1)).astype(np.int64)


def _sum(x: NDArray, starts: NDArray) -> NDArray:
    """Sum consecutive groups of rows (points sorted by pair): (P, ...) -> (F, ...)."""
    return np.add.reduceat(x, starts, axis=0)


def estimate(dataset: Dataset, pairs: NDArray[np.int64] | None = None, gap: int = 1,
             min_disparity_px: float = 1.0, iterations: int = 4, rounds: int = 2) -> PairMotions:
    """Camera motion of frame pairs (k, k+gap) from stereo observations, robust to mismatches.

    Parameters
    ----------
    dataset : Dataset
    pairs : (F,) frames k to estimate (None: every pair); bounds the work on long files
    gap : frames between the two of a pair
    min_disparity_px : landmarks with disparity ``uL - uR`` at or below this in either frame are
        left out (unknown depth, and often mismatched)
    iterations : Gauss-Newton iterations of the first round (its first half with Huber weights);
        later rounds, which start converged, take half as many
    rounds : rounds of (fit, re-estimate the per-channel pixel sigma)

    Returns
    -------
    PairMotions
    """
    cam, obs = dataset.camera, dataset.observations
    frozen = frozen_pairs(dataset) if gap == 1 else np.zeros(0, np.int64)
    row_a, row_b = shared_observations(dataset, gap)
    za, zb = obs.z_px[row_a], obs.z_px[row_b]
    group = obs.frame[row_a]
    ok = (za[:, 0] - za[:, 2] > min_disparity_px) & (zb[:, 0] - zb[:, 2] > min_disparity_px)
    ok &= ~np.isin(group, frozen)
    if pairs is not None:
        ok &= np.isin(group, pairs)
    ok &= np.bincount(group[ok], minlength=obs.n_frames)[group] >= MIN_POINTS
    za, zb, group = za[ok], zb[ok], group[ok]
    if group.size == 0:
        return _empty(gap, frozen.size)
    starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
    frames = group[starts]
    g = np.repeat(np.arange(starts.size), np.diff(np.r_[starts, group.size]))  # pair index of each point

    with single_threaded_blas():  # thousands of tiny matrices: BLAS threads only contend
        return _solve_pairs(dataset, za, zb, starts, frames, g, frozen, gap, iterations, rounds)


def _solve_pairs(dataset: Dataset, za: NDArray, zb: NDArray, starts: NDArray, frames: NDArray, g: NDArray,
                 frozen: NDArray, gap: int, iterations: int, rounds: int) -> PairMotions:
    cam = dataset.camera
    K = cam.K
    s = np.stack([(zb[:, 0] - K[0, 2]) / K[0, 0], (0.5 * (zb[:, 1] + zb[:, 3]) - K[1, 2]) / K[1, 1],
                  np.ones(g.size), (zb[:, 0] - zb[:, 2]) / (K[0, 0] * cam.baseline_m)], axis=1)
    # start at no motion: from there Gauss-Newton with the robust scale converges at driving speeds
    # (a Kabsch start of triangulated points is worse: far depths are metres off, near mismatches dominate)
    T = np.tile(np.eye(4), (starts.size, 1, 1))
    sigma = np.ones(4)
    M = cam.M
    w = np.ones(g.size)
    for rnd in range(rounds):
        for it in range(iterations if rnd == 0 else max(1, iterations // 2)):
            r, J_xi, J_s = _linearize(T[g, :3, :3], T[g, :3, 3], s, za, zb, cam)
            Wc = np.tile(1.0 / sigma**2, 2)  # (8,) channel weights of frames k and k+gap
            chi2 = np.einsum("pi,i,pi->p", r, Wc, r)
            scale = max(float(np.median(chi2) / CHI2_5_MEDIAN), 1e-12)  # noiseless data: no zero division
            x = np.sqrt(chi2 / scale)
            if rnd == 0 and it < iterations // 2:
                w = np.where(x <= HUBER_K, 1.0, HUBER_K / np.maximum(x, 1e-300))
            else:
                w = (chi2 / scale <= CHI2_5_CUT).astype(float)
            dxi, ds = _step(r, J_xi, J_s, Wc, w, starts, g, M)
            T = se3.exp(dxi) @ T
            s[:, POINT] += ds
        r, J_xi, J_s = _linearize(T[g, :3, :3], T[g, :3, 3], s, za, zb, cam)
        chi2 = np.einsum("pi,i,pi->p", r, np.tile(1.0 / sigma**2, 2), r)
        inlier = chi2 <= CHI2_5_CUT * max(float(np.median(chi2) / CHI2_5_MEDIAN), 1e-12)
        n = _sum(inlier.astype(float), starts)[g]
        dof_factor = 5.0 * n / np.maximum(5.0 * n - 6.0, 1.0)  # 6 motion dof shared by the pair's points
        sigma = _channel_sigma(r[inlier], J_s[inlier], sigma, M, dof_factor[inlier])

    Wc = np.tile(1.0 / sigma**2, 2)
    r, J_xi, J_s = _linearize(T[g, :3, :3], T[g, :3, 3], s, za, zb, cam)
    chi2 = np.einsum("pi,i,pi->p", r, Wc, r)
    inlier = chi2 <= CHI2_5_CUT
    info = _reduced_information(J_xi, J_s, Wc, inlier.astype(float), starts, M)
    n_in = _sum(inlier.astype(np.int64), starts)
    good = n_in >= MIN_POINTS
    cov_xi = np.linalg.inv(info[good] + 1e-12 * np.eye(6))  # [dv; dtheta] with T <- exp(xi^) T
    R, t = T[good, :3, :3], T[good, :3, 3]
    # exp(xi^) [R, t] = [exp(dtheta^) R, t + dv + dtheta x t]: the right rotation error is R' dtheta
    A = np.zeros((int(good.sum()), 6, 6))
    A[:, :3, 3:] = np.swapaxes(R, 1, 2)
    A[:, 3:, :3] = np.eye(3)
    A[:, 3:, 3:] = -so3.hat(t)
    cov = A @ cov_xi @ np.swapaxes(A, 1, 2)
    return PairMotions(frame=frames[good].astype(np.int64), gap=int(gap), cam_R_cam=R, cam_t_cam=T[good, :3, 3],
                       cov_theta_t=cov, n_inliers=n_in[good].astype(np.int64), sigma_px=sigma,
                       n_points=int(inlier.sum()), n_frozen=int(frozen.size))


def _linearize(R: NDArray, t: NDArray, s: NDArray, za: NDArray, zb: NDArray,
               cam: StereoCamera) -> tuple[NDArray, NDArray, NDArray]:
    """Residuals (P, 8) and the Jacobians of frame k's four channels wrt the motion's left
    perturbation (P, 4, 6) and the point (P, 4, 3), written out (no 4x4 products: this is the
    inner loop).

    Frame k: ``z = M pi(q)``, ``q = [R, t] s = R [a, b, 1] + t rho``; frame k+gap (the anchor):
    ``z = M s``, whose Jacobian is the constant ``M[:, POINT]`` and zero wrt the motion. With
    ``[R, t] <- exp(xi^) [R, t]``, ``dq/dxi = [rho I, -hat(q)]``.
    """
    K, base = cam.K, cam.baseline_m
    fu, fv, cu, cv = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    rho = s[:, 3]
    q = np.einsum("pij,pj->pi", R, s[:, :3]) + t * rho[:, None]
    front = q[:, 2] > 1e-3  # behind the camera (a diverged mismatch): residual far outside any cut
    qz = np.where(front, q[:, 2], 1.0)
    x, y = q[:, 0] / qz, q[:, 1] / qz
    u, v, disp = fu * x + cu, fv * y + cv, fu * base * rho / qz
    r = np.empty((s.shape[0], 8))
    r[:, 0], r[:, 1], r[:, 2], r[:, 3] = za[:, 0] - u, za[:, 1] - v, za[:, 2] - (u - disp), za[:, 3] - v
    r[:, 4:] = zb - s @ cam.M.T
    r[~front] = 1e6
    Jq = np.zeros((s.shape[0], 4, 3))  # d z / d q
    Jq[:, 0, 0] = fu / qz
    Jq[:, 0, 2] = -fu * x / qz
    Jq[:, 1, 1] = fv / qz
    Jq[:, 1, 2] = -fv * y / qz
    Jq[:, 2] = Jq[:, 0]
    Jq[:, 2, 2] += disp / qz
    Jq[:, 3] = Jq[:, 1]
    J_xi = np.empty((s.shape[0], 4, 6))
    J_xi[:, :, :3] = Jq * rho[:, None, None]
    J_xi[:, :, 3:] = np.cross(q[:, None, :], Jq)  # row (Jq_i) times -hat(q) is q x Jq_i
    J_s = np.empty((s.shape[0], 4, 3))
    J_s[:, :, 0] = np.einsum("pik,pk->pi", Jq, R[:, :, 0])
    J_s[:, :, 1] = np.einsum("pik,pk->pi", Jq, R[:, :, 1])
    J_s[:, :, 2] = np.einsum("pik,pk->pi", Jq, t)
    J_s[:, 2, 2] -= fu * base / qz  # uR's direct dependence on rho
    return r, J_xi, J_s


def _inv3(C: NDArray) -> NDArray:
    """Inverse of (P, 3, 3) matrices by the adjugate (much faster than a LAPACK call per block)."""
    a, b, c = C[:, 0, 0], C[:, 0, 1], C[:, 0, 2]
    d, e, f = C[:, 1, 0], C[:, 1, 1], C[:, 1, 2]
    g, h, i = C[:, 2, 0], C[:, 2, 1], C[:, 2, 2]
    adj = np.stack([e * i - f * h, c * h - b * i, b * f - c * e,
                    f * g - d * i, a * i - c * g, c * d - a * f,
                    d * h - e * g, b * g - a * h, a * e - b * d], axis=1).reshape(-1, 3, 3)
    det = a * adj[:, 0, 0] + b * adj[:, 1, 0] + c * adj[:, 2, 0]
    return adj / det[:, None, None]


def _blocks(J_xi: NDArray, J_s: NDArray, Wc: NDArray, w: NDArray, M: NDArray
            ) -> tuple[NDArray, NDArray, NDArray]:
    """Per-point normal-equation blocks: motion (P, 6, 6), cross (P, 6, 3), point (P, 3, 3)."""
    Wa, Wb = Wc[:4], Wc[4:]
    WJ_xi = J_xi * (w[:, None] * Wa)[:, :, None]
    A = np.swapaxes(J_xi, 1, 2) @ WJ_xi
    B = np.swapaxes(WJ_xi, 1, 2) @ J_s
    anchor = M[:, POINT].T @ (M[:, POINT] * Wb[:, None])  # frame k+gap's constant part
    C = np.swapaxes(J_s * (w[:, None] * Wa)[:, :, None], 1, 2) @ J_s + w[:, None, None] * anchor
    C = C + (w <= 0)[:, None, None] * np.eye(3)  # a point out of the fit: keep its block invertible
    return A, B, C


def _step(r: NDArray, J_xi: NDArray, J_s: NDArray, Wc: NDArray, w: NDArray, starts: NDArray,
          g: NDArray, M: NDArray) -> tuple[NDArray, NDArray]:
    """Gauss-Newton step with the points eliminated: (F, 6) motion and (P, 3) point updates."""
    A, B, C = _blocks(J_xi, J_s, Wc, w, M)
    Wr = w[:, None] * r * Wc
    g_xi = (np.swapaxes(J_xi, 1, 2) @ Wr[:, :4, None])[..., 0]
    g_s = (np.swapaxes(J_s, 1, 2) @ Wr[:, :4, None])[..., 0] + Wr[:, 4:] @ M[:, POINT]
    Cinv = _inv3(C)
    BCinv = B @ Cinv
    S = _sum(A - BCinv @ np.swapaxes(B, 1, 2), starts) + 1e-9 * np.eye(6)
    rhs = _sum(g_xi - (BCinv @ g_s[..., None])[..., 0], starts)
    ok = np.all(np.isfinite(S), axis=(1, 2)) & np.all(np.isfinite(rhs), axis=1)
    ok[ok] = np.linalg.cond(S[ok]) < 1e12
    dxi = np.zeros_like(rhs)
    dxi[ok] = np.linalg.solve(S[ok], rhs[ok][..., None])[..., 0]  # an ill-posed pair keeps its estimate
    ds = (Cinv @ (g_s - (np.swapaxes(B, 1, 2) @ dxi[g][..., None])[..., 0])[..., None])[..., 0]
    return dxi, ds


def _reduced_information(J_xi: NDArray, J_s: NDArray, Wc: NDArray, w: NDArray, starts: NDArray,
                         M: NDArray) -> NDArray:
    """(F, 6, 6) information of each pair's motion with its points eliminated."""
    A, B, C = _blocks(J_xi, J_s, Wc, w, M)
    return _sum(A - B @ _inv3(C) @ np.swapaxes(B, 1, 2), starts)


def _channel_sigma(r: NDArray, J_s: NDArray, sigma: NDArray, M: NDArray, dof_factor: NDArray) -> NDArray:
    """Per-channel sigma (4,) from the residuals (P, 8) of the points' own fits: each channel's
    ``r^2 / (1 - h)`` is ``sigma^2 chi2_1`` for Gaussian noise (``h`` its leverage);
    ``dof_factor`` (P,) corrects for the pair's motion fitted from the same residuals."""
    if r.shape[0] < MIN_POINTS:
        return sigma
    Wc = np.tile(1.0 / sigma**2, 2)
    J = np.concatenate([J_s, np.broadcast_to(M[:, POINT], J_s.shape)], axis=1)  # (P, 8, 3)
    C = np.swapaxes(J, 1, 2) @ (J * Wc[:, None])
    h = np.einsum("pki,pij,pkj->pk", J, _inv3(C), J) * Wc  # diag of J C^-1 J' W
    x = r**2 / np.maximum(1.0 - h, 1e-6) * dof_factor[:, None]
    both = np.concatenate([x[:, :4], x[:, 4:]], axis=0)  # frames k and k+gap alike
    return np.maximum(np.sqrt(np.median(both, axis=0) / CHI2_1_MEDIAN), SIGMA_FLOOR_PX)


def _empty(gap: int, n_frozen: int) -> PairMotions:
    return PairMotions(np.zeros(0, np.int64), int(gap), np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros((0, 6, 6)),
                       np.zeros(0, np.int64), np.full(4, np.nan), 0, int(n_frozen))
