"""Landmark initialization for the batch, with the poses held fixed (numpy, batched over landmarks).

Initializing a landmark from its first observation alone makes the batch stall: far,
low-disparity depths put points behind later cameras. Per landmark seen in at least two
frames this module takes the best, by a truncated track cost (:func:`track_cost`), of

- a linear triangulation over all its observations, iteratively reweighted by depth so its
  residuals approximate pixel errors;
- the stereo triangulation of its first observation with positive disparity;
- the triangulation of the one observation that best explains the track (a small RANSAC over
  the nearest views, robust to a mismatch in the track);
- the linear triangulation over the observations that agree with that one;
- optionally a given estimate (e.g. a filter's map);

then refines it with a small Levenberg-Marquardt over its track (Huber-weighted, so a
mismatched observation does not drag it). Every landmark is solved at once: the normal
equations are 3x3 per landmark, summed with ``numpy.bincount``. On kitti03_like (4587
landmarks, 65k observations) this takes about 1.5 s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from visslam.batch import stereo3
from visslam.core.stereo import StereoCamera

# Candidate codes in LandmarkInit.source.
NONE, LINEAR, FIRST_FRAME, BEST_SINGLE, LINEAR_INLIERS, GIVEN = 0, 1, 2, 3, 4, 5
SOURCE_NAMES = {LINEAR: "linear", FIRST_FRAME: "first frame", BEST_SINGLE: "best single",
                LINEAR_INLIERS: "linear on inliers", GIVEN: "given"}

CANDIDATE_CAP = 1000.0  # per-observation cap of the candidate cost (chi-square, 3 dof)
HUBER_K = 3.0  # whitened residual norm where the refinement's Huber weight starts to fall
BEHIND_COST = 1e6  # refinement cost of an observation whose point is behind its camera


@dataclass(frozen=True)
class LandmarkInit:
    """Initial landmarks of a batch problem.

    Attributes
    ----------
    m_world : (M, 3) positions, NaN where not initialized
    initialized : (M,) bool, landmarks with observations in at least two frames
    source : (M,) int8 winning candidate (:data:`LINEAR`, :data:`FIRST_FRAME`, :data:`GIVEN`;
        :data:`NONE` when not initialized)
    iterations : refinement iterations run
    """

    m_world: NDArray[np.float64]
    initialized: NDArray[np.bool_]
    source: NDArray[np.int8]
    iterations: int

    def source_counts(self) -> dict[str, int]:
        """Number of landmarks per winning candidate, by name."""
        return {name: int(np.sum(self.source == code)) for code, name in SOURCE_NAMES.items()}


def sum_by(index: NDArray[np.int64], values: NDArray, n: int) -> NDArray[np.float64]:
    """Sum rows of ``values`` (P, ...) into ``n`` bins by ``index`` (P,) -> (n, ...)."""
    flat = values.reshape(values.shape[0], int(np.prod(values.shape[1:], dtype=np.int64)))  # P may be 0
    out = np.empty((n, flat.shape[1]))
    for c in range(flat.shape[1]):
        out[:, c] = np.bincount(index, weights=flat[:, c], minlength=n)
    return out.reshape((n,) + values.shape[1:])


def frame_counts(frame: NDArray[np.int64], landmark: NDArray[np.int64], n_landmarks: int) -> NDArray[np.int64]:
    """(M,) number of distinct frames each landmark is observed in."""
    pairs = np.unique(np.stack([landmark, frame], axis=1), axis=0)
    return np.bincount(pairs[:, 0], minlength=n_landmarks)


def first_frame_triangulation(camera: StereoCamera, c_T_w: NDArray, landmark: NDArray, z3: NDArray,
                              n_landmarks: int, min_disparity_px: float = 0.0) -> NDArray[np.float64]:
    """Stereo triangulation of each landmark's first observation with disparity above the threshold.

    Parameters
    ----------
    camera : StereoCamera
    c_T_w : (P, 4, 4) world -> left camera of each observation (observations in frame order)
    landmark : (P,) landmark of each observation
    z3 : (P, 3) ``[uL, uR, v]``
    n_landmarks : M
    min_disparity_px : observations with ``uL - uR`` at or below this are not used

    Returns
    -------
    (M, 3) world points, NaN where no observation qualifies
    """
    d = z3[:, 0] - z3[:, 1]
    ok = np.flatnonzero(d > max(min_disparity_px, 0.0))
    lm, first = np.unique(landmark[ok], return_index=True)  # observations are in frame order
    i = ok[first]
    out = np.full((n_landmarks, 3), np.nan)
    out[lm] = triangulate_observations(camera, c_T_w[i], z3[i])
    return out


def triangulate_observations(camera: StereoCamera, c_T_w: NDArray, z3: NDArray) -> NDArray[np.float64]:
    """Stereo triangulation of each observation into the world frame (P, 3); NaN where the
    disparity ``uL - uR`` is not positive."""
    K, b = camera.K, camera.baseline_m
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    d = z3[:, 0] - z3[:, 1]
    depth = np.where(d > 0, fx * b / np.where(d > 0, d, 1.0), np.nan)
    m_cam = np.stack([(z3[:, 0] - cx) * depth / fx, (z3[:, 2] - cy) * depth / fy, depth], axis=1)
    w_T_c = np.linalg.inv(c_T_w)
    return np.einsum("pij,pj->pi", w_T_c[:, :3, :3], m_cam) + w_T_c[:, :3, 3]


def best_single_triangulation(camera: StereoCamera, c_T_w: NDArray, landmark: NDArray, z3: NDArray,
                              sigma: NDArray, n_landmarks: int, per_track: int = 6,
                              cap: float = CANDIDATE_CAP) -> NDArray[np.float64]:
    """Per landmark, the triangulation of one of its observations that best explains its whole
    track (least truncated cost, :func:`track_cost`): a small RANSAC over the ``per_track``
    observations of largest disparity (the nearest views, so the most precise depths; a
    mismatch may have a large disparity too, which is why several are tried).

    Parameters
    ----------
    camera : StereoCamera
    c_T_w : (P, 4, 4), landmark : (P,), z3 : (P, 3), sigma : (3,) : the observations
    n_landmarks : M
    per_track : candidates per landmark
    cap : per-observation cap of the cost

    Returns
    -------
    (M, 3) world points, NaN where no observation has positive disparity
    """
    P = landmark.shape[0]
    d = z3[:, 0] - z3[:, 1]
    by_track = np.lexsort((-d, landmark))  # per landmark, decreasing disparity
    lm_sorted = landmark[by_track]
    start = np.searchsorted(lm_sorted, np.arange(n_landmarks + 1))
    rank = np.arange(P) - start[lm_sorted]
    cand = by_track[(rank < per_track) & (d[by_track] > 0)]
    m_cand = triangulate_observations(camera, c_T_w[cand], z3[cand])
    length = np.diff(start)[landmark[cand]]
    c_of_pair = np.repeat(np.arange(cand.size), length)
    offset = np.arange(c_of_pair.size) - np.repeat(np.cumsum(length) - length, length)
    obs_of_pair = by_track[start[landmark[cand]][c_of_pair] + offset]
    pred = stereo3.predict(camera, c_T_w[obs_of_pair], m_cand[c_of_pair])
    r = (z3[obs_of_pair] - pred.z3) / sigma
    c = np.einsum("pi,pi->p", r, r)
    c = np.where((pred.depth_m > 0) & np.isfinite(c), np.minimum(c, cap), cap)
    cost = np.bincount(c_of_pair, weights=c, minlength=cand.size)
    order = np.lexsort((cost, landmark[cand]))
    lm_c = landmark[cand][order]
    first = np.flatnonzero(np.r_[True, lm_c[1:] != lm_c[:-1]]) if lm_c.size else np.zeros(0, np.int64)
    out = np.full((n_landmarks, 3), np.nan)
    out[lm_c[first]] = m_cand[order[first]]
    return out


def linear_triangulation(camera: StereoCamera, c_T_w: NDArray, landmark: NDArray, z3: NDArray,
                         sigma: NDArray, n_landmarks: int, reweightings: int = 3,
                         use: NDArray | None = None) -> NDArray[np.float64]:
    """Least-squares triangulation from all observations of each landmark.

    Each observation gives three equations linear in ``m`` (``q = R m + t``):
    ``q1 - xL q3 = 0``, ``q1 - b - xR q3 = 0``, ``q2 - y q3 = 0`` with normalized image
    coordinates ``xL, xR, y``. Row ``i`` divided by ``sigma_i q3 / f`` is the pixel residual
    over its std to first order; ``q3`` comes from the previous solve (1 at the start).

    Parameters
    ----------
    camera : StereoCamera
    c_T_w : (P, 4, 4), landmark : (P,), z3 : (P, 3), sigma : (3,)
    n_landmarks : M
    reweightings : solves after the first, each with depths from the previous one
    use : (P,) bool, observations to use (default all)

    Returns
    -------
    (M, 3) world points, NaN for landmarks without (used) observations
    """
    K, b = camera.K, camera.baseline_m
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    R, t = c_T_w[:, :3, :3], c_T_w[:, :3, 3]
    xl, xr, y = (z3[:, 0] - cx) / fx, (z3[:, 1] - cx) / fx, (z3[:, 2] - cy) / fy
    A = np.stack([R[:, 0] - xl[:, None] * R[:, 2], R[:, 0] - xr[:, None] * R[:, 2], R[:, 1] - y[:, None] * R[:, 2]],
                 axis=1)  # (P, 3, 3)
    rhs = np.stack([xl * t[:, 2] - t[:, 0], xr * t[:, 2] - t[:, 0] + b, y * t[:, 2] - t[:, 1]], axis=1)
    scale = np.array([fx, fx, fy]) / sigma  # (3,)
    use = np.ones(landmark.shape[0], bool) if use is None else np.asarray(use, dtype=bool)
    seen = np.bincount(landmark[use], minlength=n_landmarks) > 0
    depth = np.ones(landmark.shape[0])
    m = np.full((n_landmarks, 3), np.nan)
    for _ in range(reweightings + 1):
        w = scale[None, :] / depth[:, None] * use[:, None]  # (P, 3)
        Aw, bw = A * w[:, :, None], rhs * w
        N = sum_by(landmark, np.einsum("pki,pkj->pij", Aw, Aw), n_landmarks)
        g = sum_by(landmark, np.einsum("pki,pk->pi", Aw, bw), n_landmarks)
        N[seen] += 1e-12 * np.trace(N[seen], axis1=1, axis2=2)[:, None, None] * np.eye(3)
        m_new = np.full((n_landmarks, 3), np.nan)
        m_new[seen] = np.linalg.solve(N[seen], g[seen][..., None])[..., 0]
        m = m_new
        q3 = np.einsum("pi,pi->p", R[:, 2], m[landmark]) + t[:, 2]
        depth = np.where(np.isfinite(q3), np.clip(np.abs(q3), 0.1, None), 1.0)
    return m


def track_cost(camera: StereoCamera, c_T_w: NDArray, landmark: NDArray, z3: NDArray, sigma: NDArray,
               m_world: NDArray, n_landmarks: int, cap: float = CANDIDATE_CAP) -> NDArray[np.float64]:
    """(M,) sum over each landmark's observations of ``min(chi2, cap)`` (cap where the point is
    behind the camera); inf where ``m_world`` is NaN."""
    pred = stereo3.predict(camera, c_T_w, np.nan_to_num(m_world[landmark]))
    r = (z3 - pred.z3) / sigma
    c = np.einsum("pi,pi->p", r, r)
    c = np.where((pred.depth_m > 0) & np.isfinite(c), np.minimum(c, cap), cap)
    total = np.bincount(landmark, weights=c, minlength=n_landmarks)
    return np.where(np.all(np.isfinite(m_world), axis=1), total, np.inf)


def _huber_terms(camera: StereoCamera, c_T_w: NDArray, landmark: NDArray, z3: NDArray, sigma: NDArray,
                 m_obs: NDArray, k: float) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Per observation: Huber cost, weight, whitened residual (P, 3) and Jacobian (P, 3, 3)."""
    pred = stereo3.predict(camera, c_T_w, m_obs)
    r = (z3 - pred.z3) / sigma
    J = pred.H_point / sigma[None, :, None]
    s = np.sqrt(np.einsum("pi,pi->p", r, r))
    front = (pred.depth_m > 0) & np.isfinite(s)
    s = np.where(front, s, 0.0)
    cost = np.where(s <= k, s**2, 2 * k * s - k**2)
    cost = np.where(front, cost, BEHIND_COST)
    w = np.where(front, np.where(s <= k, 1.0, k / np.maximum(s, 1e-300)), 0.0)
    return cost, w, r, J


def refine(camera: StereoCamera, c_T_w: NDArray, landmark: NDArray, z3: NDArray, sigma: NDArray,
           m_world: NDArray, n_landmarks: int, iterations: int = 30, k: float = HUBER_K
           ) -> tuple[NDArray[np.float64], int]:
    """Levenberg-Marquardt on every landmark's Huber track cost, poses fixed; each landmark
    has its own damping and stops when its cost no longer decreases.

    Parameters
    ----------
    camera, c_T_w (P, 4, 4), landmark (P,), z3 (P, 3), sigma (3,) : the observations
    m_world : (M, 3) starting points (NaN rows are left alone)
    n_landmarks : M
    iterations : maximum number of iterations
    k : Huber threshold on the whitened residual norm

    Returns
    -------
    (M, 3) refined points and the number of iterations run
    """
    m = np.array(m_world, dtype=np.float64)
    active = np.all(np.isfinite(m), axis=1)
    lam = np.full(n_landmarks, 1e-3)
    it = 0
    for it in range(1, iterations + 1):
        o = np.flatnonzero(active[landmark])  # observations of the landmarks still moving
        lm = landmark[o]
        cost_o, w, r, J = _huber_terms(camera, c_T_w[o], lm, z3[o], sigma, m[lm], k)
        cost = np.bincount(lm, weights=cost_o, minlength=n_landmarks)
        H = sum_by(lm, w[:, None, None] * np.einsum("pki,pkj->pij", J, J), n_landmarks)
        g = sum_by(lm, w[:, None] * np.einsum("pki,pk->pi", J, r), n_landmarks)
        idx = np.flatnonzero(active)
        Hd = H[idx] + (lam[idx, None, None] * np.diagonal(H[idx], axis1=1, axis2=2)[:, :, None]) * np.eye(3)
        Hd += 1e-9 * np.eye(3)
        m_try = m.copy()
        m_try[idx] += np.linalg.solve(Hd, g[idx][..., None])[..., 0]
        cost_t = np.bincount(lm, weights=_huber_terms(camera, c_T_w[o], lm, z3[o], sigma, m_try[lm], k)[0],
                             minlength=n_landmarks)
        better = active & np.isfinite(cost_t) & (cost_t < cost)
        gain = np.where(better, (cost - cost_t) / np.maximum(cost, 1e-300), 0.0)
        m[better] = m_try[better]
        lam = np.where(better, np.maximum(lam / 10, 1e-9), lam * 10)
        active &= ~((better & (gain < 1e-10)) | (lam > 1e6))
        if not active.any():
            break
    return m, it


def initialize_landmarks(camera: StereoCamera, world_T_imu: NDArray, frame: NDArray, landmark: NDArray,
                         z3: NDArray, sigma: NDArray, n_landmarks: int, *, min_disparity_px: float = 0.0,
                         given_m_world: NDArray | None = None, iterations: int = 30) -> LandmarkInit:
    """Initialize every landmark observed in at least two frames (others stay NaN).

    Parameters
    ----------
    camera : StereoCamera
    world_T_imu : (N, 4, 4) poses, held fixed
    frame, landmark : (P,) int, observations sorted by frame
    z3 : (P, 3) ``[uL, uR, v]``; sigma : (3,) their stds
    n_landmarks : M
    min_disparity_px : the first-frame candidate uses the first observation above this disparity
    given_m_world : (M, 3) optional extra candidate (NaN where absent), e.g. a filter's map
    iterations : refinement iterations

    Returns
    -------
    LandmarkInit
    """
    frame = np.asarray(frame, dtype=np.int64)
    landmark = np.asarray(landmark, dtype=np.int64)
    keep = frame_counts(frame, landmark, n_landmarks) >= 2
    obs = keep[landmark]
    frame, landmark, z3 = frame[obs], landmark[obs], np.asarray(z3, dtype=np.float64)[obs]
    c_T_w = stereo3.cam_T_world(camera, world_T_imu)[frame]
    single = best_single_triangulation(camera, c_T_w, landmark, z3, sigma, n_landmarks)
    c2 = stereo3.chi2(camera, world_T_imu, single, frame, landmark, z3, sigma)
    candidates = [(LINEAR, linear_triangulation(camera, c_T_w, landmark, z3, sigma, n_landmarks)),
                  (FIRST_FRAME, first_frame_triangulation(camera, c_T_w, landmark, z3, n_landmarks, min_disparity_px)),
                  (BEST_SINGLE, single),
                  (LINEAR_INLIERS, linear_triangulation(camera, c_T_w, landmark, z3, sigma, n_landmarks,
                                                        use=c2 < CANDIDATE_CAP))]
    if given_m_world is not None:
        candidates.append((GIVEN, np.asarray(given_m_world, dtype=np.float64)))
    costs = np.stack([track_cost(camera, c_T_w, landmark, z3, sigma, m, n_landmarks) for _, m in candidates])
    best = np.argmin(costs, axis=0)
    m0 = np.stack([m for _, m in candidates])[best, np.arange(n_landmarks)]
    ok = keep & np.isfinite(costs.min(axis=0))
    m0[~ok] = np.nan
    m, iters = refine(camera, c_T_w, landmark, z3, sigma, m0, n_landmarks, iterations)
    source = np.where(ok, np.array([code for code, _ in candidates], dtype=np.int8)[best], NONE).astype(np.int8)
    return LandmarkInit(m_world=m, initialized=ok, source=source, iterations=iters)
