"""Landmark initialization by stereo triangulation, with linearized covariances.

A new landmark ``m = g(mu, z)`` is appended to the joint state (state augmentation) with
``P_mx = G_pose P_px`` (its cross-covariance with everything already in the state) and
``P_mm = G_pose P_pp G_pose' + G_z V G_z'``; never a guessed diagonal.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from visslam.core.stereo import StereoCamera, triangulate_world
from visslam.filter.layout import LANDMARK_DIM, POSE, POSE_DIM


def triangulate_new(
    camera: StereoCamera, mu: NDArray[np.float64], z: NDArray[np.float64], min_disparity_px: float
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Triangulate L observations from pose ``mu``.

    Returns
    -------
    m_world : (L, 3), G_pose : (L, 3, 6), G_z : (L, 3, 4), valid : (L,) bool (finite result
    from a disparity above the threshold)
    """
    m, G_pose, G_z, valid = triangulate_world(camera, mu, z, min_disparity_px)
    valid = valid & np.all(np.isfinite(m), axis=1)
    return m, G_pose, G_z, valid


def triangulation_covariance(G_z: NDArray[np.float64], pixel_variance: NDArray[np.float64]) -> NDArray[np.float64]:
    """``G_z V G_z'`` (L, 3, 3): the landmark covariance due to pixel noise alone."""
    return (G_z * pixel_variance) @ np.swapaxes(G_z, 1, 2)


def augment(
    P: NDArray[np.float64], G_pose: NDArray[np.float64], G_z: NDArray[np.float64], pixel_variance: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Append L new landmarks to a joint covariance ``[pose (6); ...]``.

    Parameters
    ----------
    P : (n, n) joint covariance, pose first
    G_pose : (L, 3, 6) ``dm/d delta``, G_z : (L, 3, 4) ``dm/dz``
    pixel_variance : (4,) diagonal of V

    Returns
    -------
    (n + 3L, n + 3L) new array
    """
    n, L = P.shape[0], G_pose.shape[0]
    d = LANDMARK_DIM
    G = G_pose.reshape(d * L, POSE_DIM)
    B = G @ P[POSE]  # P_mx = G_pose P_px (3L, n)
    out = np.empty((n + d * L, n + d * L))
    out[:n, :n] = P
    out[n:, :n] = B
    out[:n, n:] = B.T
    P_mm = B[:, POSE] @ G.T  # G_pose P_pp G_pose' (3L, 3L), landmarks correlated through the pose
    idx = np.arange(L)
    P_mm.reshape(L, d, L, d)[idx, :, idx, :] += triangulation_covariance(G_z, pixel_variance)  # + G_z V G_z'
    out[n:, n:] = 0.5 * (P_mm + P_mm.T)
    return out
