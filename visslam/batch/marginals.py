"""Marginal covariances of the batch solution, in the filter's conventions.

GTSAM's Pose3 marginal is the covariance of ``xi`` in ``T_true = T_est Exp(xi)`` with tangent
order ``[w; v]``; the filter's is the same right perturbation in ``[v; w]``, so the blocks are
permuted. A Point3 marginal is the covariance of ``m_true - m_est`` in the world frame, as the
filter's. Far, low-disparity landmarks are barely constrained; the weak prior on every
landmark (:data:`visslam.batch.problem.LANDMARK_PRIOR_SIGMA_M`) keeps the system invertible.

Measured on kitti03_like (1010 poses, 4587 landmarks, 2 cores): factorization 0.4 s, pose
marginals 4.8 s, landmark marginals 18 s.
"""

from __future__ import annotations

from typing import Literal

import gtsam
import numpy as np
from numpy.typing import NDArray

from visslam.batch.graph import TO_GTSAM, landmark_key, pose_key
from visslam.errors import SolverError

MarginalsChoice = Literal["all", "poses", "none"]
MARGINALS: tuple[str, ...] = ("all", "poses", "none")


def from_gtsam_pose_covariance(P_wv: NDArray) -> NDArray[np.float64]:
    """(..., 6, 6) covariance in GTSAM's ``[w; v]`` order -> the filter's ``[v; w]``."""
    P = np.asarray(P_wv, dtype=np.float64)
    inv = np.argsort(TO_GTSAM)
    return P[..., inv, :][..., :, inv]


def marginal_covariances(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, n_frames: int,
                         landmarks: NDArray[np.bool_], which: MarginalsChoice = "all"
                         ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pose and landmark marginals of a solved graph (NaN where not computed).

    Parameters
    ----------
    graph, values : the final graph and its solution
    n_frames : N
    landmarks : (M,) bool, landmarks whose covariance is wanted (all must be in ``values``)
    which : "all", "poses" (landmark covariances NaN) or "none" (everything NaN)

    Returns
    -------
    pose_covariance : (N, 6, 6) of ``xi = log(mu^-1 T_true)``, ``[v; w]``
    landmark_covariance : (M, 3, 3) of ``m_true - m_est``
    """
    M = int(landmarks.shape[0])
    pose_cov = np.full((n_frames, 6, 6), np.nan)
    lm_cov = np.full((M, 3, 3), np.nan)
    if which == "none":
        return pose_cov, lm_cov
    try:
        marginals = gtsam.Marginals(graph, values)
        pose_cov = from_gtsam_pose_covariance(np.stack([marginals.marginalCovariance(pose_key(k))
                                                        for k in range(n_frames)]))
        if which == "all":
            for j in np.flatnonzero(landmarks):
                lm_cov[j] = marginals.marginalCovariance(landmark_key(j))
    except RuntimeError as exc:  # GTSAM's exceptions arrive as RuntimeError
        reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise SolverError(f"marginals failed: {reason} (try --marginals none)") from None
    return pose_cov, lm_cov
